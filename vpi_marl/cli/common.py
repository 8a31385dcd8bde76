"""What the commands share: tables, number lists, ``--set`` and the layer flags.

Every command that builds layers takes them the same way, from the table of kinds
(:data:`vpi_marl.kinds.KINDS`): ``--layer KIND=NAME[:KEY=VALUE,...]`` (repeatable, for
any kind) and one flag per kind (``--predictor NAME[:KEY=VALUE,...]``,
``--gap-estimator ...``). A kind given both ways is an error.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from typing import Any

from vpi_marl.kinds import KINDS
from vpi_marl.params import parse_override
from vpi_marl.specs import parse_layer_text


def format_value(value: Any) -> str:
    """A value as a table cell: ``-`` for None, ``yes``/``no``, two decimals for floats."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        text = "inf" if math.isinf(value) else f"{value:.2f}"
        return "0.00" if text == "-0.00" else text
    return str(value)


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A plain-text table: numbers right-aligned, everything else left-aligned."""
    cells = [[format_value(v) for v in row] for row in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) for i, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True)).rstrip()]
    lines.append("  ".join("-" * w for w in widths))
    lines += [
        "  ".join(
            c.rjust(w) if isinstance(v, int | float) and not isinstance(v, bool) else c.ljust(w)
            for v, c, w in zip(row, cells_row, widths, strict=True)
        ).rstrip()
        for row, cells_row in zip(rows, cells, strict=True)
    ]
    return "\n".join(lines)


def floats_arg(text: str) -> tuple[float, ...]:
    """An argparse ``type``: numbers separated by commas (``--d-front 11.5,21.5``).

    Raises:
        argparse.ArgumentTypeError: for text that is not numbers and commas.
    """
    try:
        return tuple(float(part) for part in text.split(",") if part.strip())
    except ValueError as error:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected numbers separated by commas"
        ) from error


def override_arg(text: str) -> tuple[str, Any]:
    """An argparse ``type`` for ``--set NAME=VALUE``: :func:`vpi_marl.params.parse_override`.

    Raises:
        argparse.ArgumentTypeError: with the parser's message, for argparse to report.
    """
    try:
        return parse_override(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from error


def add_set_flag(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """Add the repeatable ``--set NAME=VALUE`` parameter override to ``parser``."""
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        type=override_arg,
        metavar="NAME=VALUE",
        help="override a model parameter (JSON value, else text); repeatable",
    )


def add_layer_flags(
    parser: argparse.ArgumentParser, defaults: dict[str, str] | None = None
) -> None:
    """Add ``--layer KIND=SPEC`` (repeatable) and one ``--KIND SPEC`` flag per kind.

    ``defaults`` names what a kind not given is (for the help text only; the command
    applies its defaults in :func:`layer_specs`). The specs are parsed by
    :func:`layer_specs`, after the plugins are loaded.
    """
    group = parser.add_argument_group(
        "layers", "each a registered name, with its settings as NAME:KEY=VALUE,..."
    )
    group.add_argument(
        "--layer",
        action="append",
        default=[],
        metavar="KIND=SPEC",
        help="a layer of any kind, e.g. predictor=kalman:sigma_a=0.5; repeatable",
    )
    for kind in KINDS:
        default = (defaults or {}).get(kind.name, kind.default)
        group.add_argument(
            kind.flag,
            dest=f"layer_{kind.name}",
            metavar="SPEC",
            help=f"the {kind.role}'s {kind.stage} layer (default {default})",
        )


def layer_specs(args: argparse.Namespace) -> dict[str, Any]:
    """The layer specs of ``--layer`` and the per-kind flags, by kind (given ones only).

    Raises:
        ValueError: for text that does not parse, an unknown kind, or a kind given
            twice.
    """
    specs: dict[str, Any] = {}
    given: dict[str, str] = {}
    texts = [(f"--layer {text}", text) for text in args.layer]
    texts += [
        (f"{kind.flag} {value}", f"{kind.name}={value}")
        for kind in KINDS
        if (value := getattr(args, f"layer_{kind.name}", None)) is not None
    ]
    for flag, text in texts:
        kind, spec = parse_layer_text(text)
        if kind in given:
            raise ValueError(f"{flag}: the {kind} layer is already given ({given[kind]})")
        given[kind] = flag
        specs[kind] = spec
    return specs
