"""Pedestrian motion: 2D point mass, m_p x'' = f_total (paper eq. 2).

Discretised as in the reference code: the force is clipped to ``m_p a_p,max``; if the new
speed would exceed ``v_p,max`` the force is reduced so that the new speed equals it; then
position += v dt + f dt^2 / (2 m_p) and velocity += f dt / m_p.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vpi_marl.batched.state import BatchedWorld
from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.ops import any_true, maximum, norm, select
from vpi_marl.params import Params
from vpi_marl.world import World


def limit_force(
    fx: Any,
    fy: Any,
    vx: Any,
    vy: Any,
    mass: float,
    max_accel: float,
    max_speed: float,
    dt: float,
) -> tuple[Any, Any, Any, Any]:
    """The force actually applied, within ``mass * max_accel`` and the speed limit.

    Returns ``(fx, fy, vx, vy)``: that force and the velocity after the step under it.
    """
    max_force = mass * max_accel
    if max_force < math.inf:  # a ratio exactly 1 within the limit
        scale = max_force / maximum(norm(fx, fy), max_force)
        fx = fx * scale
        fy = fy * scale
    nvx = vx + fx * dt / mass
    nvy = vy + fy * dt / mass
    speed = norm(nvx, nvy)
    fast = speed > max_speed
    if not any_true(fast):  # the force as it is everywhere
        return fx, fy, nvx, nvy
    slow_down = max_speed / maximum(speed, max_speed)
    fx = select(fast, (nvx * slow_down - vx) * mass / dt, fx)
    fy = select(fast, (nvy * slow_down - vy) * mass / dt, fy)
    return fx, fy, vx + fx * dt / mass, vy + fy * dt / mass


def point_mass_step(
    x: Any, y: Any, vx: Any, vy: Any, fx: Any, fy: Any, mass: float, dt: float
) -> tuple[Any, Any]:
    """``(x, y)`` after one step from velocity ``(vx, vy)`` under the applied force (eq. 2)."""
    half = dt * dt / (2.0 * mass)
    return x + vx * dt + fx * half, y + vy * dt + fy * half


class PointMassPedestrian:
    """The paper's pedestrian dynamics with the reference code's integration."""

    def __init__(self, params: Params) -> None:
        self.mass = params.ped_mass
        self.max_accel = params.ped_max_accel
        self.max_speed = params.ped_max_speed
        self.dt = params.dt

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def advance(self, world: World | BatchedWorld, fx: Any, fy: Any) -> None:
        """Advance the pedestrian(s) by one step under the limited force."""
        dt, mass = self.dt, self.mass
        vx, vy = world.ped_vx, world.ped_vy
        fx, fy, world.ped_vx, world.ped_vy = limit_force(
            fx, fy, vx, vy, mass, self.max_accel, self.max_speed, dt
        )
        world.ped_x, world.ped_y = point_mass_step(
            world.ped_x, world.ped_y, vx, vy, fx, fy, mass, dt
        )

    def batched(self, num_envs: int) -> BatchedPointMass:
        """The batched form (:class:`vpi_marl.batched.protocols.BatchedPedestrianDynamics`)."""
        return BatchedPointMass(self)


class BatchedPointMass:
    """:class:`PointMassPedestrian` for B episodes (the same :meth:`advance`)."""

    def __init__(self, layer: PointMassPedestrian) -> None:
        self.advance = layer.advance

    def reset(self, rows: np.ndarray) -> None:
        """Stateless: nothing to forget."""


@hookimpl
def register_pedestrian_dynamics(register: Register) -> None:
    """Register ``point_mass``."""
    register("point_mass", PointMassPedestrian)
