"""The GapEstimator check: pedestrian perception, what the pedestrian sees of the vehicle.

Every estimate must be a :class:`~vpi_marl.percepts.VehicleEstimate` (a bare gap is
not enough): a finite contour (``rear <= front``, ``y_min <= y_max``), finite speed and
command, and a gap that is a real number, ``math.inf`` allowed, NaN not. The world must
be left untouched. Called directly on a vehicle stopped 10 m before the crossing line,
the estimator must report ``math.inf``.
"""

from __future__ import annotations

import math
from typing import Any

from vpi_marl.params import Params
from vpi_marl.percepts import VehicleEstimate
from vpi_marl.settings import check_episodes
from vpi_marl.simulation import Layers
from vpi_marl.testing import harness
from vpi_marl.testing.harness import Checked, LayerLike, SettingsLike, Subject
from vpi_marl.world import World

KIND = "gap_estimator"


def expect_estimate(label: str, out: Any) -> VehicleEstimate:
    """``out``, or AssertionError unless it is a valid :class:`VehicleEstimate`."""
    if not isinstance(out, VehicleEstimate):
        raise AssertionError(
            f"{label}: estimate() returned {out!r}; expected a vpi_marl.percepts."
            "VehicleEstimate (the vehicle's contour, speed, command and gap; a bare gap is "
            "not enough)"
        )
    for name in VehicleEstimate._fields:
        harness.real(label, f"estimate().{name}", getattr(out, name), allow_inf=name == "gap")
    if not (out.rear <= out.front and out.y_min <= out.y_max):
        raise AssertionError(
            f"{label}: estimate() returned the contour rear = {out.rear!r}, front = "
            f"{out.front!r}, y_min = {out.y_min!r}, y_max = {out.y_max!r}; expected "
            "rear <= front and y_min <= y_max"
        )
    return out


class CheckedGapEstimator(Checked):
    """Checks every ``estimate`` call of the closed loop: the estimate, the world."""

    def __init__(self, inner: Any, subject: Subject) -> None:
        super().__init__(inner, KIND, subject.label)

    def reset(self) -> None:
        """Reset the estimator."""
        self.inner.reset()

    def estimate(self, world: World) -> VehicleEstimate:
        """The estimator's output, checked; the world must be left untouched."""
        before = harness.snapshot_world(world)
        out = expect_estimate(self.label, self.inner.estimate(world))
        harness.expect_world_changes_only(self.label, "estimate()", world, before, ())
        return out


def _wrap(subject: Subject, layer: Any, params: Params, layers: Layers) -> dict[str, Any]:
    return {KIND: CheckedGapEstimator(layer, subject)}


def _directly(subject: Subject, params: Params, seed: int) -> None:
    world = World(params)
    world.veh_s = -(10.0 + params.front_overhang)
    world.veh_v = 0.0
    harness.restart(subject.layer, seed)
    gap = CheckedGapEstimator(subject.layer, subject).estimate(world).gap
    if gap != math.inf:
        raise AssertionError(
            f"{subject.label}: estimate() of a stopped vehicle 10 m before the crossing line "
            f"returned the gap {gap!r}; the contract asks for math.inf"
        )


def check_gap_estimator(
    estimator: LayerLike,
    params: Params | str = "paper",
    *,
    episodes: int = 3,
    seed: int = 0,
    settings: SettingsLike = None,
) -> None:
    """Check a pedestrian perception layer against the GapEstimator contract.

    The estimate and the stopped vehicle of this module's docstring, plus the
    closed-loop checks (:mod:`vpi_marl.testing`). Arguments as
    :func:`~vpi_marl.testing.check_predictor`.

    Raises:
        AssertionError: naming the estimator and what failed.
        ValueError: for an unknown name, a bad spec or an invalid ``episodes``.
        TypeError: for something that is not a layer, or bad ``settings``.
    """
    check_episodes(episodes)
    resolved = harness.resolve_params(params)
    subject = harness.subject(KIND, estimator, resolved, settings)
    with harness.own_randomness(subject.label, "estimate()"):
        _directly(subject, resolved, seed)
    harness.closed_loop(subject, resolved, episodes, seed, _wrap)
