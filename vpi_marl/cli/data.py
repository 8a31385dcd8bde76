"""``vpi-marl data``: the VCI pedestrian datasets (DUT, CITR) read from a user's clone."""

from __future__ import annotations

import argparse
import json
from typing import Any

from vpi_marl.cli.common import add_dataset_arguments, table
from vpi_marl.vci import LAYOUTS, read_dataset, summary


def add_parser(sub: Any) -> None:
    """Add the ``data`` command (``data summary``) to ``sub``."""
    data = sub.add_parser(
        "data",
        help="the VCI pedestrian datasets (DUT, CITR) from a clone",
        description="Read the VCI datasets (arXiv 1902.00487) from a clone of "
        "github.com/dongfang-steven-yang/vci-dataset-dut or -citr; the project does not "
        "redistribute them (docs/validation.md).",
    )
    commands = data.add_subparsers(dest="data_command", required=True)
    brief = commands.add_parser(
        "summary",
        help="clips, tracks and walking speeds of a clone",
        description="Clips, pedestrian and vehicle tracks, and the walking speed (mean and "
        "standard deviation of each track's median speed, tracks of at least 2 s), overall "
        "and per scene type.",
    )
    add_dataset_arguments(brief, LAYOUTS)
    brief.add_argument("--json", action="store_true", help="print one JSON object instead")
    brief.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print a clone's summary, as tables or as JSON."""
    facts = summary(read_dataset(args.dataset, args.path, fps=args.fps))
    if args.json:
        print(json.dumps(facts, indent=2))
        return 0
    print(
        f"{facts['dataset']} at {facts['fps']:g} fps: {facts['clips']} clips, "
        f"{facts['pedestrians']} pedestrian and {facts['vehicles']} vehicle tracks"
    )
    rows = [
        [
            scene,
            entry["clips"],
            entry["pedestrians"],
            entry["vehicles"],
            entry["walking_speed"]["tracks"],
            entry["walking_speed"]["mean"],
            entry["walking_speed"]["std"],
        ]
        for scene, entry in [*facts["scenes"].items(), ("all", facts)]
    ]
    headers = ["scene", "clips", "pedestrians", "vehicles", "tracks >= 2 s"]
    print(table([*headers, "walking speed [m/s]", "std [m/s]"], rows))
    for file in facts["missing"]:
        print(f"missing: {file} (its clip's pedestrians are not counted)")
    return 0
