"""``vpi-marl predictors``: predictors compared, open loop and closed loop with MPC.

Every registered predictor that can be built by name, or exactly those given with
``--layer predictor=SPEC`` / ``--predictor SPEC`` (repeatable); the other kinds' flags
set the closed loop's other layers. A predictor that fails is reported in its row and
the others still run; the command exits 1 only when a predictor the user asked for
failed.
"""

from __future__ import annotations

import argparse
from typing import Any

from vpi_marl.cli.common import add_layer_flags, add_preset_flag, given_layers, layer_specs, table
from vpi_marl.kinds import KIND_NAMES
from vpi_marl.params import make_params
from vpi_marl.predictor_eval import (
    CLOSED_LOOP_LAYERS,
    closed_loop_specs,
    comparable_predictors,
    evaluate_predictors,
)
from vpi_marl.specs import SpecLike

HEADERS = (
    "predictor",
    "distribution",
    "ADE [m]",
    "FDE [m]",
    "predictions",
    "collision rate",
    "mean speed [m/s]",
    "max |a| [m/s^2]",
    "MPC fallbacks/episode",
    "status",
)


def add_parser(sub: Any) -> None:
    """Add the ``predictors`` command to ``sub``."""
    parser = sub.add_parser(
        "predictors",
        help="compare predictors: open-loop ADE/FDE and closed loop with MPC",
        description="Compare predictors on the same seeded scenarios: open-loop ADE/FDE "
        "over the MPC horizon, and the closed loop's collision rate, speed, acceleration "
        "and MPC fallbacks. By default every registered predictor that can be built by "
        "name; with --layer predictor=SPEC (repeatable) exactly those.",
    )
    add_preset_flag(parser)
    parser.add_argument("--episodes", type=int, default=30, help="episodes (grid cells cycle)")
    parser.add_argument("--seed", type=int, default=0)
    add_layer_flags(
        parser,
        CLOSED_LOOP_LAYERS,
        helps={"predictor": "a predictor to compare (default: every registered one); repeatable"},
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Compare the predictors: open-loop ADE/FDE and closed loop with MPC."""
    asked: list[SpecLike] = [spec for _, spec in given_layers(args) if spec.kind == "predictor"]
    others = layer_specs(args, kinds=[kind for kind in KIND_NAMES if kind != "predictor"])
    left_out: dict[str, str] = {}
    if asked:
        predictors = asked
    else:
        names, left_out = comparable_predictors()
        predictors = list(names)
    scores = evaluate_predictors(
        args.preset, episodes=args.episodes, seed=args.seed, predictors=predictors, **others
    )
    horizon = make_params(args.preset).mpc_horizon
    loop = ", ".join(f"{kind} {spec.label}" for kind, spec in closed_loop_specs(**others).items())
    print(
        f"preset {args.preset!r}, {args.episodes} episodes over the paper's grid, seed "
        f"{args.seed}; ADE/FDE over the MPC horizon ({horizon} steps)\nclosed loop: {loop}"
    )
    rows = [
        [s.predictor, s.distribution]
        + (
            [None] * 7 + [f"failed: {s.error}"]
            if s.error is not None
            else [
                s.ade,
                s.fde,
                s.predictions,
                s.collision_rate,
                s.mean_speed,
                s.max_abs_accel,
                s.mpc_infeasible_steps,
                s.status,
            ]
        )
        for s in scores
    ]
    print(table(HEADERS, rows))
    for name, reason in left_out.items():
        print(f"not compared: {name}, {reason}")
    failed = [s for s in scores if s.error is not None]
    if failed:
        print(f"{len(failed)} of {len(scores)} predictors failed")
    return 1 if asked and failed else 0
