"""``vpi-marl calibrate``: fit a preset file to a VCI dataset (docs/calibration.md)."""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path
from typing import Any

from vpi_marl.calibration import FITS, REPULSION_RESAMPLES, calibrate, resolve_base
from vpi_marl.cli.common import add_dataset_arguments, table
from vpi_marl.params import is_preset_file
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
    if not is_preset_file(out):
        raise ValueError(f"--out {args.out!r}: a preset file's name must end in .toml")
    if not out.parent.is_dir():
        raise ValueError(f"--out {args.out!r}: no such directory {str(out.parent)!r}")
    if out.is_dir():  # checked before the fit, not when writing after it
        raise ValueError(f"--out {args.out!r}: a directory; expected a preset file to write")
    try:
        resolve_base(args.base)
    except ValueError as error:
        raise ValueError(f"--base {args.base!r}: {error}") from None
    started = time.perf_counter()
    dataset = read_dataset(args.dataset, args.path, fps=args.fps)
    result = calibrate(dataset, args.base, args.fit, args.seed, args.resamples)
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
    result.write(
        out,
        header=[
            f"vpi-marl calibrate --dataset {args.dataset} {args.path} --base {args.base} "
            f"--seed {args.seed}",
            "each line: the estimate, its standard error and the data it used",
        ],
    )
    print(f"wrote {out} in {time.perf_counter() - started:.1f} s (use --preset {out})")
    return 0
