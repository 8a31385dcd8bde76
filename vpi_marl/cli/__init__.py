"""The ``vpi-marl`` command: one module per subcommand (each ``add_parser`` and ``run``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from vpi_marl.cli import baseline, demo, episode, evaluate, params, plugins, predictors, report

#: The subcommands, in the order of ``vpi-marl --help``.
COMMANDS = (demo, episode, baseline, evaluate, report, plugins, predictors, params)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``vpi-marl``."""
    parser = argparse.ArgumentParser(
        prog="vpi-marl", description="Vehicle-pedestrian interaction at uncontrolled crossings."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``vpi-marl``."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, TypeError, OSError, ImportError) as error:
        print(f"vpi-marl: error: {error}", file=sys.stderr)
        return 2
