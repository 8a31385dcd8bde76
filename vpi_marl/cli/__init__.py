"""The ``vpi-marl`` command: one module per subcommand (each ``add_parser`` and ``run``).

Exit codes: 0 on success; 1 when a command ran but something it was asked for failed
(failed episodes in an experiment's store, a requested predictor that failed); 2 for
bad input (argparse's usage errors, bad values, unknown or badly set layers) and for a
layer that raised, named with its distribution. Warnings of vpi_marl (a plugin that
failed to load, say) are printed as ``vpi-marl: warning: ...``.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vpi_marl.cli import (
    baseline,
    calibrate,
    crowd,
    data,
    demo,
    episode,
    evaluate,
    ncap,
    params,
    plugins,
    predictors,
    report,
    validate,
)
from vpi_marl.failures import layer_failure

#: The subcommands, in the order of ``vpi-marl --help``.
COMMANDS = (
    demo,
    episode,
    baseline,
    evaluate,
    ncap,
    crowd,
    report,
    plugins,
    predictors,
    params,
    data,
    validate,
    calibrate,
)

#: The package's directory: warnings raised from here are the command's own.
PACKAGE_DIR = Path(__file__).resolve().parent.parent


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``vpi-marl``."""
    parser = argparse.ArgumentParser(
        prog="vpi-marl", description="Vehicle-pedestrian interaction at uncontrolled crossings."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def _format_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    line: str | None = None,
    *,
    default: Any = warnings.formatwarning,
) -> str:
    """vpi_marl's warnings as ``vpi-marl: warning: ...``; the others as Python does."""
    if Path(filename).resolve().is_relative_to(PACKAGE_DIR):
        return f"vpi-marl: warning: {message}\n"
    text: str = default(message, category, filename, lineno, line)
    return text


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``vpi-marl``.

    Bad input (ValueError, TypeError, OSError, ImportError) and any exception raised by
    a layer (:func:`vpi_marl.failures.layer_failure`) end the command with a message
    and exit code 2; any other exception is a bug and propagates.
    """
    formatwarning = warnings.formatwarning
    warnings.formatwarning = _format_warning
    try:
        args = build_parser().parse_args(argv)
        try:
            return int(args.func(args))
        except Exception as error:
            failure = layer_failure(error)
            if failure is None and not isinstance(
                error, ValueError | TypeError | OSError | ImportError
            ):
                raise
            print(f"vpi-marl: error: {failure or error}", file=sys.stderr)
            return 2
    finally:
        warnings.formatwarning = formatwarning
