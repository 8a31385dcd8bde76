"""Pedestrian motion: 2D point mass, m_p x'' = f_total (paper eq. 2).

Discretised as in the reference code: the force is clipped to ``m_p a_p,max``; if the new
speed would exceed ``v_p,max`` the force is reduced so that the new speed equals it; then
position += v dt + f dt^2 / (2 m_p) and velocity += f dt / m_p.
"""

from __future__ import annotations

import math

from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.params import Params
from vpi_marl.world import World


def limit_force(
    fx: float,
    fy: float,
    vx: float,
    vy: float,
    mass: float,
    max_accel: float,
    max_speed: float,
    dt: float,
) -> tuple[float, float]:
    """The force actually applied: within ``mass * max_accel`` and the speed limit."""
    max_force = mass * max_accel
    norm = math.hypot(fx, fy)
    if norm > max_force:
        fx *= max_force / norm
        fy *= max_force / norm
    nvx = vx + fx * dt / mass
    nvy = vy + fy * dt / mass
    speed = math.hypot(nvx, nvy)
    if speed > max_speed:
        nvx *= max_speed / speed
        nvy *= max_speed / speed
        fx = (nvx - vx) * mass / dt
        fy = (nvy - vy) * mass / dt
    return fx, fy


class PointMassPedestrian:
    """The paper's pedestrian dynamics with the reference code's integration."""

    def __init__(self, params: Params) -> None:
        self.mass = params.ped_mass
        self.max_accel = params.ped_max_accel
        self.max_speed = params.ped_max_speed
        self.dt = params.dt

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def advance(self, world: World, fx: float, fy: float) -> None:
        """Advance the pedestrian by one step under the limited force."""
        dt = self.dt
        mass = self.mass
        vx, vy = world.ped_vx, world.ped_vy
        fx, fy = limit_force(fx, fy, vx, vy, mass, self.max_accel, self.max_speed, dt)
        half = dt * dt / (2.0 * mass)
        world.ped_x += vx * dt + fx * half
        world.ped_y += vy * dt + fy * half
        world.ped_vx = vx + fx * dt / mass
        world.ped_vy = vy + fy * dt / mass


@hookimpl
def register_pedestrian_dynamics(register: Register) -> None:
    """Register ``point_mass``."""
    register("point_mass", PointMassPedestrian)
