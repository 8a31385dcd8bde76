"""Vehicle interaction: the Intelligent Driver Model, a car-following law (``idm``).

u = a [1 - (v / v0)^delta - (s* / s)^2], s* = s0 + max(0, v T + v dv / (2 sqrt(a b))),
with s the bumper-to-bumper gap to the leader, dv = v - v_leader and v0 the vehicle's
desired speed (Treiber, Hennecke and Helbing, Phys. Rev. E 62, 1805, 2000, eqs. 1-2).
The defaults are the city-traffic set of Treiber and Kesting, *Traffic Flow Dynamics*
(Springer, 2013), Table 11.2. The law knows the leader only through the percept's
``leader_gap`` and ``leader_speed``; without a leader (an infinite gap: every vehicle of
the paper's crossing) it is the free-road term alone. It does not see pedestrians: in
:mod:`vpi_marl.crowd` it is the car-following layer that keeps a vehicle behind its
leader, the lower of its command and the interaction layer's applying.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from vpi_marl.batched.state import VehiclePercepts
from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.ops import maximum, select, sqrt
from vpi_marl.params import Params
from vpi_marl.percepts import VehiclePercept
from vpi_marl.settings import Settings, setting


@dataclass(frozen=True)
class IdmSettings(Settings):
    """The IDM's parameters (Treiber and Kesting 2013, Table 11.2, city traffic)."""

    max_accel: float = setting(1.0, "m/s^2", "maximum acceleration a", gt=0.0)
    comfortable_decel: float = setting(1.5, "m/s^2", "comfortable deceleration b", gt=0.0)
    time_headway: float = setting(1.0, "s", "desired time headway T", ge=0.0)
    min_gap: float = setting(2.0, "m", "minimum gap s0 at standstill", ge=0.0)
    exponent: float = setting(4.0, "-", "free-road acceleration exponent delta", gt=0.0)


def idm_acceleration(
    v: Any, desired_speed: Any, gap: Any, leader_speed: Any, settings: IdmSettings
) -> Any:
    """The IDM's u [m/s^2] (see the module); floats or arrays that broadcast.

    An infinite ``gap`` leaves the free-road term; a gap <= 0 (bumpers touching) brakes
    as hard as the law goes (the actuator limits apply after). A desired speed <= 0
    asks to stop: the free-road term is then -inf for a moving vehicle, 0 at rest.
    """
    a, b = settings.max_accel, settings.comfortable_decel
    positive = desired_speed > 0.0
    ratio = v / select(positive, desired_speed, 1.0)
    free = select(positive, ratio**settings.exponent, select(v > 0.0, np.inf, 0.0))
    wanted = settings.min_gap + maximum(
        0.0, v * settings.time_headway + v * (v - leader_speed) / (2.0 * sqrt(a * b))
    )
    closed = gap <= 0.0
    interaction = select(closed, np.inf, (wanted / select(closed, 1.0, gap)) ** 2)
    return a * (1.0 - free - interaction)


class IntelligentDriverModel:
    """``idm``: the car-following law of the module, one vehicle."""

    def __init__(self, params: Params, settings: IdmSettings | None = None) -> None:
        self.params = params
        self.settings = settings or IdmSettings()

    def reset(self, percept: VehiclePercept) -> None:
        """Stateless: nothing to forget."""

    def command(self, percept: VehiclePercept | VehiclePercepts) -> Any:
        """The IDM's command for the percept's speed, desired speed and leader."""
        return idm_acceleration(
            percept.v,
            percept.desired_speed,
            percept.leader_gap,
            percept.leader_speed,
            self.settings,
        )

    def batched(self, num_envs: int, n_veh: int = 1) -> BatchedIntelligentDriver:
        """The batched form (:class:`vpi_marl.batched.protocols.BatchedVehicleController`)."""
        return BatchedIntelligentDriver(self)


class BatchedIntelligentDriver:
    """:class:`IntelligentDriverModel` for B episodes (the same :meth:`command`)."""

    def __init__(self, layer: IntelligentDriverModel) -> None:
        self.layer = layer

    def reset(self, rows: np.ndarray, percept: VehiclePercepts) -> None:
        """Stateless: nothing to forget."""

    def command(self, percept: VehiclePercepts) -> np.ndarray:
        """Every episode's IDM command, ``(B, n_veh)``."""
        u: np.ndarray = np.asarray(self.layer.command(percept), dtype=float)
        return u


@hookimpl
def register_vehicle_controllers(register: Register) -> None:
    """Register ``idm``."""
    register("idm", IntelligentDriverModel, settings=IdmSettings)
