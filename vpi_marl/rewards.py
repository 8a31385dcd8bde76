"""Default per-role rewards: the paper's three criteria, safety, efficiency, smoothness.

Any object with ``reset(sim)`` and ``__call__(sim) -> (r_ped, r_veh)`` can replace
:class:`CrossingRewards` (``crossing_v0.parallel_env(rewards=...)``); ``sim`` is the
:class:`~vpi_marl.simulation.Simulation`, with the world, the gap, the distance to the
vehicle contour and the collision flag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

from vpi_marl.ops import maximum, minimum, norm, select
from vpi_marl.params import Params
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
    1 m/s too (a vehicle told to stand still is not paid to move), and
    ``-overspeed * max(0, v / v_0,veh - 1)^2`` on top for driving faster than desired
    (``max(0, v - v_0,veh)^2`` below 1 m/s): the speed term alone charges 10 % too fast
    as little as 10 % too slow; smoothness:
    ``-accel * (u / u_max)^2 - jerk * (du / (du_max dt))^2``, and
    ``-peak_accel * (m_t - m_(t-1)) / u_max`` where m_t is the largest |u| of the
    episode so far: an episode pays ``peak_accel * max |u| / u_max`` in all, its
    largest command (the experiment's ``max_abs_accel``) rather than every one.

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
    overspeed: float = 0.0
    accel: float = 0.01
    jerk: float = 0.01
    peak_accel: float = 0.0

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"CrossingRewards.{name} = {value!r}: must be finite and >= 0")
        self._memory: dict[str, Any] = {}

    def reset(self, sim: Simulation) -> None:
        """Remember the initial state and the normalising scales."""
        self._memory = self.initial(sim.world, sim.params)

    def __call__(self, sim: Simulation) -> tuple[float, float]:
        """The step's ``(pedestrian, vehicle)`` rewards."""
        r_ped, r_veh, self._memory = self.step(
            sim.world, sim.params, sim.distance, sim.collided, self._memory
        )
        return r_ped, r_veh

    def initial(self, world: Any, params: Params) -> dict[str, Any]:
        """What a step's rewards need from the start: the scales and the initial state.

        Floats for one episode, arrays for many (a batched world).
        """
        p = params
        v0 = world.veh_desired_speed
        # speed error = offset - v / scale: (1, v0) from 1 m/s up, (v0, 1) below
        above = v0 >= 1.0
        return {
            "progress_scale": 1.0 / (world.ped_desired_speed * p.dt),
            "speed_offset": select(above, 1.0, v0),
            "speed_scale": select(above, v0, 1.0),
            "to_go": norm(world.ped_x - CROSSING_X, world.ped_y - p.destination_y),
            "ped_vx": world.ped_vx,
            "ped_vy": world.ped_vy,
            "u": world.veh_u,
            "peak_u": abs(world.veh_u),
        }

    def step(
        self, world: Any, params: Params, distance: Any, collided: Any, memory: dict[str, Any]
    ) -> tuple[Any, Any, dict[str, Any]]:
        """``(pedestrian, vehicle, memory)``: the rewards, and ``memory`` updated in place.

        A vehicle term whose weight is 0 is left out: it would subtract 0.0 exactly.
        """
        p = params
        dv_scale = 1.0 / (p.ped_max_accel * p.dt)  # largest speed change in one step
        u_scale = 1.0 / max(p.u_max, -p.u_min)  # largest command
        du_scale = 1.0 / (max(p.du_max, -p.du_min) * p.dt)  # largest change in one step
        clearance = distance - p.ped_radius
        shared = select(collided, -self.collision, 0.0)
        d_safe = p.d_safe
        if d_safe > 0.0:
            y = world.ped_y
            near = (clearance < d_safe) & (-p.ped_radius < y) & (y < p.lane_width + p.ped_radius)
            penalty = self.proximity * minimum(1.0, 1.0 - clearance / d_safe)
            shared = shared - select(near, penalty, 0.0)
        vx, vy, veh_u = world.ped_vx, world.ped_vy, world.veh_u
        to_go = norm(world.ped_x - CROSSING_X, world.ped_y - p.destination_y)
        dvx, dvy = vx - memory["ped_vx"], vy - memory["ped_vy"]
        r_ped = (
            shared
            + self.progress * (memory["to_go"] - to_go) * memory["progress_scale"]
            - self.ped_accel * (dvx * dvx + dvy * dvy) * dv_scale * dv_scale
        )
        speed_error = memory["speed_offset"] - world.veh_v / memory["speed_scale"]
        u = veh_u * u_scale
        du = (veh_u - memory["u"]) * du_scale
        peak_u = maximum(memory["peak_u"], abs(veh_u))
        r_veh = shared - self.speed * speed_error * speed_error
        if self.overspeed:
            over = maximum(0.0, -speed_error)
            r_veh = r_veh - self.overspeed * over * over
        r_veh = r_veh - self.accel * u * u - self.jerk * du * du
        if self.peak_accel:
            r_veh = r_veh - self.peak_accel * (peak_u - memory["peak_u"]) * u_scale
        memory.update(to_go=to_go, ped_vx=vx, ped_vy=vy, u=veh_u, peak_u=peak_u)
        return r_ped, r_veh, memory
