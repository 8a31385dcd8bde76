"""``vpi-marl evaluate``: a trained policy next to the built-in controllers, on the grid."""

from __future__ import annotations

import argparse
import warnings
from typing import Any

from vpi_marl.cli.baseline import experiment_config, run_and_report
from vpi_marl.cli.common import add_set_flag, floats_arg, table
from vpi_marl.params import PARAM_NAMES, PRESETS

#: Grid parameters of a checkpoint's env record that ``evaluate`` does not apply: the
#: evaluation grid is the preset's unless ``--d-front`` / ``--speeds`` are given.
GRID_PARAMS = ("d_front_grid", "speed_grid")


def add_parser(sub: Any) -> None:
    """Add the ``evaluate`` command to ``sub``."""
    evaluate = sub.add_parser(
        "evaluate",
        help="a trained policy next to VKC, OAC and MPC on the experiment's grid",
        description="A trained policy next to VKC, OAC and MPC on the experiment's grid. The "
        "model parameters the checkpoints were trained with (their --set overrides) apply "
        "by default; --set replaces one, with a warning. A grid restriction of the training "
        "run (its --d-front / --speeds) does not: the grid is the preset's unless "
        "--d-front / --speeds are given here.",
    )
    evaluate.add_argument("--vehicle-policy", metavar="CKPT", help="the vehicle's checkpoint")
    evaluate.add_argument("--pedestrian-policy", metavar="CKPT", help="the pedestrian's")
    evaluate.add_argument(
        "--vehicle", help="the built-in controller facing a learned pedestrian (default oac)"
    )
    evaluate.add_argument("--name", default="learned", help="the learned condition's name")
    evaluate.add_argument("--preset", choices=list(PRESETS), help="default: the checkpoint's")
    evaluate.add_argument("--episodes", type=int, default=50, help="replicates per condition")
    evaluate.add_argument(
        "--d-front",
        type=floats_arg,
        default=(),
        help="e.g. 11.5,21.5 [m] (default: the preset's grid, not the training run's)",
    )
    evaluate.add_argument(
        "--speeds",
        type=floats_arg,
        default=(),
        help="e.g. 2,10 [m/s] (default: the preset's grid, not the training run's)",
    )
    evaluate.add_argument("--controllers", default="vkc,oac,mpc", help="the baselines")
    evaluate.add_argument("--predictor", default="constant_velocity")
    evaluate.add_argument("--workers", type=int, default=2)
    evaluate.add_argument("--backend", default="process", choices=["process", "ray"])
    evaluate.add_argument("--ray-address", help="an existing Ray cluster (default: local)")
    evaluate.add_argument("--seed", type=int, default=0)
    add_set_flag(evaluate)
    evaluate.add_argument("--out", default="results/evaluate", help="run directory")
    evaluate.add_argument("--resume", action="store_true", help="continue a stored run")
    evaluate.add_argument(
        "--retry-failed", action="store_true", help="resume, running failed episodes again"
    )
    evaluate.set_defaults(func=run)


def _trained_settings(
    args: argparse.Namespace,
) -> tuple[str | None, dict[str, Any], dict[str, Any]]:
    """The preset, learned-condition spec and parameter overrides of the checkpoints.

    The overrides are the ones the policies were trained with, then the user's ``--set``
    (a warning when it replaces a trained value). Raises ValueError when two checkpoints
    were trained with different values of one parameter.
    """
    from vpi_marl.policies import load_checkpoint

    spec: dict[str, Any] = {}
    preset = args.preset
    trained_overrides: dict[str, tuple[Any, str]] = {}  # name -> (value, checkpoint)
    for role, path in (("vehicle", args.vehicle_policy), ("pedestrian", args.pedestrian_policy)):
        if not path:
            continue
        checkpoint = load_checkpoint(path)
        checkpoint.policy(role)
        spec[f"{role}_policy"] = path
        trained = checkpoint.env.get("preset")
        if preset is None:
            preset = trained
        elif trained is not None and trained != preset:
            warnings.warn(
                f"{path} was trained on preset {trained!r}, evaluated on {preset!r}",
                RuntimeWarning,
                stacklevel=1,
            )
        for name, value in checkpoint_overrides(checkpoint.env).items():
            first = trained_overrides.setdefault(name, (value, path))
            if first[0] != value:
                raise ValueError(
                    f"evaluate: {first[1]} was trained with {name} = {first[0]!r}, {path} "
                    f"with {name} = {value!r}; choose one with --set {name}=VALUE"
                )
    overrides = {name: value for name, (value, _) in trained_overrides.items()}
    for name, value in args.set:
        if name in trained_overrides and trained_overrides[name][0] != value:
            value_trained, path = trained_overrides[name]
            warnings.warn(
                f"--set {name}={value!r} replaces {name} = {value_trained!r}, with which "
                f"{path} was trained",
                RuntimeWarning,
                stacklevel=1,
            )
        overrides[name] = value
    return preset, spec, overrides


def run(args: argparse.Namespace) -> int:
    """The baseline experiment with a learned condition next to the built-in controllers."""
    from vpi_marl.experiments import store
    from vpi_marl.experiments.report import overall_summary

    if not args.vehicle_policy and not args.pedestrian_policy:
        raise ValueError("evaluate: give --vehicle-policy and/or --pedestrian-policy")
    if args.vehicle and args.vehicle_policy:
        raise ValueError("evaluate: --vehicle names the controller when there is no vehicle policy")
    preset, spec, overrides = _trained_settings(args)
    if args.vehicle:
        spec["vehicle"] = args.vehicle
    config = experiment_config(
        args, preset=preset or "paper", overrides=overrides, learned={args.name: spec}
    )
    status = run_and_report(config, args.out, args)
    connection = store.connect(args.out)
    try:
        rows = list(store.read_rows(connection))
    finally:
        connection.close()
    headers = ["condition", "episodes", "collision rate", "mean speed [m/s]", "max |a| [m/s^2]"]
    headers += ["waiting [s]", "accepted gap [s]"]
    print(table(headers, [list(row.values()) for row in overall_summary(rows)]))
    return status


def checkpoint_overrides(env: dict[str, Any]) -> dict[str, Any]:
    """The model-parameter overrides of a checkpoint's env record, without the grid.

    ``env`` holds the ``crossing_v0`` arguments of the training run: the preset, the layer
    names and other env options, and parameters by name. The sampling grid
    (:data:`GRID_PARAMS`) is left out: evaluation runs over its own grid.
    """
    return {
        name: value
        for name, value in env.items()
        if name in PARAM_NAMES and name not in GRID_PARAMS
    }
