"""``vpi-marl report``: rebuild the exports, figures and report of a stored run.

The store is only read, so a run of vpi_marl 0.1.0 reports too.
"""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(sub: Any) -> None:
    """Add the ``report`` command to ``sub``."""
    parser = sub.add_parser(
        "report",
        help="rebuild the report of a stored run",
        description="Rebuild the exports (CSV, Parquet), figures and report.md of a run "
        "directory from its store, which is only read (stores of vpi_marl 0.1.0 too).",
    )
    parser.add_argument("directory")
    parser.add_argument("--compare", metavar="DIR", help="another run: compare the findings")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Rebuild the exports, figures and report of a stored run."""
    from vpi_marl.experiments.results import build_outputs

    outputs = build_outputs(args.directory, compare=args.compare)
    print(f"report: {outputs['report']}; {len(outputs['figures'])} figures")
    return 0
