"""``vpi-marl validate``: the model against a VCI dataset's crossings (docs/validation.md)."""

from __future__ import annotations

import argparse
from typing import Any

from vpi_marl.cli.common import add_dataset_arguments, add_preset_flag, format_value
from vpi_marl.validation import (
    CROSSING_SCENES,
    comparison_rows,
    out_problem,
    validate,
    write_report,
)


def add_parser(sub: Any) -> None:
    """Add the ``validate`` command to ``sub``."""
    parser = sub.add_parser(
        "validate",
        help="the model against a VCI dataset: walking speeds, waiting, gaps, PET",
        description="Measure the crossing statistics (walking speed, waiting time at the "
        "kerb, accepted and rejected gaps, post-encroachment time) on a clone of a VCI "
        "dataset and on simulated episodes of a preset with the data's vehicle speeds, "
        "with the same code, and write the comparison as DIR/validation.md with figures. "
        "DUT: its crosswalk clips; CITR: its clips of the cart crossing the pedestrians' "
        "way (vci_lat_bi, vci_lat_uni).",
    )
    add_dataset_arguments(parser, CROSSING_SCENES)
    add_preset_flag(parser)
    parser.add_argument(
        "--out", default="validation", metavar="DIR", help="where to write (default validation)"
    )
    parser.add_argument(
        "--episodes", type=int, default=200, help="simulated episodes (default 200)"
    )
    parser.add_argument("--seed", type=int, default=0, help="the simulation's seed (default 0)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Compare, write the report and print its table's main columns."""
    problem = out_problem(args.out)  # before the simulation, not after it
    if problem is not None:
        raise ValueError(f"--out {args.out!r}: {problem}")
    result = validate(
        args.dataset,
        args.path,
        preset=args.preset,
        episodes=args.episodes,
        seed=args.seed,
        fps=args.fps,
    )
    files = write_report(result, args.out)
    print(
        f"{args.dataset} ({result.real.pedestrians} pedestrian tracks, "
        f"{result.real.crossing} crossing) vs {args.preset} ({args.episodes} episodes):"
    )
    for row in comparison_rows(result):
        title, unit, n_real, n_sim, mean_real, mean_sim = row[:6]
        ks = row[-1]
        print(
            f"  {title}: data {format_value(mean_real)} {unit} (n = {n_real}), simulation "
            f"{format_value(mean_sim)} {unit} (n = {n_sim}), KS "
            + (format_value(ks) if ks is not None else "- (too few values)")
        )
    print(f"report: {files[0]}; {len(files) - 1} figures")
    return 0
