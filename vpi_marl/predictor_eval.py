"""Compare trajectory predictors: open-loop accuracy and closed-loop effect on the MPC.

This is the table a predictor author compares a new plugin against
(``vpi-marl predictors``). Episodes cover the paper's grid (d_front,0 x speed) in a
seeded random order of its 30 cells, with tau_gap and v0 drawn from the same generator
seeded by ``seed``, so results are deterministic for a given seed.

* Open loop: pedestrian tracks are simulated once, with the social force pedestrian and
  the MPC using the constant-velocity predictor (the paper's set-up). Every predictor
  then replays each track step by step (reset at the start of the track, fed the growing
  history as in a simulation) and predicts ``mpc_horizon`` steps ahead wherever the track
  goes on that long: ADE is the mean position error over the horizon, FDE the mean error
  at its end [m].
* Closed loop: the same scenarios are simulated with the MPC using each predictor:
  collision rate, mean vehicle speed [m/s], mean of the episodes' max |u| [m/s^2] and
  MPC fallback steps per episode.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vpi_marl import registry
from vpi_marl.params import Params, make_params
from vpi_marl.scenario import Scenario, sample_scenario
from vpi_marl.simulation import Simulation, build_layers
from vpi_marl.track import check_prediction

TRACK_PREDICTOR = "constant_velocity"


@dataclass(frozen=True)
class PredictorScore:
    """One row of the comparison."""

    predictor: str
    ade: float  #: average displacement error over the MPC horizon [m]
    fde: float  #: final displacement error at the MPC horizon [m]
    predictions: int  #: number of predictions scored
    collision_rate: float  #: fraction of closed-loop episodes with a collision
    mean_speed: float  #: mean vehicle speed over the closed-loop episodes [m/s]
    max_abs_accel: float  #: mean over episodes of the maximum |u| [m/s^2]
    mpc_infeasible_steps: float  #: MPC fallback steps per episode


def scenarios(params: Params, episodes: int, seed: int) -> list[Scenario]:
    """``episodes`` scenarios cycling through the paper's grid in a seeded order.

    Any ``episodes`` consecutive ones spread over the grid (the order is a permutation
    of the cells); tau_gap and v0 are drawn from the same seeded generator.
    """
    if episodes < 1:
        raise ValueError(f"episodes = {episodes!r}: must be >= 1")
    rng = np.random.default_rng(seed)
    cells = list(itertools.product(params.d_front_grid, params.speed_grid))
    order = rng.permutation(len(cells))
    out = []
    for i in range(episodes):
        d_front, speed = cells[order[i % len(cells)]]
        out.append(sample_scenario(params, rng, {"d_front": d_front, "vehicle_speed": speed}))
    return out


def _simulate(params: Params, scenario: Scenario, predictor: str) -> Simulation:
    layers = build_layers(params, pedestrian="social_force", vehicle="mpc", predictor=predictor)
    sim = Simulation(params, layers)
    sim.reset(scenario)
    sim.run()
    return sim


def displacement_errors(params: Params, name: str, predictor: Any, track: np.ndarray) -> np.ndarray:
    """``(n, horizon)`` position errors [m] of ``predictor`` replaying ``track`` step by step."""
    horizon, dt, steps = params.mpc_horizon, params.dt, params.prediction_steps
    predictor.reset()
    errors = []
    for k in range(len(track) - horizon):
        predicted = predictor.predict(track[: k + 1], steps, dt)
        check_prediction(name, predicted, (steps, 4))
        predicted = predicted[:horizon]
        actual = track[k + 1 : k + 1 + horizon]
        errors.append(np.hypot(*(predicted[:, :2] - actual[:, :2]).T))
    return np.array(errors).reshape(-1, horizon)


def evaluate_predictors(
    preset: str | Params = "paper",
    episodes: int = 30,
    seed: int = 0,
    predictors: list[str] | None = None,
) -> list[PredictorScore]:
    """Score every registered predictor (or ``predictors``) on the same scenarios."""
    params = make_params(preset)
    names = predictors if predictors is not None else registry.names("predictor")
    cases = scenarios(params, episodes, seed)
    tracks = []
    for scenario in cases:
        sim = _simulate(params, scenario, TRACK_PREDICTOR)
        tracks.append(sim.track.history[: sim.track.length].copy())
    scores = []
    for name in names:
        predictor = registry.resolve("predictor", name).factory(params)
        errors = [displacement_errors(params, name, predictor, track) for track in tracks]
        stacked = np.concatenate(errors) if errors else np.zeros((0, params.mpc_horizon))
        runs = [_simulate(params, scenario, name).metrics() for scenario in cases]
        scores.append(
            PredictorScore(
                predictor=name,
                ade=float(stacked.mean()) if stacked.size else math.nan,
                fde=float(stacked[:, -1].mean()) if stacked.size else math.nan,
                predictions=len(stacked),
                collision_rate=float(np.mean([m["collided"] for m in runs])),
                mean_speed=float(np.mean([m["mean_speed"] for m in runs])),
                max_abs_accel=float(np.mean([m["max_abs_accel"] for m in runs])),
                mpc_infeasible_steps=float(np.mean([m["mpc_infeasible_steps"] for m in runs])),
            )
        )
    return scores
