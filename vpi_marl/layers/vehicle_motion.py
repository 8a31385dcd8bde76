"""Vehicle motion: longitudinal point mass with drag, M s'' + alpha s' = u (paper eq. 9).

With B = [0, dt]^T the command u is an acceleration [m/s^2]:
v(k+1) = (1 - alpha dt / M) v(k) + dt u(k), s(k+1) = s(k) + dt v(k).
The rate, command and speed bounds are actuator limits, applied to every controller
(and to a learned policy) in this order: u is clamped to ``u_prev + [du_min, du_max] dt``,
then to ``[u_min, u_max]``, then reduced so that v(k+1) stays in ``[v_min, v_max]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vpi_marl.batched.state import BatchedWorld
from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.ops import any_true, clip, select
from vpi_marl.params import Params
from vpi_marl.world import World


def clamp_command(
    u: Any, u_prev: Any, u_min: float, u_max: float, du_min_step: float, du_max_step: float
) -> Any:
    """``u`` within the rate limits from ``u_prev`` (eq. 16), then within [u_min, u_max]."""
    return clip(clip(u, u_prev + du_min_step, u_prev + du_max_step), u_min, u_max)


class LongitudinalVehicle:
    """The paper's vehicle dynamics and actuator limits (floats or arrays alike)."""

    def __init__(self, params: Params) -> None:
        self.dt = params.dt
        self.decay = 1.0 - params.drag * params.dt / params.vehicle_mass
        self.u_min, self.u_max = params.u_min, params.u_max
        self.v_min, self.v_max = params.v_min, params.v_max
        self.du_min_step = params.du_min * params.dt
        self.du_max_step = params.du_max * params.dt

    def reset(self) -> None:
        """Stateless: the previous command lives in the world."""

    def limit(self, world: World | BatchedWorld, u: Any) -> Any:
        """Rate limit, command bounds, then the speed bounds."""
        u = clamp_command(
            u, world.veh_u, self.u_min, self.u_max, self.du_min_step, self.du_max_step
        )
        free = self.decay * world.veh_v
        v_next = free + self.dt * u
        below = v_next < self.v_min
        if any_true(below):  # each bound worked out only where some speed crosses it
            u = select(below, (self.v_min - free) / self.dt, u)
        above = v_next > self.v_max
        if any_true(above):
            u = select(above, (self.v_max - free) / self.dt, u)
        return u

    def advance(self, world: World | BatchedWorld, u: Any) -> None:
        """One step of eq. 9 under the applied command ``u``.

        The new speed is kept within ``[v_min, v_max]``: :meth:`limit` chose ``u`` to land
        on a bound, and rounding must not carry it past (to -1e-18 m/s, say).
        """
        v = world.veh_v
        world.veh_s = world.veh_s + self.dt * v
        world.veh_v = clip(self.decay * v + self.dt * u, self.v_min, self.v_max)
        world.veh_u = u

    def batched(self, num_envs: int) -> BatchedLongitudinal:
        """The batched form (:class:`vpi_marl.batched.protocols.BatchedVehicleDynamics`)."""
        return BatchedLongitudinal(self)


class BatchedLongitudinal:
    """:class:`LongitudinalVehicle` for B episodes (the same methods)."""

    def __init__(self, layer: LongitudinalVehicle) -> None:
        self.limit = layer.limit
        self.advance = layer.advance

    def reset(self, rows: np.ndarray) -> None:
        """Stateless: nothing to forget."""


@hookimpl
def register_vehicle_dynamics(register: Register) -> None:
    """Register ``longitudinal``."""
    register("longitudinal", LongitudinalVehicle)
