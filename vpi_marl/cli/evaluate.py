"""``vpi-marl evaluate``: a trained policy next to the built-in controllers, on the grid."""

from __future__ import annotations

import argparse
import shlex
import warnings
from typing import TYPE_CHECKING, Any

from vpi_marl.cli.baseline import add_experiment_arguments, experiment_fields, run_and_report
from vpi_marl.cli.common import table
from vpi_marl.kinds import KIND_NAMES
from vpi_marl.params import PARAM_NAMES
from vpi_marl.specs import spec_label, spec_text

if TYPE_CHECKING:
    from vpi_marl.policies import Checkpoint

#: Grid parameters of a checkpoint's env record that ``evaluate`` does not apply: the
#: evaluation grid is the preset's unless ``--d-front`` / ``--speeds`` are given.
GRID_PARAMS = ("d_front_grid", "speed_grid")


def add_parser(sub: Any) -> None:
    """Add the ``evaluate`` command to ``sub``."""
    evaluate = sub.add_parser(
        "evaluate",
        help="a trained policy next to VKC, OAC and MPC on the experiment's grid",
        description="A trained policy next to VKC, OAC and MPC (or the --controllers, "
        "--condition or --config file's conditions) on the experiment's grid: one more "
        "condition, named by --name, whose pedestrian and/or vehicle layer is the "
        "registered 'policy' layer of the checkpoint. The model parameters the "
        "checkpoints were trained with (their --set overrides) apply by default; --set "
        "replaces one, with a warning. A grid restriction of the training run (its "
        "--d-front / --speeds) does not: the grid is the preset's unless --d-front / "
        "--speeds are given here.",
    )
    evaluate.add_argument("--vehicle-policy", metavar="CKPT", help="the vehicle's checkpoint")
    evaluate.add_argument("--pedestrian-policy", metavar="CKPT", help="the pedestrian's")
    evaluate.add_argument("--name", default="learned", help="the learned condition's name")
    add_experiment_arguments(evaluate, episodes=50, out="results/evaluate")
    evaluate.set_defaults(func=run)


def _trained_settings(
    args: argparse.Namespace,
    checkpoints: dict[str, tuple[str, Checkpoint]],
    preset: str | None,
    overrides: dict[str, Any],
) -> tuple[str | None, dict[str, Any]]:
    """The preset and parameter overrides of the evaluation, with the checkpoints'.

    ``checkpoints`` are ``role -> (path, checkpoint)``; ``preset`` and ``overrides`` are
    the user's (flags and file). The checkpoints give the preset when the user does not
    (a warning when they differ) and the overrides they were trained with, which the
    user's replace with a warning. Raises ValueError when two checkpoints were trained
    with different values of one parameter.
    """
    trained_overrides: dict[str, tuple[Any, str]] = {}  # name -> (value, checkpoint)
    for path, checkpoint in checkpoints.values():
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
    out = {name: value for name, (value, _) in trained_overrides.items()}
    from_flags = {name for name, _ in args.set}
    for name, value in overrides.items():
        if name in trained_overrides and trained_overrides[name][0] != value:
            value_trained, path = trained_overrides[name]
            given = "--set " if name in from_flags else f"{args.config}: overrides."
            warnings.warn(
                f"{given}{name}={value!r} replaces {name} = {value_trained!r}, with which "
                f"{path} was trained",
                RuntimeWarning,
                stacklevel=1,
            )
        out[name] = value
    return preset, out


def run(args: argparse.Namespace) -> int:
    """The experiment with a learned condition next to the others."""
    from vpi_marl.experiments.config import (
        PAPER_CONDITIONS,
        Condition,
        ExperimentConfig,
        stored_conditions,
    )
    from vpi_marl.experiments.report.whole_grid import OVERALL_COLUMNS, overall_summary
    from vpi_marl.experiments.store import read_run
    from vpi_marl.policies import load_checkpoint, policy_spec

    if not args.vehicle_policy and not args.pedestrian_policy:
        raise ValueError("evaluate: give --vehicle-policy and/or --pedestrian-policy")
    fields = experiment_fields(args)
    if args.vehicle_policy and "vehicle" in fields.get("layers", {}):
        raise ValueError(
            "evaluate: --vehicle names the controller when there is no vehicle policy (a "
            "base vehicle layer, of the flags or the file, faces a learned pedestrian)"
        )
    conditions = fields.get("conditions", PAPER_CONDITIONS)
    if any(condition.name == args.name for condition in conditions):
        raise ValueError(
            f"evaluate: --name {args.name!r} is also a controller's or condition's name; "
            "choose another"
        )
    checkpoints = {}  # role -> (path, checkpoint), each read once
    for role, path in (("vehicle", args.vehicle_policy), ("pedestrian", args.pedestrian_policy)):
        if path:
            checkpoints[role] = (path, load_checkpoint(path))
            checkpoints[role][1].policy(role)  # it holds the role's policy
    learned = Condition(args.name, {role: policy_spec(p) for role, (p, _) in checkpoints.items()})
    fields["conditions"] = (*conditions, learned)
    preset, fields["overrides"] = _trained_settings(
        args, checkpoints, fields.get("preset"), fields.get("overrides", {})
    )
    _warn_other_layers(args.name, checkpoints, learned.specs(fields.get("layers")))
    _say_trained_parameters(checkpoints, fields["overrides"])
    fields["preset"] = preset or "paper"
    out = args.out or "results/evaluate"
    status = run_and_report(ExperimentConfig(**fields), out, args)
    stored, rows = read_run(out)
    summary = overall_summary(rows, list(stored_conditions(stored)))
    keys = [key for key, _ in OVERALL_COLUMNS]
    print(table([h for _, h in OVERALL_COLUMNS], [[row[k] for k in keys] for row in summary]))
    return status


def _say_trained_parameters(
    checkpoints: dict[str, tuple[str, Checkpoint]], overrides: dict[str, Any]
) -> None:
    """Print the checkpoints' parameters the evaluation applies: to every condition.

    Parameters are the model's, not one condition's: a policy trained with an MPC weight,
    say, also changes the MPC it is compared with.
    """
    trained = {
        name: value
        for _, checkpoint in checkpoints.values()
        for name, value in checkpoint_overrides(checkpoint.env).items()
        if overrides.get(name) == value
    }
    if trained:
        listed = ", ".join(f"{name} = {value!r}" for name, value in sorted(trained.items()))
        print(
            f"every condition, the baselines' included, runs with the parameters the policy "
            f"was trained with: {listed} (--set NAME=VALUE replaces one)"
        )


def _warn_other_layers(
    name: str, checkpoints: dict[str, tuple[str, Checkpoint]], evaluated: dict[str, Any]
) -> None:
    """Warn for each layer a checkpoint was trained with that the learned condition replaces.

    ``evaluated`` are the learned condition ``name``'s specs by kind; a checkpoint's env
    record names the layers of its training run (``"learned"`` for the trained roles).
    """
    from vpi_marl.experiments.config import spec_config

    for role, (path, checkpoint) in checkpoints.items():
        trained = checkpoint.env
        for kind in KIND_NAMES:
            if kind not in trained or trained[kind] == "learned" or kind == role:
                continue
            was, now = spec_label(trained[kind]), spec_label(spec_config(evaluated[kind]))
            if was != now:
                flag = shlex.quote(f"{kind}={spec_text(trained[kind])}")
                warnings.warn(
                    f"{path} was trained with {kind} = {was!r}, the {name!r} condition "
                    f"runs {now!r} (give --layer {flag} to evaluate it as trained)",
                    RuntimeWarning,
                    stacklevel=1,
                )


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
