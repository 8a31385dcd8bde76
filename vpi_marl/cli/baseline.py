"""``vpi-marl baseline``: the paper's experiment (grid x conditions x replicates) and its report.

The experiment comes from the flags, from a TOML experiment file (``--config``), or
both: a flag given on the command line replaces the file's value (the base layers and
the ``--set`` parameters kind by kind and name by name; ``--controllers`` and
``--condition`` replace the file's conditions).
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any

from vpi_marl.cli.common import (
    add_layer_flags,
    add_preset_flag,
    add_set_flag,
    floats_arg,
    layer_specs,
)
from vpi_marl.kinds import KINDS

if TYPE_CHECKING:
    from vpi_marl.experiments.config import ExperimentConfig


def add_parser(sub: Any) -> None:
    """Add the ``baseline`` command to ``sub``."""
    baseline = sub.add_parser(
        "baseline",
        help="the paper's experiment: grid x conditions",
        description="The paper's experiment: every condition (a full set of layers; by "
        "default VKC, OAC and MPC) on every cell of the grid, --episodes replicates each, "
        "then its report. Flags given here replace the --config file's values.",
    )
    add_experiment_arguments(baseline, episodes=200, out="results/baseline-PRESET")
    baseline.set_defaults(func=run)


def add_experiment_arguments(parser: argparse.ArgumentParser, *, episodes: int, out: str) -> None:
    """Add the flags ``baseline`` and ``evaluate`` share: the experiment and how to run it.

    The experiment's flags default to None ("not given"): :func:`experiment_fields`
    then takes the ``--config`` file's value, else the experiment's default
    (``episodes`` replicates). ``out`` is the default run directory, for the help.
    """
    parser.add_argument(
        "--config",
        metavar="FILE",
        help="a TOML experiment file (docs/experiments.md); the flags given replace its values",
    )
    add_preset_flag(
        parser,
        default=None,
        help="a preset's name or a preset file (.toml); default: the experiment file's, else paper",
    )
    parser.add_argument(
        "--episodes", type=int, help=f"replicates per condition and cell (default {episodes})"
    )
    parser.add_argument("--d-front", type=floats_arg, help="e.g. 11.5,21.5 [m]")
    parser.add_argument("--speeds", type=floats_arg, help="e.g. 2,10 [m/s]")
    parser.add_argument(
        "--controllers",
        metavar="NAMES",
        help="conditions named after vehicle controllers, e.g. vkc,oac (default vkc,oac,mpc "
        "when neither --condition nor the file gives conditions)",
    )
    parser.add_argument(
        "--condition",
        action="append",
        default=[],
        metavar="NAME=KIND=SPEC[;KIND=SPEC...]",
        help="a condition and its layers, e.g. 'mpc-kalman=vehicle=mpc;predictor=kalman:"
        "sigma_a=0.5' (the kinds not given: the base layers, then the defaults); repeatable",
    )
    parser.add_argument("--seed", type=int, help="default 0")
    add_set_flag(parser)
    parser.add_argument(
        "--workers", type=int, default=2, help="worker processes, or Ray tasks (default 2)"
    )
    parser.add_argument("--backend", default="process", choices=["process", "ray"])
    parser.add_argument(
        "--engine",
        default="batched",
        choices=["batched", "single"],
        help="batched: each chunk's episodes of a condition stepped together as arrays "
        "(default); single: one episode at a time. The same results either way",
    )
    parser.add_argument("--ray-address", help="an existing Ray cluster (default: local)")
    parser.add_argument("--out", help=f"run directory (default {out})")
    parser.add_argument("--resume", action="store_true", help="continue a stored run")
    parser.add_argument(
        "--retry-failed", action="store_true", help="resume, running failed episodes again"
    )
    parser.set_defaults(default_episodes=episodes)
    add_layer_flags(
        parser,
        helps={
            kind.name: f"the {kind.role}'s {kind.stage} layer of every condition that does "
            f"not give its own (default {kind.default})"
            for kind in KINDS
        },
    )
    parser.add_argument(
        "--car-following",
        metavar="SPEC",
        help="on a crowd scenario: the vehicle layer that caps a vehicle behind a leader, "
        "for every condition that does not give its own, or none (default idm)",
    )


def experiment_fields(args: argparse.Namespace) -> dict[str, Any]:
    """The :class:`~vpi_marl.experiments.config.ExperimentConfig` fields the arguments give.

    The ``--config`` file's fields, with the flags given on top: ``--preset``,
    ``--episodes``, ``--d-front``, ``--speeds`` and ``--seed`` replace the file's;
    ``--controllers`` (conditions named after the controllers) and ``--condition``
    (in that order) replace its conditions; the layer flags replace its base layers
    kind by kind, and ``--set`` its parameters name by name. Fields neither gives are
    left out (the experiment's defaults apply).

    Raises:
        ValueError: for a file that cannot be read or is not an experiment, a
            condition or layer that does not parse.
    """
    from vpi_marl.experiments.config import (
        checked_entry,
        controller_conditions,
        parse_condition_entry,
        parse_condition_text,
        read_experiment_file,
    )
    from vpi_marl.experiments.crowds import CAR_FOLLOWING

    fields: dict[str, Any] = read_experiment_file(args.config) if args.config else {}
    given = {
        "preset": args.preset,
        "episodes": args.episodes,
        "d_fronts": args.d_front,
        "speeds": args.speeds,
        "seed": args.seed,
    }
    fields.update({name: value for name, value in given.items() if value is not None})
    if args.controllers is not None or args.condition:
        names = (args.controllers or "").split(",")
        conditions = controller_conditions(n.strip() for n in names if n.strip())
        fields["conditions"] = (*conditions, *map(parse_condition_text, args.condition))
    layers = layer_specs(args)
    if args.car_following is not None:
        try:
            layers[CAR_FOLLOWING] = parse_condition_entry(CAR_FOLLOWING, args.car_following)
            checked_entry(CAR_FOLLOWING, layers[CAR_FOLLOWING])
        except ValueError as error:
            raise ValueError(f"--car-following {args.car_following!r}: {error}") from None
    if layers:
        fields["layers"] = {**fields.get("layers", {}), **layers}
    if args.set:
        fields["overrides"] = {**fields.get("overrides", {}), **dict(args.set)}
    fields.setdefault("episodes", args.default_episodes)
    return fields


def run(args: argparse.Namespace) -> int:
    """Run (or resume) the experiment, then write its report."""
    from vpi_marl.experiments.config import ExperimentConfig

    config = ExperimentConfig(**experiment_fields(args))
    return run_and_report(config, args.out or f"results/baseline-{config.preset}", args)


def run_and_report(config: ExperimentConfig, out: str, args: argparse.Namespace) -> int:
    """Run (or resume) ``config`` into ``out``, print the summary and write the report."""
    from tqdm import tqdm

    from vpi_marl.experiments.baseline import run_experiment
    from vpi_marl.experiments.results import build_outputs

    bar: Any = None  # made at the first stored chunk: no bar for input that is refused

    def progress(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, unit="ep", desc="episodes", smoothing=0.1)
        bar.update(done - bar.n)

    try:
        summary = run_experiment(
            config,
            out,
            workers=args.workers,
            backend=args.backend,
            ray_address=args.ray_address,
            resume=args.resume or args.retry_failed,
            retry_failed=args.retry_failed,
            progress=progress,
            engine=args.engine,
        )
    except KeyboardInterrupt:
        print(
            f"interrupted: the episodes stored in {out} are kept; run the same command with "
            "--resume to go on",
            file=sys.stderr,
        )
        return 130
    finally:
        if bar is not None:
            bar.close()
    print(
        f"{summary.ran} episodes in {summary.wall_time:.1f} s "
        f"({summary.episodes_per_second:,.0f} episodes/s, {args.workers} workers, "
        f"{args.backend}, {args.engine} engine); {summary.skipped} already stored; "
        f"{summary.failed} failed now, {summary.failed_in_store} failed in the store"
        + (" (rerun them with --retry-failed)" if summary.failed_in_store else "")
    )
    outputs = build_outputs(out)
    print(f"results: {outputs['csv']}; report: {outputs['report']}; figures: {out}/figures/")
    return 0 if summary.failed_in_store == 0 else 1
