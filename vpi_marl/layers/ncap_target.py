"""The Euro NCAP pedestrian target: a dummy on a fixed path, blind to the vehicle.

``ncap_target`` walks as the AEB VRU test protocol moves its target (facts in
docs/ncap.md): from rest, with a constant acceleration a = v_t^2 / (2 G) over the
acceleration distance G, then at the target speed v_t (the percept's desired speed,
the scenario's ``ped_desired_speed``). ``path = "across"`` walks across the road,
toward and through the vehicle's lane from whichever side it starts on (the crossing
tests CPNA, CPFA); ``"along"`` walks along the road in the vehicle's direction (CPLA).
The force that does it is ``m_p * min(a, (v_t - v) / dt)`` along the path, so the
point mass reaches v_t without overshooting it and holds it.

Its phase is ``CROSS`` while it can be hit (the collision counts) and ``FINISH`` once a
crossing target has left the vehicle's lane on the far side (its body clear of it);
a target along the road never finishes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from vpi_marl.batched.state import PedestrianPercepts
from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.ops import minimum, select
from vpi_marl.params import Params
from vpi_marl.percepts import PedestrianPercept
from vpi_marl.phases import Phase
from vpi_marl.settings import Settings, setting

CROSS, FINISH = int(Phase.CROSS), int(Phase.FINISH)


@dataclass(frozen=True)
class TargetSettings(Settings):
    """The target's path (the speed is the scenario's desired speed)."""

    path: str = setting(
        "across", "-", "across the road (crossing tests) or along it", choices=("across", "along")
    )
    acceleration_distance: float = setting(
        1.0, "m", "distance G over which the target reaches its speed from rest", gt=0.0
    )


class NcapTarget:
    """The test target (see the module); one episode."""

    def __init__(self, params: Params, settings: TargetSettings | None = None) -> None:
        self.params = params
        self.settings = settings or TargetSettings()
        self._direction = 1.0
        self._phase = CROSS

    @property
    def phase(self) -> Phase:
        """CROSS while on its path in reach of the vehicle, then FINISH."""
        return Phase(self._phase)

    def reset(self, percept: PedestrianPercept) -> None:
        """Start: toward the vehicle's lane centre (across), or forward (along).

        Raises:
            ValueError: for a target that starts inside the vehicle's lane with
                ``path="across"`` (a CPLA start, which needs ``path="along"``).
        """
        check_start(self.params, self.settings, np.array([percept.y]))
        self._direction = start_direction(self.params, self.settings, percept.y)
        self._phase = CROSS

    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        """The force along the path; the phase of the next step."""
        fx, fy, self._phase = target_step(
            self.params, self.settings, self._direction, self._phase, percept
        )
        return fx, fy

    def batched(self, num_envs: int) -> BatchedNcapTarget:
        """The batched form (:class:`vpi_marl.batched.protocols.BatchedPedestrianModel`)."""
        return BatchedNcapTarget(self, num_envs)


def check_start(params: Params, settings: TargetSettings, y: np.ndarray) -> None:
    """ValueError if a crossing target (``path="across"``) starts inside the vehicle's lane."""
    if settings.path == "across":
        inside = np.abs(y - params.lane_centre_y) < 0.5 * params.lane_width
        if inside.any():
            raise ValueError(
                f"pedestrian ncap_target: path = 'across' but the target starts inside the "
                f"vehicle's lane (y = {float(y[inside][0])!r} m, the lane spans "
                f"[0, {params.lane_width}] m); a target walking along the lane (CPLA) "
                "needs path = 'along' (ncap.env_kwargs gives a test's target)"
            )


def start_direction(params: Params, settings: TargetSettings, y: Any) -> Any:
    """+1 toward +y from below the vehicle's lane centre, -1 from above; +1 along the road."""
    if settings.path == "along":
        return y * 0.0 + 1.0
    return select(y < params.lane_centre_y, 1.0, -1.0)


def target_step(
    params: Params,
    settings: TargetSettings,
    direction: Any,
    phase: Any,
    percept: PedestrianPercept | PedestrianPercepts,
) -> tuple[Any, Any, Any]:
    """``(fx, fy, next phase)`` of the target(s): floats, or arrays for many."""
    p = params
    speed = percept.desired_speed
    accel = speed * speed / (2.0 * settings.acceleration_distance)
    if settings.path == "along":
        along_speed = percept.vx
    else:
        along_speed = percept.vy * direction
    push = p.ped_mass * minimum(accel, (speed - along_speed) / p.dt)
    if settings.path == "along":
        return push, push * 0.0, phase
    clear = direction * (percept.y - p.lane_centre_y) > 0.5 * p.lane_width + p.ped_radius
    return push * 0.0, push * direction, select(clear, FINISH, phase)


class BatchedNcapTarget:
    """:class:`NcapTarget` for B episodes: directions and phases as ``(B, 1)`` arrays."""

    def __init__(self, layer: NcapTarget, num_envs: int) -> None:
        self.layer = layer
        self.direction = np.ones((num_envs, 1))
        self.phase = np.full((num_envs, 1), CROSS, dtype=np.int8)
        #: ``(B,)``: the rows whose episodes run (set by the engine).
        self.active = np.ones(num_envs, dtype=bool)

    def reset(self, rows: np.ndarray, percept: PedestrianPercepts) -> None:
        """Start the episodes of ``rows``."""
        layer = self.layer
        check_start(layer.params, layer.settings, percept.y[rows])
        self.direction[rows] = start_direction(layer.params, layer.settings, percept.y[rows])
        self.phase[rows] = CROSS

    def force(self, percept: PedestrianPercepts) -> tuple[np.ndarray, np.ndarray]:
        """Every episode's force, then its phase for the next step."""
        layer = self.layer
        fx, fy, phase = target_step(
            layer.params, layer.settings, self.direction, self.phase, percept
        )
        running = self.active[:, None]
        self.phase = np.where(running, phase, self.phase).astype(np.int8, copy=False)
        return fx, fy


@hookimpl
def register_pedestrian_models(register: Register) -> None:
    """Register ``ncap_target``."""
    register("ncap_target", NcapTarget, TargetSettings)
