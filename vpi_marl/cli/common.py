"""What the commands share: tables, number lists, ``--set``, the layer flags and errors.

Every command that builds layers takes them the same way, from the table of kinds
(:data:`vpi_marl.kinds.KINDS`): ``--layer KIND=NAME[:KEY=VALUE,...]`` (repeatable, for
any kind) and one flag per kind (``--predictor NAME[:KEY=VALUE,...]``,
``--gap-estimator ...``). A kind given twice, either way, is an error.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

from vpi_marl.kinds import KIND_NAMES, KINDS
from vpi_marl.params import PRESETS, is_preset_file, parse_override, read_preset_file
from vpi_marl.specs import LayerSpec, parse_layer_text, parse_spec_text


def format_value(value: Any) -> str:
    """A value as a table cell: ``-`` for None, ``yes``/``no``, two decimals for floats."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        text = f"{value:.2f}" if math.isfinite(value) else str(value)
        return "0.00" if text == "-0.00" else text
    return str(value)


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A plain-text table: numbers right-aligned, everything else left-aligned."""
    cells = [[format_value(v) for v in row] for row in rows]
    widths = [max([len(h), *(len(r[i]) for r in cells)]) for i, h in enumerate(headers)]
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
        argparse.ArgumentTypeError: for text that is not numbers and commas, holds no
            number, or has an empty entry (a trailing comma is allowed).
    """
    parts = [part.strip() for part in text.split(",")]
    if parts and not parts[-1]:
        parts.pop()  # a trailing comma
    if not any(parts):
        raise argparse.ArgumentTypeError(f"{text!r}: expected at least one number")
    if not all(parts):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected numbers separated by commas (an entry is empty)"
        )
    try:
        return tuple(float(part) for part in parts)
    except ValueError as error:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected numbers separated by commas"
        ) from error


def check_output_file(flag: str, path: str) -> Path:
    """``path``, an output file of ``flag`` to be written: not a directory, nor under a file.

    Raises:
        ValueError: naming the flag and the path.
    """
    target = Path(path)
    if target.is_dir():
        raise ValueError(f"{flag} {path!r}: is a directory; expected a file to write")
    for parent in target.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"{flag} {path!r}: {str(parent)!r} is a file, not a directory")
            break
    return target


def override_arg(text: str) -> tuple[str, Any]:
    """An argparse ``type`` for ``--set NAME=VALUE``: :func:`vpi_marl.params.parse_override`.

    Raises:
        argparse.ArgumentTypeError: with the parser's message, for argparse to report.
    """
    try:
        return parse_override(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from error


def add_preset_flag(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    default: str | None = "paper",
    help: str = "a preset's name or a preset file (.toml)",
) -> None:
    """Add ``--preset`` (:func:`preset_argument`) to ``parser``."""
    parser.add_argument("--preset", default=default, type=preset_argument, help=help)


def add_dataset_arguments(parser: argparse.ArgumentParser, datasets: Collection[str]) -> None:
    """A VCI clone's ``PATH``, its ``--dataset`` (one of ``datasets``) and ``--fps``."""
    parser.add_argument("path", metavar="PATH", help="the clone's directory")
    parser.add_argument("--dataset", required=True, choices=sorted(datasets))
    parser.add_argument(
        "--fps",
        type=float,
        help="the video frame rate [1/s] (default: the dataset's published one)",
    )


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
    parser: argparse.ArgumentParser,
    defaults: Mapping[str, str] | None = None,
    helps: Mapping[str, str] | None = None,
) -> None:
    """Add ``--layer KIND=SPEC`` (repeatable) and one ``--KIND SPEC`` flag per kind.

    ``defaults`` names what a kind not given is, and ``helps`` replaces a kind's help
    text (both for the help only: the command applies its defaults). The specs are
    parsed and checked by :func:`layer_specs` / :func:`given_layers`, after the plugins
    are loaded.
    """
    group = parser.add_argument_group(
        "layers",
        "each a registered name (vpi-marl plugins lists them), with its settings as "
        "NAME:KEY=VALUE,...",
    )
    group.add_argument(
        "--layer",
        action="append",
        default=[],
        metavar="KIND=SPEC",
        help=f"a layer of any kind ({', '.join(KIND_NAMES)}), e.g. "
        "predictor=kalman:sigma_a=0.5; repeatable",
    )
    for kind in KINDS:
        default = (defaults or {}).get(kind.name, kind.default)
        group.add_argument(
            kind.flag,
            dest=f"layer_{kind.name}",
            action="append",
            default=[],
            metavar="SPEC",
            help=(helps or {}).get(
                kind.name, f"{kind.role} {kind.stage}: {kind.summary} (default {default})"
            ),
        )


def given_layers(args: argparse.Namespace) -> list[tuple[str, LayerSpec]]:
    """Every layer given by ``--layer`` and the per-kind flags, checked, in that order.

    Each comes with the flag that gave it (``"--predictor 'kalman:sigma_a=0.5'"``), for
    messages.

    Raises:
        ValueError: for text that does not parse, an unknown kind, an unregistered
            layer, an unknown setting, or a setting's value of the wrong type or out of
            range; the message starts with the flag and its text.
    """
    texts: list[tuple[str, str | None, str]] = [
        ("--layer", None, text) for text in getattr(args, "layer", [])
    ]
    texts += [
        (kind.flag, kind.name, text)
        for kind in KINDS
        for text in getattr(args, f"layer_{kind.name}", None) or []
    ]
    out = []
    for flag, kind, text in texts:
        try:
            if kind is None:
                kind, spec = parse_layer_text(text)
            else:
                spec = parse_spec_text(kind, text)
            checked = LayerSpec.of(kind, spec)
        except ValueError as error:
            message = str(error)
            if not message.startswith(flag):
                message = f"{flag} {text!r}: {message}"
            raise ValueError(message) from None
        out.append((f"{flag} {text!r}", checked))
    return out


def layer_specs(
    args: argparse.Namespace, kinds: Collection[str] = KIND_NAMES
) -> dict[str, str | dict[str, Any]]:
    """The layers of ``kinds`` given on the command line: ``{kind: spec}``, given ones only.

    Each spec is checked (:func:`given_layers`) and written as users write it, a name or
    ``{"type": name, **settings}`` (:meth:`LayerSpec.as_config`).

    Raises:
        ValueError: as :func:`given_layers`, and for a kind of ``kinds`` given twice.
    """
    specs: dict[str, str | dict[str, Any]] = {}
    given: dict[str, str] = {}
    for flag, spec in given_layers(args):
        if spec.kind not in kinds:
            continue
        if spec.kind in given:
            raise ValueError(
                f"{flag}: the {spec.kind} layer is already given ({given[spec.kind]}); "
                "give each kind once"
            )
        given[spec.kind] = flag
        specs[spec.kind] = spec.as_config()
    return specs


def preset_argument(text: str) -> str:
    """An argparse ``type`` for ``--preset``: a built-in preset's name or a preset file.

    A preset file (``.toml``, :func:`vpi_marl.params.read_preset_file`) is read now, so
    a bad one is a usage error naming it.
    """
    if text in PRESETS:
        return text
    if is_preset_file(text):
        try:
            read_preset_file(text)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None
        return text
    raise argparse.ArgumentTypeError(
        f"preset {text!r}: expected one of {', '.join(PRESETS)} or a preset file (.toml)"
    )
