"""Pedestrian perception: the time gap t_gap = d_front / v_veh (paper eq. 1)."""

from __future__ import annotations

import math

from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.params import Params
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
    """The paper's gap estimator: exact vehicle state, eq. 1."""

    def __init__(self, params: Params) -> None:
        self.front_overhang = params.front_overhang

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def estimate(self, world: World) -> float:
        """t_gap [s] from the current vehicle state."""
        return time_gap(world.veh_s + self.front_overhang, world.veh_v)


@hookimpl
def register_gap_estimators(register: Register) -> None:
    """Register ``time_gap``."""
    register("time_gap", TimeGapEstimator)
