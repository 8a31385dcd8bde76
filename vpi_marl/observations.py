"""What each role observes: the rows of the observation tables in :mod:`crossing_v0`.

Shared by the environment, which hands them to the learning algorithm, and by the
policy-driven layers of :mod:`vpi_marl.policies`, which compute them inside a plain
simulation, so a trained policy sees the same numbers in training and in evaluation.
"""

from __future__ import annotations

from vpi_marl.obstruction import ObstructionTest
from vpi_marl.params import Params
from vpi_marl.protocols import PredictionFeed
from vpi_marl.world import World

#: Gap observations are clipped to +-this [s]; a stopped vehicle reads +this.
GAP_OBS_CAP = 100.0
#: Length of each role's observation.
PEDESTRIAN_SIZE, VEHICLE_SIZE = 10, 11


class Observer:
    """Builds both roles' observations from the world, configured once from ``params``."""

    def __init__(self, params: Params) -> None:
        self.obstruction = ObstructionTest(params)
        self._front_overhang, self._rear_overhang = params.front_overhang, params.rear_overhang
        self._ped_max_speed, self._dt = params.ped_max_speed, params.dt
        self._prediction_time = params.prediction_steps * params.dt

    def pedestrian(self, world: World, gap: float) -> tuple[float, ...]:
        """The pedestrian's 10 values; ``gap`` is its gap estimate t_gap [s]."""
        w = world
        return (
            w.ped_x,
            w.ped_y,
            w.ped_vx,
            w.ped_vy,
            min(w.ped_desired_speed, self._ped_max_speed),
            w.veh_s + self._front_overhang - w.ped_x,
            w.veh_s - self._rear_overhang - w.ped_x,
            w.veh_v,
            w.veh_u,
            min(max(gap, -GAP_OBS_CAP), GAP_OBS_CAP),
        )

    def vehicle(self, world: World, track: PredictionFeed) -> tuple[float, ...]:
        """The vehicle's 11 values; ``track`` is its observed pedestrian track."""
        w = world
        front = w.veh_s + self._front_overhang
        hit = self.obstruction.first(track)
        return (
            -front,
            w.veh_v,
            w.veh_desired_speed,
            w.veh_u,
            w.ped_x - front,
            w.ped_y,
            w.ped_vx,
            w.ped_vy,
            0.0 if hit is None else 1.0,
            self._prediction_time if hit is None else hit[0] * self._dt,
            0.0 if hit is None else hit[1] - front,
        )
