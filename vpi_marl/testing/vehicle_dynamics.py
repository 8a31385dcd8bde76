"""The VehicleDynamics check: the vehicle's actuator limits and longitudinal motion.

``limit`` must return a finite command and leave the world untouched; ``advance`` may
change only ``veh_s``, ``veh_v`` and ``veh_u``, must leave them finite, must record the
applied command in ``veh_u``, and the actuator limits must hold: u in ``[u_min, u_max]``
[m/s^2], the speed in ``[v_min, v_max]`` [m/s], and the change of u per step within
``[du_min dt, du_max dt]`` except in a step that ends at a speed bound. The closed loop
runs twice: with the default layers, and driven by
:class:`~vpi_marl.testing.BangBangVehicle`, which commands three times the bounds.
"""

from __future__ import annotations

from typing import Any

from vpi_marl.params import Params
from vpi_marl.settings import check_episodes
from vpi_marl.simulation import Layers
from vpi_marl.testing import harness
from vpi_marl.testing.harness import Checked, Driver, LayerLike, SettingsLike, Subject
from vpi_marl.testing.pedestrian_dynamics import expect_finite_fields
from vpi_marl.testing.stress import BangBangVehicle
from vpi_marl.world import World

KIND = "vehicle_dynamics"
#: The world's fields a vehicle motion layer may change.
VEHICLE_FIELDS: tuple[str, ...] = ("veh_s", "veh_v", "veh_u")
#: The closed loop's drivers: the default layers, then the stress test.
DRIVERS: tuple[Driver, ...] = ({}, {"vehicle": BangBangVehicle})


class CheckedVehicleDynamics(Checked):
    """Checks every ``limit`` and ``advance`` call of the closed loop."""

    def __init__(self, inner: Any, subject: Subject, params: Params) -> None:
        super().__init__(inner, KIND, subject.label)
        self.params = params

    def reset(self) -> None:
        """Reset the layer."""
        self.inner.reset()

    def limit(self, world: World, u: float) -> float:
        """The applied command, checked; the world must be left untouched."""
        before = harness.snapshot_world(world)
        applied = harness.real(self.label, f"limit(world, {u!r})", self.inner.limit(world, u))
        harness.expect_world_changes_only(self.label, "limit()", world, before, ())
        return applied

    def advance(self, world: World, u: float) -> None:
        """Advance, then check what changed against the limits."""
        p, label = self.params, self.label
        before = harness.snapshot_world(world)
        self.inner.advance(world, u)
        what = f"advance(world, {u!r})"
        harness.expect_world_changes_only(label, what, world, before, VEHICLE_FIELDS)
        expect_finite_fields(label, what, world, VEHICLE_FIELDS)
        if world.veh_u != u:
            raise AssertionError(
                f"{label}: {what} recorded veh_u = {world.veh_u!r}; it must record the "
                "applied command (the next step's rate limit starts from it)"
            )
        if not harness.within(u, p.u_min, p.u_max):
            raise AssertionError(
                f"{label}: limit() let through u = {u!r} m/s^2; "
                f"expected [u_min, u_max] = [{p.u_min}, {p.u_max}]"
            )
        v = world.veh_v
        if not harness.within(v, p.v_min, p.v_max):
            raise AssertionError(
                f"{label}: {what} reached speed {v!r} m/s; "
                f"expected [v_min, v_max] = [{p.v_min}, {p.v_max}]"
            )
        at_speed_bound = harness.within(v, p.v_min, p.v_min) or harness.within(v, p.v_max, p.v_max)
        change = u - before["veh_u"]
        if not at_speed_bound and not harness.within(change, p.du_min * p.dt, p.du_max * p.dt):
            raise AssertionError(
                f"{label}: the command changed by {change!r} m/s^2 in one step "
                f"(from {before['veh_u']!r} to {u!r}) while the speed was within its bounds; "
                f"the rate limit allows [du_min dt, du_max dt] = "
                f"[{p.du_min * p.dt}, {p.du_max * p.dt}]"
            )


def _wrap(subject: Subject, layer: Any, params: Params, layers: Layers) -> dict[str, Any]:
    return {KIND: CheckedVehicleDynamics(layer, subject, params)}


def check_vehicle_dynamics(
    dynamics: LayerLike,
    params: Params | str = "paper",
    *,
    episodes: int = 3,
    seed: int = 0,
    settings: SettingsLike = None,
) -> None:
    """Check a vehicle motion layer against the VehicleDynamics contract.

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
