"""The PedestrianDynamics check: pedestrian motion under the speed and acceleration limits.

``advance`` may change only the pedestrian's position and velocity (``ped_x``,
``ped_y``, ``ped_vx``, ``ped_vy``), must leave them finite, and must keep the speed
within ``ped_max_speed`` [m/s] and the acceleration within ``ped_max_accel`` [m/s^2].
The closed loop runs twice: with the default layers, and driven by
:class:`~vpi_marl.testing.FullForcePedestrian`, which asks for three times the force
limit.
"""

from __future__ import annotations

import math
from typing import Any

from vpi_marl.params import Params
from vpi_marl.settings import check_episodes
from vpi_marl.simulation import Layers
from vpi_marl.testing import harness
from vpi_marl.testing.harness import Checked, Driver, LayerLike, SettingsLike, Subject
from vpi_marl.testing.stress import FullForcePedestrian
from vpi_marl.world import World

KIND = "pedestrian_dynamics"
#: The world's fields a pedestrian motion layer may change.
PEDESTRIAN_FIELDS: tuple[str, ...] = ("ped_x", "ped_y", "ped_vx", "ped_vy")
#: The closed loop's drivers: the default layers, then the stress test.
DRIVERS: tuple[Driver, ...] = ({}, {"pedestrian": FullForcePedestrian})


def expect_finite_fields(label: str, what: str, world: World, names: tuple[str, ...]) -> None:
    """AssertionError unless the fields ``names`` of ``world`` are finite."""
    bad = [n for n in names if not math.isfinite(getattr(world, n))]
    if bad:
        details = ", ".join(f"{n} = {getattr(world, n)!r}" for n in bad)
        raise AssertionError(f"{label}: {what} left non-finite state ({details})")


class CheckedPedestrianDynamics(Checked):
    """Checks every ``advance`` call of the closed loop: fields, finiteness, limits."""

    def __init__(self, inner: Any, subject: Subject, params: Params) -> None:
        super().__init__(inner, KIND, subject.label)
        self.params = params

    def reset(self) -> None:
        """Reset the layer."""
        self.inner.reset()

    def advance(self, world: World, fx: float, fy: float) -> None:
        """Advance, then check what changed against the limits."""
        p, label = self.params, self.label
        before = harness.snapshot_world(world)
        self.inner.advance(world, fx, fy)
        what = f"advance(world, {fx!r}, {fy!r})"
        harness.expect_world_changes_only(label, what, world, before, PEDESTRIAN_FIELDS)
        expect_finite_fields(label, what, world, PEDESTRIAN_FIELDS)
        speed = math.hypot(world.ped_vx, world.ped_vy)
        if not harness.within(speed, 0.0, p.ped_max_speed):
            raise AssertionError(
                f"{label}: {what} reached speed {speed!r} m/s; "
                f"the limit is ped_max_speed = {p.ped_max_speed} m/s"
            )
        accel = math.hypot(world.ped_vx - before["ped_vx"], world.ped_vy - before["ped_vy"]) / p.dt
        if not harness.within(accel, 0.0, p.ped_max_accel):
            raise AssertionError(
                f"{label}: {what} accelerated at {accel!r} m/s^2; "
                f"the limit is ped_max_accel = {p.ped_max_accel} m/s^2"
            )


def _wrap(subject: Subject, layer: Any, params: Params, layers: Layers) -> dict[str, Any]:
    return {KIND: CheckedPedestrianDynamics(layer, subject, params)}


def check_pedestrian_dynamics(
    dynamics: LayerLike,
    params: Params | str = "paper",
    *,
    episodes: int = 3,
    seed: int = 0,
    settings: SettingsLike = None,
) -> None:
    """Check a pedestrian motion layer against the PedestrianDynamics contract.

    The rules of this module's docstring in the closed loop, with the default layers
    and with the stress test (:mod:`vpi_marl.testing`). Arguments as
    :func:`~vpi_marl.testing.check_predictor`.

    Raises:
        AssertionError: naming the layer and what failed.
        ValueError: for an unknown name, a bad spec or an invalid ``episodes``.
        TypeError: for something that is not a layer, or bad ``settings``.
    """
    check_episodes(episodes)
    resolved = harness.resolve_params(params)
    subject = harness.subject(KIND, dynamics, resolved, settings)
    harness.closed_loop(subject, resolved, episodes, seed, _wrap, DRIVERS)
