"""``vpi-marl ncap``: the Euro NCAP pedestrian tests for a vehicle stack (docs/ncap.md).

Every test point of the chosen tests (default: all of the protocol's) is run once; the
table gives each test's score, ``--out`` gets ``results.csv`` (one row per point),
``report.md`` (a table per test) and one chart per test. Exit code 1 when a test point
failed (its row says why; the others ran).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from vpi_marl.cli.common import add_layer_flags, add_preset_flag, add_set_flag, layer_specs, table
from vpi_marl.ncap.protocol import PROTOCOL_NAMES, PROTOCOLS, tests_of
from vpi_marl.ncap.report import (
    APPROXIMATION,
    avoided,
    charts,
    markdown,
    scores,
    test_names,
    write_csv,
)
from vpi_marl.ncap.run import run_tests
from vpi_marl.specs import spec_label

#: The kinds each test sets itself: its target and its scenario.
SET_BY_THE_TEST = ("pedestrian", "scenario")


def add_parser(sub: Any) -> None:
    """Add the ``ncap`` command to ``sub``."""
    parser = sub.add_parser(
        "ncap",
        help="the Euro NCAP pedestrian tests (CPNA, CPFA, CPNCO, CPLA) for a vehicle",
        description="Run the Euro NCAP AEB pedestrian tests for a vehicle stack: each test "
        "at each of its protocol's speeds, the target on its fixed path timed to meet "
        "the vehicle at the impact location. Reports per test and speed whether the "
        "collision was avoided, else the impact speed and the speed reduction, the "
        "colour band, and an approximate score. " + APPROXIMATION,
    )
    parser.add_argument(
        "--tests",
        default=None,
        metavar="NAMES",
        help="comma-separated tests, e.g. CPNA-25,CPFA-50 (default: all of the protocol's)",
    )
    parser.add_argument(
        "--protocol",
        choices=PROTOCOLS,
        default="v4.5.1",
        help="v4.5.1: AEB VRU test protocol v4.5.1 (speeds 10-60 km/h in 5 km/h steps); "
        "2026: Crash Avoidance - Frontal Collisions v1.1 (10 km/h steps, CPNA-50 added)",
    )
    parser.add_argument(
        "--impact",
        type=float,
        default=None,
        metavar="PERCENT",
        help="impact location for every test, in [0, 100] %% of the vehicle width from "
        "the target's side (default: each test's own, e.g. 25 for CPNA-25)",
    )
    parser.add_argument("--out", default="results/ncap", help="output directory")
    add_preset_flag(parser)
    add_set_flag(parser)
    add_layer_flags(
        parser,
        defaults={"vehicle": "oac"},
        helps={kind: "set by each test (its target and its scenario)" for kind in SET_BY_THE_TEST},
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the grid, print the scores, write the report."""
    specs = layer_specs(args)
    refused = [kind for kind in SET_BY_THE_TEST if kind in specs]
    if refused:
        raise ValueError(
            f"--{refused[0]}: each NCAP test sets its own {', '.join(refused)} (the target "
            "on its path, the test's scenario); give the vehicle's layers only"
        )
    specs.setdefault("vehicle", "oac")
    tests = tests_of(args.protocol, args.tests)
    start = time.perf_counter()
    points = run_tests(tests, args.protocol, args.preset, specs, dict(args.set), args.impact)
    elapsed = time.perf_counter() - start
    vehicle = spec_label(specs["vehicle"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(points, out / "results.csv")
    (out / "report.md").write_text(markdown(points, vehicle, args.protocol))
    figures = charts(points, out, vehicle)
    summary = scores(points)
    rows = []
    for name in test_names(points):
        mine = [p for p in points if p.test == name]
        rows.append(
            [
                name,
                len(mine),
                avoided(mine),
                " ".join(f"{p.speed_kmh:g}:{p.colour[0].upper()}" for p in mine),
                summary[name],
            ]
        )
    impact = "" if args.impact is None else f", impact at {args.impact:g} %"
    print(
        f"vehicle {vehicle}, {PROTOCOL_NAMES[args.protocol]} (approximation), preset "
        f"{args.preset!r}{impact}: {len(points)} test points in {elapsed:.1f} s"
    )
    print(table(["test", "points", "avoided", "colour by speed [km/h]", "score"], rows))
    print(f"score over the tests: {summary['all']:.2f} (approximate)")
    print(f"results: {out / 'results.csv'}; report: {out / 'report.md'}; charts: {len(figures)}")
    failed = [p for p in points if p.error is not None]
    for point in failed:
        print(f"failed: {point.test} at {point.speed_kmh:g} km/h: {point.error}")
    return 1 if failed else 0
