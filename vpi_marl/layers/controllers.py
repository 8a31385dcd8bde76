"""Vehicle interaction: velocity keeping (VKC) and obstacle avoidance (OAC) control.

Both output a command before the actuator limits of the vehicle motion layer.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from vpi_marl.batched.state import VehiclePercepts, set_rows
from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.layers.vehicle_motion import clamp_command
from vpi_marl.obstruction import ObstructionTest
from vpi_marl.ops import select
from vpi_marl.params import Params
from vpi_marl.percepts import VehiclePercept


class PIVelocityLaw:
    """u = K_P (v_0,veh - v) + K_I I (paper eq. 10).

    I sums the speed errors of every step so far, the current one included; with
    ``integral_includes_dt`` (the reference code) each error is multiplied by dt. With
    ``pi_anti_windup`` (conditional integration) a step whose command the actuator
    cannot apply (beyond [u_min, u_max], or beyond the rate limits from the command
    applied last) keeps the integral as it was, and so does a step the caller overrides
    (``held``): the integral cannot wind up while the vehicle brakes or the actuator
    lags. The integral is a float for one episode, an array for many.
    """

    def __init__(self, params: Params) -> None:
        self.k_p, self.k_i = params.k_p, params.k_i
        self.dt = params.dt if params.integral_includes_dt else 1.0
        self.anti_windup = params.pi_anti_windup
        #: the actuator's limits, as :func:`clamp_command` takes them
        self.limits = (
            params.u_min,
            params.u_max,
            params.du_min * params.dt,
            params.du_max * params.dt,
        )
        self.integral: Any = 0.0

    def reset(self) -> None:
        """Clear the integral."""
        self.integral = 0.0

    def __call__(self, percept: VehiclePercept | VehiclePercepts, applied: Any = True) -> Any:
        """The PI command; accumulate this step's error unless held (see the class).

        ``applied`` is False for the steps (rows) another law commands: their integral
        is kept with ``pi_anti_windup`` and accumulated as usual without it.
        """
        error = percept.desired_speed - percept.v
        integral = self.integral + error * self.dt
        u = self.k_p * error + self.k_i * integral
        if not self.anti_windup:
            self.integral = integral
            return u
        keep = (clamp_command(u, percept.u, *self.limits) == u) & applied
        self.integral = select(keep, integral, self.integral)
        return select(keep, u, self.k_p * error + self.k_i * self.integral)


def oac_deceleration(speed: Any, distance: Any, u_min: float) -> Any:
    """OAC braking: u = -v^2 / (2 d_dec), d_dec = d_front - d_safe (eq. 11); u_min if d_dec < 0.

    At d_dec = 0: u_min if moving, else 0.
    """
    ahead = distance > 0.0
    braking = -speed * speed / (2.0 * select(ahead, distance, 1.0))
    return select(ahead, braking, select((distance < 0.0) | (speed > 0.0), u_min, 0.0))


class VelocityKeepingControl:
    """VKC: the PI law only; it ignores the pedestrian."""

    def __init__(self, params: Params) -> None:
        self.pi = PIVelocityLaw(params)

    def reset(self, percept: VehiclePercept) -> None:
        """Clear the integral."""
        self.pi.reset()

    def command(self, percept: VehiclePercept) -> float:
        """The PI command."""
        u: float = self.pi(percept)
        return u

    def batched(self, num_envs: int, n_veh: int = 1) -> BatchedVelocityKeeping:
        """The batched form (:class:`vpi_marl.batched.protocols.BatchedVehicleController`)."""
        return BatchedVelocityKeeping(self, num_envs, n_veh)


class ObstacleAvoidanceControl:
    """OAC: brake to stop d_safe before the first predicted obstruction, else VKC.

    The prediction is used only while the front bumper has not reached the observed
    pedestrian's x.
    """

    def __init__(self, params: Params) -> None:
        self.pi = PIVelocityLaw(params)
        self.obstruction = ObstructionTest(params)
        self.d_safe = params.d_safe
        self.u_min = params.u_min

    def reset(self, percept: VehiclePercept) -> None:
        """Clear the integral."""
        self.pi.reset()

    def command(self, percept: VehiclePercept) -> float:
        """Eq. 11 on the first obstructing predicted point, or the PI law."""
        front = percept.front
        pedestrian = percept.pedestrian
        if front < pedestrian.x:
            hit = self.obstruction.first(pedestrian)
            if hit is not None:
                self.pi(percept, applied=False)
                braking: float = oac_deceleration(
                    percept.v, hit[1] - front - self.d_safe, self.u_min
                )
                return braking
        cruising: float = self.pi(percept)
        return cruising

    def batched(self, num_envs: int, n_veh: int = 1) -> BatchedObstacleAvoidance:
        """The batched form (:class:`vpi_marl.batched.protocols.BatchedVehicleController`)."""
        return BatchedObstacleAvoidance(self, num_envs, n_veh)


class BatchedVelocityKeeping:
    """:class:`VelocityKeepingControl` for B episodes: one integral per episode."""

    def __init__(self, layer: VelocityKeepingControl, num_envs: int, n_veh: int) -> None:
        self.pi = copy.copy(layer.pi)
        self.pi.integral = np.zeros((num_envs, n_veh))
        #: ``(B,)``: the rows whose episodes run (set by the engine); the others keep
        #: their integral as their episodes ended.
        self.active = np.ones(num_envs, dtype=bool)

    def reset(self, rows: np.ndarray, percept: VehiclePercepts) -> None:
        """Clear the integrals of ``rows``."""
        set_rows(self.pi.integral, rows, 0.0)

    def command(self, percept: VehiclePercepts) -> np.ndarray:
        """The PI commands."""
        return self._pi(percept, True)

    def _pi(self, percept: VehiclePercepts, applied: Any) -> np.ndarray:
        """The PI law's commands; the integrals of ended episodes stay as they were."""
        before = self.pi.integral
        u: np.ndarray = self.pi(percept, applied)
        self.pi.integral = np.where(self.active[:, None], self.pi.integral, before)
        return u


class BatchedObstacleAvoidance(BatchedVelocityKeeping):
    """:class:`ObstacleAvoidanceControl` for B episodes (the same eq. 11 and PI law)."""

    def __init__(self, layer: ObstacleAvoidanceControl, num_envs: int, n_veh: int) -> None:
        super().__init__(layer, num_envs, n_veh)  # type: ignore[arg-type]
        self.layer = layer

    def command(self, percept: VehiclePercepts) -> np.ndarray:
        """Eq. 11 where a predicted point obstructs (and the front is short of it), else PI."""
        layer = self.layer
        front = percept.front
        track = percept.pedestrian
        hit, _, target = layer.obstruction.first_batch(track)
        braking = (front < track.x[:, :1]) & hit[:, :1]
        u_pi = self._pi(percept, ~braking)
        u_oac = oac_deceleration(percept.v, target[:, :1] - front - layer.d_safe, layer.u_min)
        u: np.ndarray = np.where(braking, u_oac, u_pi)
        return u


@hookimpl
def register_vehicle_controllers(register: Register) -> None:
    """Register ``vkc`` and ``oac``."""
    register("vkc", VelocityKeepingControl)
    register("oac", ObstacleAvoidanceControl)
