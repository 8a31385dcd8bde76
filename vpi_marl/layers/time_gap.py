"""Pedestrian perception: the vehicle as it is, and the time gap t_gap = d_front / v_veh (eq. 1)."""

from __future__ import annotations

import math

from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.params import Params
from vpi_marl.percepts import VehicleEstimate
from vpi_marl.world import CROSSING_X, World

#: Below this speed [m/s] the vehicle counts as stopped and the gap is infinite.
STOPPED_SPEED = 1e-9


def time_gap(vehicle_front: float, vehicle_speed: float) -> float:
    """t_gap [s]: front bumper to the crossing line over the vehicle speed (eq. 1).

    Negative once the front bumper has passed the crossing line; ``math.inf`` when the
    vehicle is stopped.
    """
    if vehicle_speed < STOPPED_SPEED:
        return math.inf
    return (CROSSING_X - vehicle_front) / vehicle_speed


class TimeGapEstimator:
    """The paper's gap estimator: the exact vehicle state, and eq. 1."""

    def __init__(self, params: Params) -> None:
        self.front_overhang = params.front_overhang
        self.rear_overhang = params.rear_overhang
        half = 0.5 * params.vehicle_width
        self.y_min = params.lane_centre_y - half
        self.y_max = params.lane_centre_y + half

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def estimate(self, world: World) -> VehicleEstimate:
        """The vehicle's contour, speed, last command and t_gap [s], now."""
        s, v = world.veh_s, world.veh_v
        front = s + self.front_overhang
        # The tuple built directly: VehicleEstimate(...) costs twice as much, every step.
        return _new_estimate(
            VehicleEstimate,
            (
                front,
                s - self.rear_overhang,
                self.y_min,
                self.y_max,
                v,
                world.veh_u,
                time_gap(front, v),
            ),
        )


_new_estimate = tuple.__new__


@hookimpl
def register_gap_estimators(register: Register) -> None:
    """Register ``time_gap``."""
    register("time_gap", TimeGapEstimator)
