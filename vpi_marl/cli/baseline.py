"""``vpi-marl baseline``: the paper's experiment (grid x conditions x replicates) and its report."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from vpi_marl.cli.common import add_set_flag, floats_arg
from vpi_marl.params import PRESETS

if TYPE_CHECKING:
    from vpi_marl.experiments.baseline import ExperimentConfig


def add_parser(sub: Any) -> None:
    """Add the ``baseline`` command to ``sub``."""
    baseline = sub.add_parser("baseline", help="the paper's experiment: grid x controllers")
    baseline.add_argument("--preset", default="paper", choices=list(PRESETS))
    baseline.add_argument("--episodes", type=int, default=200, help="replicates per condition")
    baseline.add_argument("--d-front", type=floats_arg, default=(), help="e.g. 11.5,21.5 [m]")
    baseline.add_argument("--speeds", type=floats_arg, default=(), help="e.g. 2,10 [m/s]")
    baseline.add_argument("--controllers", default="vkc,oac,mpc")
    baseline.add_argument("--predictor", default="constant_velocity")
    baseline.add_argument("--workers", type=int, default=2)
    baseline.add_argument("--backend", default="process", choices=["process", "ray"])
    baseline.add_argument("--ray-address", help="an existing Ray cluster (default: local)")
    baseline.add_argument("--seed", type=int, default=0)
    add_set_flag(baseline)
    baseline.add_argument("--out", help="run directory (default results/baseline-PRESET)")
    baseline.add_argument("--resume", action="store_true", help="continue a stored run")
    baseline.add_argument(
        "--retry-failed", action="store_true", help="resume, running failed episodes again"
    )
    baseline.set_defaults(func=run)


def experiment_config(args: argparse.Namespace, **settings: Any) -> ExperimentConfig:
    """The experiment the ``baseline`` / ``evaluate`` arguments ask for.

    ``settings`` add to or replace the fields (``preset``, ``overrides``, ``learned``).
    """
    from vpi_marl.experiments.baseline import ExperimentConfig

    fields: dict[str, Any] = {
        "preset": args.preset,
        "episodes": args.episodes,
        "d_fronts": args.d_front,
        "speeds": args.speeds,
        "controllers": tuple(c.strip() for c in args.controllers.split(",") if c.strip()),
        "predictor": args.predictor,
        "seed": args.seed,
        "overrides": dict(args.set),
    }
    return ExperimentConfig(**{**fields, **settings})


def run(args: argparse.Namespace) -> int:
    """Run (or resume) the paper's experiment, then write its report."""
    config = experiment_config(args)
    return run_and_report(config, args.out or f"results/baseline-{args.preset}", args)


def run_and_report(config: Any, out: str, args: argparse.Namespace) -> int:
    """Run (or resume) ``config`` into ``out``, print the summary and write the report."""
    from tqdm import tqdm

    from vpi_marl.experiments.baseline import run_experiment
    from vpi_marl.experiments.results import build_outputs

    with tqdm(total=None, unit="ep", desc="episodes", smoothing=0.1) as bar:

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        summary = run_experiment(
            config,
            out,
            workers=args.workers,
            backend=args.backend,
            ray_address=args.ray_address,
            resume=args.resume or args.retry_failed,
            retry_failed=args.retry_failed,
            progress=progress,
        )
    print(
        f"{summary.ran} episodes in {summary.wall_time:.1f} s "
        f"({summary.episodes_per_second:,.0f} episodes/s, {args.workers} workers, "
        f"{args.backend}); {summary.skipped} already stored; {summary.failed} failed now, "
        f"{summary.failed_in_store} failed in the store"
        + (" (rerun them with --retry-failed)" if summary.failed_in_store else "")
    )
    outputs = build_outputs(out, {"workers": args.workers})
    print(f"results: {outputs['csv']}; report: {outputs['report']}; figures: {out}/figures/")
    return 0 if summary.failed_in_store == 0 else 1
