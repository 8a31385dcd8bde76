"""The PedestrianModel check: pedestrian interaction, the force and the crossing phase.

Every force must be a pair of finite numbers [N]; ``phase`` must always be a
:class:`~vpi_marl.phases.Phase` (a string or a bare integer is not one), after
``reset`` and after every step. The model decides on its
:class:`~vpi_marl.percepts.PedestrianPercept` only: it must not write it (nor the
world), and must not reach the simulation's world.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from vpi_marl.params import Params
from vpi_marl.percepts import PedestrianPercept
from vpi_marl.phases import Phase
from vpi_marl.settings import check_episodes
from vpi_marl.simulation import Layers
from vpi_marl.testing import harness
from vpi_marl.testing.harness import Checked, LayerLike, SettingsLike, Subject

KIND = "pedestrian"
_PHASES = ", ".join(f"Phase.{phase.name}" for phase in Phase)


def expect_phase(label: str, phase: Any) -> Phase:
    """``phase``, or AssertionError unless it is a :class:`Phase`."""
    if not isinstance(phase, Phase):
        raise AssertionError(
            f"{label}: phase = {phase!r} ({type(phase).__name__}); expected a "
            f"vpi_marl.phases.Phase, one of {_PHASES}"
        )
    return phase


class CheckedPedestrian(Checked):
    """Checks every call of the closed loop: the force, the phase, the percept, the world."""

    def __init__(self, inner: Any, subject: Subject) -> None:
        super().__init__(inner, KIND, subject.label)

    @property
    def phase(self) -> Phase:
        """The model's phase, checked."""
        return expect_phase(self.label, self.inner.phase)

    def _call(self, what: str, call: Callable[[PedestrianPercept], Any], percept: Any) -> Any:
        before, world = harness.snapshot_fields(percept), self.world_before()
        out = call(percept)
        harness.expect_unchanged(self.label, what, "its percept", percept, before)
        self.expect_world_unchanged(what, world)
        return out

    def reset(self, percept: PedestrianPercept) -> None:
        """Reset the model; its phase must be a Phase."""
        self.percept = percept
        self._call("reset()", self.inner.reset, percept)
        _ = self.phase

    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        """The model's force, checked; then its phase."""
        self.percept = percept
        out = self._call("force()", self.inner.force, percept)
        if not isinstance(out, tuple | list | np.ndarray) or len(out) != 2:
            raise AssertionError(f"{self.label}: force() returned {out!r}; expected (fx, fy)")
        fx, fy = (harness.real(self.label, "force()", f) for f in out)
        _ = self.phase
        return fx, fy


def _wrap(subject: Subject, layer: Any, params: Params, layers: Layers) -> dict[str, Any]:
    return {KIND: CheckedPedestrian(layer, subject)}


def check_pedestrian_model(
    model: LayerLike,
    params: Params | str = "paper",
    *,
    episodes: int = 3,
    seed: int = 0,
    settings: SettingsLike = None,
) -> None:
    """Check a pedestrian interaction layer against the PedestrianModel contract.

    The force, phase and percept rules of this module's docstring in the closed loop
    (:mod:`vpi_marl.testing`). Arguments as :func:`~vpi_marl.testing.check_predictor`.

    Raises:
        AssertionError: naming the model and what failed.
        ValueError: for an unknown name, a bad spec or an invalid ``episodes``.
        TypeError: for something that is not a layer, or bad ``settings``.
    """
    check_episodes(episodes)
    resolved = harness.resolve_params(params)
    subject = harness.subject(KIND, model, resolved, settings)
    harness.closed_loop(subject, resolved, episodes, seed, _wrap)
