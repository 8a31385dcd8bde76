"""Default per-role rewards: the paper's three criteria, safety, efficiency, smoothness.

Any object with ``reset(sim)`` and ``__call__(sim) -> (r_ped, r_veh)`` can replace
:class:`CrossingRewards` (``crossing_v0.parallel_env(rewards=...)``); ``sim`` is the
:class:`~vpi_marl.simulation.Simulation`, with the world, the gap, the distance to the
vehicle contour and the collision flag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from vpi_marl.simulation import Simulation
from vpi_marl.world import CROSSING_X


class RewardFunction(Protocol):
    """Per-step rewards for both roles."""

    def reset(self, sim: Simulation) -> None:
        """Start a new episode."""

    def __call__(self, sim: Simulation) -> tuple[float, float]:
        """``(pedestrian, vehicle)`` reward for the step that just ended."""
        ...


@dataclass
class CrossingRewards:
    """Default rewards; each term is dimensionless and about 1 at its scale.

    Both roles: ``-collision`` once on a collision, and ``-proximity * (1 - c / d_safe)``
    per step while the pedestrian's body is in the vehicle's lane and the clearance c
    (centre-to-contour distance minus R_p) is below d_safe; a pedestrian waiting at the
    kerb while the vehicle passes costs nothing.

    Pedestrian efficiency: ``+progress`` times the distance gained toward the
    destination over ``v0 dt``; smoothness: ``-ped_accel * (|dv| / (a_p,max dt))^2``.

    Vehicle efficiency: ``-speed * ((v_0,veh - v) / max(v_0,veh, 1 m/s))^2``, so
    ``(1 - v / v_0,veh)^2`` at the paper's speeds and zero at the desired speed below
    1 m/s too (a vehicle told to stand still is not paid to move); smoothness:
    ``-accel * (u / u_max)^2 - jerk * (du / (du_max dt))^2``.

    The collision penalty is an order of magnitude above the largest efficiency cost of
    a whole episode (``speed`` times 100 steps = 10 for a vehicle that stands still
    throughout; the pedestrian's progress is worth about as much). With the earlier 10
    a collision cost no more than waiting, and it also ended the episode, sparing the
    rest of its per-step penalties: a vehicle trained on it (docs/training.md) collided
    in about 6 % of the paper's grid against OAC's 1 %.
    """

    collision: float = 100.0
    proximity: float = 1.0
    progress: float = 0.1
    ped_accel: float = 0.01
    speed: float = 0.1
    accel: float = 0.01
    jerk: float = 0.01

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"CrossingRewards.{name} = {value!r}: must be finite and >= 0")
        self._distance_to_go = 0.0
        self._ped_vx = self._ped_vy = self._u = 0.0
        # Per episode: the scales, the lane's y range and the speed-error denominator.
        self._scales = (1.0, 1.0, 1.0, 1.0)
        self._lane = (0.0, 0.0)
        self._radius = self._d_safe = self._destination_y = 0.0
        self._speed_scale = 1.0

    def reset(self, sim: Simulation) -> None:
        """Remember the initial state and the normalising scales."""
        world = sim.world
        p = sim.params
        self._scales = (
            1.0 / (world.ped_desired_speed * p.dt),  # progress at the desired speed
            1.0 / (p.ped_max_accel * p.dt),  # largest speed change in one step
            1.0 / max(p.u_max, -p.u_min),  # largest command
            1.0 / (max(p.du_max, -p.du_min) * p.dt),  # largest command change in one step
        )
        self._lane = (-p.ped_radius, p.lane_width + p.ped_radius)
        self._radius, self._d_safe, self._destination_y = p.ped_radius, p.d_safe, p.destination_y
        v0 = world.veh_desired_speed
        # speed error = offset - v / scale: (1, v0) from 1 m/s up, (v0, 1) below
        self._speed_offset, self._speed_scale = (1.0, v0) if v0 >= 1.0 else (v0, 1.0)
        self._distance_to_go = math.hypot(
            world.ped_x - CROSSING_X, world.ped_y - self._destination_y
        )
        self._ped_vx, self._ped_vy = world.ped_vx, world.ped_vy
        self._u = world.veh_u

    def __call__(self, sim: Simulation) -> tuple[float, float]:
        """The step's ``(pedestrian, vehicle)`` rewards."""
        world = sim.world
        clearance = sim.distance - self._radius
        shared = -self.collision if sim.collided else 0.0
        lane_low, lane_high = self._lane
        d_safe = self._d_safe
        if clearance < d_safe and lane_low < world.ped_y < lane_high and d_safe > 0.0:
            shared -= self.proximity * min(1.0, 1.0 - clearance / d_safe)

        progress_scale, dv_scale, u_scale, du_scale = self._scales
        vx, vy, veh_u = world.ped_vx, world.ped_vy, world.veh_u
        to_go = math.hypot(world.ped_x - CROSSING_X, world.ped_y - self._destination_y)
        dvx, dvy = vx - self._ped_vx, vy - self._ped_vy
        r_ped = (
            shared
            + self.progress * (self._distance_to_go - to_go) * progress_scale
            - self.ped_accel * (dvx * dvx + dvy * dvy) * dv_scale * dv_scale
        )

        speed_error = self._speed_offset - world.veh_v / self._speed_scale
        u = veh_u * u_scale
        du = (veh_u - self._u) * du_scale
        r_veh = (
            shared
            - self.speed * speed_error * speed_error
            - self.accel * u * u
            - self.jerk * du * du
        )
        self._distance_to_go = to_go
        self._ped_vx, self._ped_vy, self._u = vx, vy, veh_u
        return r_ped, r_veh
