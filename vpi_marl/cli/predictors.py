"""``vpi-marl predictors``: every predictor compared, open loop and closed loop with MPC."""

from __future__ import annotations

import argparse
from typing import Any

from vpi_marl.cli.common import table
from vpi_marl.params import PRESETS, make_params
from vpi_marl.predictor_eval import evaluate_predictors

HEADERS = (
    "predictor",
    "ADE [m]",
    "FDE [m]",
    "predictions",
    "collision rate",
    "mean speed [m/s]",
    "max |a| [m/s^2]",
    "MPC fallbacks/episode",
)


def add_parser(sub: Any) -> None:
    """Add the ``predictors`` command to ``sub``."""
    parser = sub.add_parser("predictors", help="compare every registered predictor")
    parser.add_argument("--preset", default="paper", choices=list(PRESETS))
    parser.add_argument("--episodes", type=int, default=30, help="episodes (grid cells cycle)")
    parser.add_argument("--seed", type=int, default=0)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Compare every registered predictor: open-loop ADE/FDE and closed loop with MPC."""
    scores = evaluate_predictors(args.preset, episodes=args.episodes, seed=args.seed)
    horizon = make_params(args.preset).mpc_horizon
    print(
        f"preset {args.preset!r}, {args.episodes} episodes over the paper's grid, seed "
        f"{args.seed}; ADE/FDE over the MPC horizon ({horizon} steps); closed loop: MPC"
    )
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
    print(table(HEADERS, rows))
    return 0
