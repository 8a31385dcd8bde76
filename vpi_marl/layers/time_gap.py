"""Pedestrian perception: the vehicle as it is, and the time gap t_gap = d_front / v_veh (eq. 1)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vpi_marl.batched.state import BatchedWorld, VehicleEstimates
from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.ops import select
from vpi_marl.params import Params
from vpi_marl.percepts import VehicleEstimate
from vpi_marl.world import CROSSING_X, World

#: Below this speed [m/s] the vehicle counts as stopped and the gap is infinite.
STOPPED_SPEED = 1e-9


def time_gap(vehicle_front: Any, vehicle_speed: Any) -> Any:
    """t_gap [s]: front bumper to the crossing line over the vehicle speed (eq. 1).

    Negative once the front bumper has passed the crossing line; ``math.inf`` when the
    vehicle is stopped. Floats or arrays.
    """
    stopped = vehicle_speed < STOPPED_SPEED
    return select(
        stopped, math.inf, (CROSSING_X - vehicle_front) / select(stopped, 1.0, vehicle_speed)
    )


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

    def batched(self, num_envs: int) -> BatchedTimeGapEstimator:
        """The batched form (:class:`vpi_marl.batched.protocols.BatchedGapEstimator`)."""
        return BatchedTimeGapEstimator(self)


class BatchedTimeGapEstimator:
    """:class:`TimeGapEstimator` for B episodes: each pedestrian sees vehicle 0."""

    def __init__(self, layer: TimeGapEstimator) -> None:
        self.layer = layer
        self._sides: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self, rows: np.ndarray) -> None:
        """Stateless: nothing to forget."""

    def estimate(self, world: BatchedWorld) -> VehicleEstimates:
        """The vehicle's contour, speed, last command and t_gap [s], ``(B, n_ped)``."""
        layer = self.layer
        s, v = world.veh_s[:, :1], world.veh_v[:, :1]
        front = s + layer.front_overhang
        shape = world.ped_x.shape
        if self._sides is None or self._sides[0].shape != shape:
            self._sides = (np.full(shape, layer.y_min), np.full(shape, layer.y_max))
        values: tuple[np.ndarray, ...] = (
            front,
            s - layer.rear_overhang,
            v,
            world.veh_u[:, :1],
            time_gap(front, v),
        )
        if shape[1] != 1:  # each pedestrian sees vehicle 0
            values = tuple(np.broadcast_to(value, shape) for value in values)
        front, rear, speed, accel, gap = values
        return VehicleEstimates(front, rear, *self._sides, speed, accel, gap)


_new_estimate = tuple.__new__


@hookimpl
def register_gap_estimators(register: Register) -> None:
    """Register ``time_gap``."""
    register("time_gap", TimeGapEstimator)
