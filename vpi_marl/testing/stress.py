"""Stress-test layers for the motion checks: interaction layers that ask for too much.

:func:`~vpi_marl.testing.check_pedestrian_dynamics` and
:func:`~vpi_marl.testing.check_vehicle_dynamics` run their closed loop twice: with the
default layers, and with one of these in place of the interaction layer, so that every
limit of the motion layer binds within an episode.
"""

from __future__ import annotations

import math

from vpi_marl.params import Params
from vpi_marl.percepts import PedestrianPercept, VehiclePercept
from vpi_marl.phases import Phase


class FullForcePedestrian:
    """A stress test for pedestrian motion layers: pushes far beyond the limits.

    Its force is three times ``m_p a_p,max`` [N], its direction turning by 0.1 rad per
    step, so that the speed and acceleration limits both bind. Its phase is always
    :attr:`~vpi_marl.phases.Phase.CROSS`.
    """

    phase = Phase.CROSS

    def __init__(self, params: Params) -> None:
        self.magnitude = 3.0 * params.ped_mass * params.ped_max_accel
        self.dt = params.dt

    def reset(self, percept: PedestrianPercept) -> None:
        """Stateless: nothing to forget."""

    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        """Three times the force limit, its direction turning by 0.1 rad per step."""
        angle = 0.1 * round(percept.t / self.dt)
        return self.magnitude * math.sin(angle), self.magnitude * math.cos(angle)


class BangBangVehicle:
    """A stress test for vehicle motion layers: commands beyond the limits.

    Three times ``u_max`` for 30 steps, then three times ``u_min`` for 70 [m/s^2], so
    that the rate limit, the command bounds and both speed bounds bind within one
    episode.
    """

    def __init__(self, params: Params) -> None:
        self.high, self.low = 3.0 * params.u_max, 3.0 * params.u_min
        self.dt = params.dt

    def reset(self, percept: VehiclePercept) -> None:
        """Stateless: nothing to forget."""

    def command(self, percept: VehiclePercept) -> float:
        """Full throttle, then full brake."""
        return self.high if round(percept.t / self.dt) % 100 < 30 else self.low
