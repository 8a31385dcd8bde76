"""``vpi-marl params``: every parameter of a preset, with its unit and meaning."""

from __future__ import annotations

import argparse
from typing import Any

from vpi_marl.cli.common import add_preset_flag, table
from vpi_marl.params import describe_params, make_params


def add_parser(sub: Any) -> None:
    """Add the ``params`` command to ``sub``."""
    parser = sub.add_parser("params", help="list the parameters of a preset")
    add_preset_flag(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """List every parameter of a preset with its unit."""
    rows = [list(row) for row in describe_params(make_params(args.preset))]
    print(table(["name", "value", "unit", "meaning"], rows))
    return 0
