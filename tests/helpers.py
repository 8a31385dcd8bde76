"""Shared test helpers: tight comparisons, worlds and percepts built by hand."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from vpi_marl.batched.engine import BatchedSimulation
from vpi_marl.crowd.scenario import CrowdSettings
from vpi_marl.layers.controllers import BatchedVelocityKeeping, VelocityKeepingControl
from vpi_marl.layers.time_gap import TimeGapEstimator
from vpi_marl.params import Params, make_params
from vpi_marl.percepts import PedestrianPercept, VehiclePercept
from vpi_marl.simulation import Simulation
from vpi_marl.world import World

REL = 1e-12
ABS = 1e-12
#: The parameters by which 0.1.0's ``paper`` preset differs from today's: eq. 10's literal
#: sum of errors without anti-windup, and a 3 s (30-step) predictor horizon.
PAPER_010 = {"integral_includes_dt": False, "pi_anti_windup": False, "prediction_steps": 30}


def close(value: Any) -> Any:
    """Tight comparison for hand-computed values (scalars or sequences)."""
    return pytest.approx(value, rel=REL, abs=ABS)


def make_world(params: Params | None = None, **attrs: float) -> World:
    """A world of ``params`` (the paper's by default) with ``attrs`` set."""
    world = World(params if params is not None else make_params())
    for name, value in attrs.items():
        setattr(world, name, value)
    return world


def pedestrian_percept(world: World, gap: float | None = None) -> PedestrianPercept:
    """What the pedestrian perceives of ``world`` through ``time_gap``, the gap replaced."""
    estimate = TimeGapEstimator(world.params).estimate(world)
    if gap is not None:
        estimate = estimate._replace(gap=gap)
    return PedestrianPercept(
        t=world.t,
        x=world.ped_x,
        y=world.ped_y,
        vx=world.ped_vx,
        vy=world.ped_vy,
        desired_speed=world.ped_desired_speed,
        gap_threshold=world.gap_threshold,
        vehicle=estimate,
    )


class FakeFeed:
    """A minimal PredictionFeed: a fixed current state and prediction."""

    all_seen = True

    def __init__(self, current: Any, predicted: Any) -> None:
        self._current = np.array(current, dtype=float)
        self._predicted = np.array(predicted, dtype=float).reshape(-1, 4)
        self.x, self.y, self.vx, self.vy = self._current.tolist()

    def current(self) -> np.ndarray:
        return self._current

    def observed(self) -> np.ndarray:
        return self._current[None, :]

    def predicted(self) -> np.ndarray:
        return self._predicted


def vehicle_percept(world: World, feed: Any = None) -> VehiclePercept:
    """What the vehicle perceives of ``world``: its own state and ``feed`` (a pedestrian
    standing at the world's pedestrian position by default)."""
    if feed is None:
        feed = FakeFeed([world.ped_x, world.ped_y, world.ped_vx, world.ped_vy], [[0.0] * 4])
    return VehiclePercept(
        pedestrian=feed,
        t=world.t,
        s=world.veh_s,
        front=world.vehicle_front,
        v=world.veh_v,
        u=world.veh_u,
        desired_speed=world.veh_desired_speed,
    )


#: Action bounds of the policy entries made by :func:`constant_policy_entry`.
POLICY_BOUNDS = {
    "vehicle": ([-7.0], [7.0]),
    "pedestrian": ([-2.0, -2.0], [2.0, 2.0]),
    "crowd_vehicle": ([-7.0], [7.0]),
    "crowd_pedestrian": ([-2.0, -2.0], [2.0, 2.0]),
}


def constant_policy_entry(role: str, bias: Any = None, low: Any = None, high: Any = None):
    """A checkpoint entry of ``role`` whose one layer has zero weights: its outputs are
    ``bias`` (locations, then scales; zeros by default, so the action is the middle of
    [low, high]) whatever the observation."""
    from vpi_marl.policies import ROLE_SIZES

    observation_size, action_size = ROLE_SIZES[role]
    default_low, default_high = POLICY_BOUNDS[role]
    return {
        "observation_size": observation_size,
        "action_size": action_size,
        "obs_loc": np.zeros(observation_size),
        "obs_scale": np.ones(observation_size),
        "activation": "tanh",
        "layers": [
            {
                "weight": np.zeros((2 * action_size, observation_size)),
                "bias": np.zeros(2 * action_size) if bias is None else bias,
            }
        ],
        "action_low": list(default_low if low is None else low),
        "action_high": list(default_high if high is None else high),
    }


def run_both_engines(params, layers, scenarios, factories=None):
    """Each scenario run to its end in a row of one batched engine, and on the single
    engine one after the other (so one set of layers serves them all): ``(batched,
    singles)``, each single run's ``(metrics, world)`` read as it ended."""
    batched = BatchedSimulation(params, layers, len(scenarios), factories=factories)
    batched.reset(np.arange(len(scenarios)), scenarios, [None] * len(scenarios))
    while batched.running.any():
        batched.step()
    singles = []
    for scenario in scenarios:
        sim = Simulation(params, layers)
        sim.reset(scenario)
        sim.run()
        singles.append((sim.metrics(), sim.world))
    return batched, singles


#: A crowd of one pedestrian behind two parked cars, one vehicle on a one-lane road.
HIDDEN_PEDESTRIAN = CrowdSettings(
    pedestrians_near=1,
    pedestrians_far=0,
    lanes=1,
    vehicles_per_lane=1,
    parked_cars=2,
    crosswalk_width=0.7,
)


class NoisyVelocityKeeping(VelocityKeepingControl):
    """VKC with a command noise of 0.3 N(0, 1) m/s^2 a step, from the episode's generator."""

    def reseed(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def command(self, percept: Any) -> float:
        return float(super().command(percept) + 0.3 * self.rng.normal())

    def batched(self, num_envs: int, n_veh: int = 1) -> BatchedNoisyVelocityKeeping:
        return BatchedNoisyVelocityKeeping(self, num_envs, n_veh)


class BatchedNoisyVelocityKeeping(BatchedVelocityKeeping):
    """:class:`NoisyVelocityKeeping` for B rows: one generator per row, one draw a step."""

    def __init__(self, layer: NoisyVelocityKeeping, num_envs: int, n_veh: int) -> None:
        super().__init__(layer, num_envs, n_veh)
        self.rngs: list[np.random.Generator | None] = [None] * num_envs

    def reseed(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        for row, rng in zip(rows.tolist(), rngs, strict=True):
            self.rngs[row] = rng

    def command(self, percept: Any) -> np.ndarray:
        noise = [[0.0 if rng is None else rng.normal()] for rng in self.rngs]
        return super().command(percept) + 0.3 * np.array(noise)
