"""Vehicle interaction: velocity keeping (VKC) and obstacle avoidance (OAC) control.

Both output a command before the actuator limits of the vehicle motion layer.
"""

from __future__ import annotations

from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.layers.vehicle_motion import clamp_command
from vpi_marl.obstruction import ObstructionTest
from vpi_marl.params import Params
from vpi_marl.percepts import VehiclePercept


class PIVelocityLaw:
    """u = K_P (v_0,veh - v) + K_I I (paper eq. 10).

    I sums the speed errors of every step so far, the current one included; with
    ``integral_includes_dt`` (the reference code) each error is multiplied by dt. With
    ``pi_anti_windup`` (conditional integration) a step whose command the actuator
    cannot apply (beyond [u_min, u_max], or beyond the rate limits from the command
    applied last) keeps the integral as it was, and so does a step the caller overrides
    (:meth:`hold`): the integral cannot wind up while the vehicle brakes or the
    actuator lags.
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
        self.integral = 0.0

    def reset(self) -> None:
        """Clear the integral."""
        self.integral = 0.0

    def __call__(self, percept: VehiclePercept) -> float:
        """Accumulate this step's error (unless held for saturation), then the PI command."""
        error = percept.desired_speed - percept.v
        integral = self.integral + error * self.dt
        u = self.k_p * error + self.k_i * integral
        if not self.anti_windup or self._reachable(u, percept.u):
            self.integral = integral
            return u
        return self.k_p * error + self.k_i * self.integral

    def _reachable(self, u: float, last: float) -> bool:
        """Whether the actuator can apply ``u`` this step, from ``last`` applied."""
        return clamp_command(u, last, *self.limits) == u

    def hold(self, percept: VehiclePercept) -> None:
        """A step another law commands: accumulated as usual, unless ``pi_anti_windup``."""
        if not self.anti_windup:
            self(percept)


def oac_deceleration(speed: float, distance: float, u_min: float) -> float:
    """OAC braking: u = -v^2 / (2 d_dec), d_dec = d_front - d_safe (eq. 11); u_min if d_dec < 0."""
    if distance < 0.0:
        return u_min
    if distance == 0.0:
        return u_min if speed > 0.0 else 0.0
    return -speed * speed / (2.0 * distance)


class VelocityKeepingControl:
    """VKC: the PI law only; it ignores the pedestrian."""

    def __init__(self, params: Params) -> None:
        self.pi = PIVelocityLaw(params)

    def reset(self, percept: VehiclePercept) -> None:
        """Clear the integral."""
        self.pi.reset()

    def command(self, percept: VehiclePercept) -> float:
        """The PI command."""
        return self.pi(percept)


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
                self.pi.hold(percept)
                return oac_deceleration(percept.v, hit[1] - front - self.d_safe, self.u_min)
        return self.pi(percept)


@hookimpl
def register_vehicle_controllers(register: Register) -> None:
    """Register ``vkc`` and ``oac``."""
    register("vkc", VelocityKeepingControl)
    register("oac", ObstacleAvoidanceControl)
