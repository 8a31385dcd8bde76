"""What each role observes: the rows of the observation tables in :mod:`crossing_v0`.

Built from the role's percept (:mod:`vpi_marl.percepts`), so an agent observes what its
perception layer reports, exactly as a built-in interaction layer would. Shared by the
environment, which hands them to the learning algorithm, and by the policy-driven layers
of :mod:`vpi_marl.policies`, which compute them inside a plain simulation, so a trained
policy sees the same numbers in training and in evaluation.
"""

from __future__ import annotations

from vpi_marl.obstruction import ObstructionTest
from vpi_marl.params import Params
from vpi_marl.percepts import PedestrianPercept, VehiclePercept

#: Gap observations are clipped to +-this [s]; a stopped vehicle reads +this.
GAP_OBS_CAP = 100.0
#: Length of each role's observation.
PEDESTRIAN_SIZE, VEHICLE_SIZE = 10, 11


class Observer:
    """Builds both roles' observations from their percepts, configured once from ``params``."""

    def __init__(self, params: Params) -> None:
        self.obstruction = ObstructionTest(params)
        self._ped_max_speed, self._dt = params.ped_max_speed, params.dt
        self._prediction_time = params.prediction_steps * params.dt

    def pedestrian(self, percept: PedestrianPercept) -> tuple[float, ...]:
        """The pedestrian's 10 values, from its percept."""
        vehicle = percept.vehicle
        x = percept.x
        gap = vehicle.gap
        return (
            x,
            percept.y,
            percept.vx,
            percept.vy,
            min(percept.desired_speed, self._ped_max_speed),
            vehicle.front - x,
            vehicle.rear - x,
            vehicle.speed,
            vehicle.accel,
            min(max(gap, -GAP_OBS_CAP), GAP_OBS_CAP),
        )

    def vehicle(self, percept: VehiclePercept) -> tuple[float, ...]:
        """The vehicle's 11 values, from its percept."""
        front = percept.front
        track = percept.pedestrian
        hit = self.obstruction.first(track)
        return (
            -front,
            percept.v,
            percept.desired_speed,
            percept.u,
            track.x - front,
            track.y,
            track.vx,
            track.vy,
            0.0 if hit is None else 1.0,
            self._prediction_time if hit is None else hit[0] * self._dt,
            0.0 if hit is None else hit[1] - front,
        )
