"""``vpi-marl calibrate``: fit a preset file to a VCI dataset (docs/calibration.md)."""

from __future__ import annotations

import argparse
import shlex
import time
import warnings
from pathlib import Path
from typing import Any

from vpi_marl.calibration import FITS, REPULSION_RESAMPLES, calibrate, resolve_base
from vpi_marl.cli.common import add_dataset_arguments, table
from vpi_marl.params import preset_file_problem
from vpi_marl.vci import LAYOUTS, read_dataset


def add_parser(sub: Any) -> None:
    """Add the ``calibrate`` command to ``sub``."""
    parser = sub.add_parser(
        "calibrate",
        help="fit the pedestrian parameters to a VCI dataset and write a preset file",
        description="Fit the desired walking speed (ped_speed_mean, ped_speed_std), the "
        "vehicle repulsion (repulsion_strength, repulsion_decay; CITR's clips with the "
        "cart) and the gap threshold (gap_mean, gap_std; DUT's crosswalk) to a clone of a "
        "VCI dataset, print each estimate with its standard error and the data it used, "
        "and write a preset file (--preset FILE reads it). A fit the dataset cannot make "
        "keeps the base's values, with a warning (an error with --fit).",
    )
    add_dataset_arguments(parser, LAYOUTS)
    parser.add_argument(
        "--out", required=True, metavar="FILE.toml", help="the preset file to write"
    )
    parser.add_argument(
        "--base",
        default="paper",
        help="the preset the file starts from: paper, reference or a preset file (.toml); "
        "default paper",
    )
    parser.add_argument(
        "--fit",
        action="append",
        choices=list(FITS),
        help="run only this fit (repeatable; default: every fit the dataset allows)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seeds the bootstraps (default 0)")
    parser.add_argument(
        "--resamples",
        type=int,
        default=REPULSION_RESAMPLES,
        help=f"bootstrap refits for the repulsion's errors (default {REPULSION_RESAMPLES})",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Fit, print the estimates and write the preset file."""
    out = Path(args.out)
    problem = preset_file_problem(out)  # checked before the fit, not when writing after it
    if problem is not None:
        raise ValueError(f"--out {args.out!r}: {problem}")
    try:
        base = resolve_base(args.base)
    except ValueError as error:
        raise ValueError(f"--base {args.base!r}: {error}") from None
    if not (args.resamples == 0 or args.resamples >= 2):
        raise ValueError(
            f"--resamples {args.resamples}: expected 0 (no standard errors for the "
            "repulsion) or an integer >= 2"
        )
    started = time.perf_counter()
    dataset = read_dataset(args.dataset, args.path, fps=args.fps)
    for file in dataset.missing:
        print(f"missing: {file} (its clip's pedestrians are not counted)")
    result = calibrate(dataset, base, args.fit, args.seed, args.resamples)
    rows = [
        [e.name, result.base_values[e.name], e.value, e.stderr, e.data or "-"]
        for e in result.estimates
    ]
    print(f"calibrated on {args.dataset} at {args.path} (base {args.base}, seed {args.seed})")
    print(table(["parameter", "base", "estimate", "std error", "data"], rows))
    by_name = {e.name: e for e in result.estimates}
    for fit, names in FITS.items():
        if names[0] not in by_name:
            continue
        first = by_name[names[0]]
        if first.value is not None:
            print(f"{fit}: {first.note}")
            continue
        for name in names:
            warnings.warn(
                f"{name} not estimated (the base's {result.base_values[name]!r} is kept): "
                f"{first.note}",
                stacklevel=1,
            )
    command = shlex.join(_command(args))
    try:
        result.write(
            out,
            header=[command, "each line: the estimate, its standard error and the data it used"],
        )
    except ValueError as error:
        raise ValueError(f"--out {args.out!r}: {error}") from None
    print(f"wrote {out} in {time.perf_counter() - started:.1f} s (use --preset {out})")
    return 0


def _command(args: argparse.Namespace) -> list[str]:
    """The command line that gives the same file: every option, the defaults spelled out."""
    words = ["vpi-marl", "calibrate", "--dataset", args.dataset, str(args.path)]
    words += ["--out", str(args.out), "--base", str(args.base), "--seed", str(args.seed)]
    words += ["--resamples", str(args.resamples)]
    for fit in args.fit or ():
        words += ["--fit", fit]
    return words + ([] if args.fps is None else ["--fps", repr(args.fps)])
