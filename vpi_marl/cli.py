"""The ``vpi-marl`` command: demo, episode, baseline, evaluate, report, plugins, and more."""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vpi_marl import registry
from vpi_marl.params import PARAM_NAMES, PRESETS, describe_params, make_params, parse_override
from vpi_marl.predictor_eval import evaluate_predictors
from vpi_marl.runner import EpisodeResult, run_episode
from vpi_marl.simulation import QUALITATIVE_SCENARIO, Simulation

if TYPE_CHECKING:
    from vpi_marl.experiments.baseline import ExperimentConfig

#: Grid parameters of a checkpoint's env record that ``evaluate`` does not apply: the
#: evaluation grid is the preset's unless ``--d-front`` / ``--speeds`` are given.
GRID_PARAMS = ("d_front_grid", "speed_grid")


def _format(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        text = "inf" if math.isinf(value) else f"{value:.2f}"
        return "0.00" if text == "-0.00" else text
    return str(value)


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    cells = [[_format(v) for v in row] for row in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) for i, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True)).rstrip()]
    lines.append("  ".join("-" * w for w in widths))
    lines += [
        "  ".join(
            c.rjust(w) if isinstance(v, int | float) and not isinstance(v, bool) else c.ljust(w)
            for v, c, w in zip(row, cells_row, widths, strict=True)
        ).rstrip()
        for row, cells_row in zip(rows, cells, strict=True)
    ]
    return "\n".join(lines)


def built_in_controllers() -> list[str]:
    """Every registered vehicle controller that does not take RL actions.

    Judged by :func:`vpi_marl.registry.takes_actions`; a controller whose factory fails
    is left out (with a warning) rather than failing the demo.
    """
    names = []
    for name in registry.names("vehicle"):
        try:
            learned = registry.takes_actions("vehicle", name)
        except Exception as error:  # a third party's broken factory must not stop the demo
            warnings.warn(f"vehicle {name!r} left out: {error}", RuntimeWarning, stacklevel=2)
            continue
        if not learned:
            names.append(name)
    return names


def cmd_demo(args: argparse.Namespace) -> int:
    """The paper's qualitative scenario under every built-in vehicle controller."""
    presets = list(PRESETS) if args.preset == "all" else [args.preset]
    scenario = ", ".join(f"{k} = {v}" for k, v in QUALITATIVE_SCENARIO.items())
    print(f"The paper's qualitative scenario: {scenario}")
    headers = [
        "controller",
        "collision",
        "min distance [m]",
        "mean speed [m/s]",
        "max |a| [m/s^2]",
        "min speed [m/s]",
        "crossing starts [s]",
    ]
    for preset in presets:
        rows = []
        for controller in built_in_controllers():
            m = run_episode(preset, vehicle=controller, options=QUALITATIVE_SCENARIO).metrics
            rows.append(
                [
                    controller,
                    m["collided"],
                    m["min_distance"],
                    m["mean_speed"],
                    m["max_abs_accel"],
                    m["min_vehicle_speed"],
                    m["crossing_start_time"],
                ]
            )
        print(f"\npreset {preset!r}")
        print(_table(headers, rows))
    return 0


def override_arg(text: str) -> tuple[str, Any]:
    """An argparse ``type`` for ``--set NAME=VALUE``: :func:`vpi_marl.params.parse_override`.

    Raises:
        argparse.ArgumentTypeError: with the parser's message, for argparse to report.
    """
    try:
        return parse_override(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from error


def add_set_flag(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """Add the repeatable ``--set NAME=VALUE`` parameter override to ``parser``."""
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        type=override_arg,
        metavar="NAME=VALUE",
        help="override a model parameter (JSON value, else text); repeatable",
    )


def cmd_episode(args: argparse.Namespace) -> int:
    """Run one episode and print its metrics."""
    options = {
        key: value
        for key, value in (
            ("d_front", args.d_front),
            ("vehicle_speed", args.speed),
            ("gap_threshold", args.gap_threshold),
            ("ped_desired_speed", args.ped_speed),
        )
        if value is not None
    }
    overrides = dict(args.set)
    params = make_params(args.preset, **overrides)
    if args.fps is not None and args.video is None:
        raise ValueError(f"--fps {args.fps:g} without --video: the frame rate is the video's")
    if args.plot is not None and Path(args.plot).suffix.lower() != ".png":
        raise ValueError(f"--plot {args.plot!r}: expected a .png file")
    record = args.trajectory is not None or args.plot is not None

    def run(on_step: Callable[[Simulation], None] | None) -> EpisodeResult:
        return run_episode(
            params,
            pedestrian=args.pedestrian,
            vehicle=args.vehicle,
            predictor=args.predictor,
            gap_estimator=args.gap_estimator,
            seed=args.seed,
            options=options,
            record=record,
            on_step=on_step,
        )

    written = []
    if args.video is None:
        result = run(None)
    else:
        from vpi_marl.rendering import Renderer
        from vpi_marl.video import VideoWriter

        renderer = Renderer(params)
        fps = 1.0 / params.dt if args.fps is None else args.fps
        with VideoWriter(args.video, fps) as writer:
            result = run(lambda sim: writer.append(renderer.frame(sim)))
        written.append(
            f"video written to {args.video} ({writer.frames} frames, {writer.fps:g} fps)"
        )
    if args.trajectory is not None:
        result.write_trajectory(args.trajectory)
        written.append(f"trajectory written to {args.trajectory}")
    if args.plot is not None:
        from vpi_marl.experiments.figures import episode_evolution_figure

        episode_evolution_figure(result, args.plot)
        written.append(f"plot written to {args.plot}")
    if args.json:
        print(json.dumps(result.metrics, indent=2))
    else:
        width = max(len(k) for k in result.metrics)
        for key, value in result.metrics.items():
            print(f"{key.ljust(width)}  {_format(value)}")
        for line in written:
            print(line)
    return 0


def cmd_plugins(args: argparse.Namespace) -> int:
    """List every registered layer and every plugin that failed to load."""
    rows = [
        [kind, entry.name, entry.plugin, entry.distribution]
        for kind, entries in registry.layers().items()
        for entry in sorted(entries.values(), key=lambda e: e.name)
    ]
    print(_table(["kind", "name", "plugin", "distribution"], rows))
    failures = registry.failed_plugins()
    if failures:
        print("\nplugins that failed:")
        for failure in failures:
            print(f"  {failure.plugin} ({failure.distribution}): {failure.error}")
    return 0


def cmd_predictors(args: argparse.Namespace) -> int:
    """Compare every registered predictor: open-loop ADE/FDE and closed loop with MPC."""
    scores = evaluate_predictors(args.preset, episodes=args.episodes, seed=args.seed)
    horizon = make_params(args.preset).mpc_horizon
    print(
        f"preset {args.preset!r}, {args.episodes} episodes over the paper's grid, seed "
        f"{args.seed}; ADE/FDE over the MPC horizon ({horizon} steps); closed loop: MPC"
    )
    headers = [
        "predictor",
        "ADE [m]",
        "FDE [m]",
        "predictions",
        "collision rate",
        "mean speed [m/s]",
        "max |a| [m/s^2]",
        "MPC fallbacks/episode",
    ]
    rows = [
        [
            s.predictor,
            s.ade,
            s.fde,
            s.predictions,
            s.collision_rate,
            s.mean_speed,
            s.max_abs_accel,
            s.mpc_infeasible_steps,
        ]
        for s in scores
    ]
    print(_table(headers, rows))
    return 0


def floats_arg(text: str) -> tuple[float, ...]:
    """An argparse ``type``: numbers separated by commas (``--d-front 11.5,21.5``).

    Raises:
        argparse.ArgumentTypeError: for text that is not numbers and commas.
    """
    try:
        return tuple(float(part) for part in text.split(",") if part.strip())
    except ValueError as error:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected numbers separated by commas"
        ) from error


def _experiment_config(args: argparse.Namespace, **settings: Any) -> ExperimentConfig:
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


def cmd_baseline(args: argparse.Namespace) -> int:
    """Run (or resume) the paper's experiment, then write its report."""
    config = _experiment_config(args)
    return _run_and_report(config, args.out or f"results/baseline-{args.preset}", args)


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


def cmd_evaluate(args: argparse.Namespace) -> int:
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
    config = _experiment_config(
        args, preset=preset or "paper", overrides=overrides, learned={args.name: spec}
    )
    status = _run_and_report(config, args.out, args)
    connection = store.connect(args.out)
    try:
        rows = list(store.read_rows(connection))
    finally:
        connection.close()
    headers = ["condition", "episodes", "collision rate", "mean speed [m/s]", "max |a| [m/s^2]"]
    headers += ["waiting [s]", "accepted gap [s]"]
    print(_table(headers, [list(row.values()) for row in overall_summary(rows)]))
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


def _run_and_report(config: Any, out: str, args: argparse.Namespace) -> int:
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


def cmd_report(args: argparse.Namespace) -> int:
    """Rebuild the exports, figures and report of a stored run."""
    from vpi_marl.experiments.results import build_outputs

    outputs = build_outputs(args.directory, compare=args.compare)
    print(f"report: {outputs['report']}; {len(outputs['figures'])} figures")
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    """List every parameter of a preset with its unit."""
    rows = [list(row) for row in describe_params(make_params(args.preset))]
    print(_table(["name", "value", "unit", "meaning"], rows))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``vpi-marl``."""
    parser = argparse.ArgumentParser(
        prog="vpi-marl", description="Vehicle-pedestrian interaction at uncontrolled crossings."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="the paper's qualitative scenario, every controller")
    demo.add_argument("--preset", default="all", choices=[*PRESETS, "all"])
    demo.set_defaults(func=cmd_demo)

    episode = sub.add_parser("episode", help="run one episode and print its metrics")
    episode.add_argument("--preset", default="paper", choices=list(PRESETS))
    episode.add_argument("--pedestrian", default="social_force")
    episode.add_argument("--vehicle", default="oac")
    episode.add_argument("--predictor", default="constant_velocity")
    episode.add_argument("--gap-estimator", default="time_gap")
    episode.add_argument("--d-front", type=float, help="front bumper to crossing line [m]")
    episode.add_argument("--speed", type=float, help="initial and desired vehicle speed [m/s]")
    episode.add_argument("--gap-threshold", type=float, help="accepted gap tau_gap [s]")
    episode.add_argument("--ped-speed", type=float, help="desired walking speed v0 [m/s]")
    episode.add_argument("--seed", type=int, help="seed for whatever is not fixed")
    add_set_flag(episode)
    episode.add_argument("--trajectory", metavar="PATH", help="write per-step rows as JSON")
    episode.add_argument(
        "--video", metavar="PATH", help="write an animation (.gif, or .mp4 with the video extra)"
    )
    episode.add_argument(
        "--fps", type=float, help="frames per second of --video (default 1/dt: real time)"
    )
    episode.add_argument("--plot", metavar="PATH", help="write the state-evolution figure (.png)")
    episode.add_argument("--json", action="store_true", help="print the metrics as JSON")
    episode.set_defaults(func=cmd_episode)

    plugin_list = sub.add_parser("plugins", help="list the registered layers")
    plugin_list.set_defaults(func=cmd_plugins)

    predictors = sub.add_parser("predictors", help="compare every registered predictor")
    predictors.add_argument("--preset", default="paper", choices=list(PRESETS))
    predictors.add_argument("--episodes", type=int, default=30, help="episodes (grid cells cycle)")
    predictors.add_argument("--seed", type=int, default=0)
    predictors.set_defaults(func=cmd_predictors)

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
    baseline.set_defaults(func=cmd_baseline)

    report = sub.add_parser("report", help="rebuild the report of a stored run")
    report.add_argument("directory")
    report.add_argument("--compare", metavar="DIR", help="another run: compare the findings")
    report.set_defaults(func=cmd_report)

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
    evaluate.set_defaults(func=cmd_evaluate)

    params = sub.add_parser("params", help="list the parameters of a preset")
    params.add_argument("--preset", default="paper", choices=list(PRESETS))
    params.set_defaults(func=cmd_params)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``vpi-marl``."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, OSError, ImportError) as error:
        print(f"vpi-marl: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
