"""The VehicleController check: vehicle interaction, the acceleration command.

Every command must be a finite number [m/s^2]. The controller decides on its
:class:`~vpi_marl.percepts.VehiclePercept` only: it must not write it, nor its observed
track (``percept.pedestrian``: the latest state, the observed rows, the predictor's
output), nor the world, and must not reach the simulation's world.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from vpi_marl.params import Params
from vpi_marl.percepts import VehiclePercept
from vpi_marl.settings import check_episodes
from vpi_marl.simulation import Layers
from vpi_marl.testing import harness
from vpi_marl.testing.harness import Checked, LayerLike, SettingsLike, Subject

KIND = "vehicle"


class PredictionSpy(Checked):
    """The predictor of a controller's episode, keeping a copy of its latest output.

    So that :class:`CheckedVehicle` can tell whether the controller wrote into the
    prediction it read (the host hands the same array to every reader of the step).
    """

    def __init__(self, inner: Any) -> None:
        super().__init__(inner, "predictor", "predictor")
        self.latest: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        """Reset the predictor."""
        self.inner.reset()
        self.latest = None

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        """The predictor's output; a copy is kept."""
        out: np.ndarray = self.inner.predict(history, horizon, dt)
        self.latest = (out, np.array(out, copy=True))
        return out


class CheckedVehicle(Checked):
    """Checks every call of the closed loop: the command, the percept, the track, the world."""

    def __init__(self, inner: Any, subject: Subject, spy: PredictionSpy) -> None:
        super().__init__(inner, KIND, subject.label)
        self.spy = spy

    def _call(self, what: str, call: Callable[[VehiclePercept], Any], percept: Any) -> Any:
        label = self.label
        before, world = harness.snapshot_fields(percept), self.world_before()
        feed = percept.pedestrian
        latest = (feed.x, feed.y, feed.vx, feed.vy)
        observed = np.array(feed.observed(), copy=True)
        self.spy.latest = None  # only what is predicted during this call
        out = call(percept)
        harness.expect_unchanged(label, what, "its percept", percept, before)
        now = (feed.x, feed.y, feed.vx, feed.vy)
        if now != latest:
            raise AssertionError(
                f"{label}: {what} changed the observed pedestrian state (x, y, vx, vy) from "
                f"{latest} to {now}; the track belongs to the host, read only"
            )
        if not np.array_equal(feed.observed(), observed):
            raise AssertionError(
                f"{label}: {what} wrote into the observed track (percept.pedestrian."
                "observed()); the track belongs to the host, read only"
            )
        if self.spy.latest is not None and not np.array_equal(*self.spy.latest):
            raise AssertionError(
                f"{label}: {what} wrote into the prediction (percept.pedestrian.predicted()); "
                "the host hands the same array to every reader, read only"
            )
        self.expect_world_unchanged(what, world)
        return out

    def reset(self, percept: VehiclePercept) -> None:
        """Reset the controller."""
        self.percept = percept
        self._call("reset()", self.inner.reset, percept)

    def command(self, percept: VehiclePercept) -> float:
        """The controller's command, checked."""
        self.percept = percept
        return harness.real(
            self.label, "command()", self._call("command()", self.inner.command, percept)
        )


def _wrap(subject: Subject, layer: Any, params: Params, layers: Layers) -> dict[str, Any]:
    spy = PredictionSpy(layers.predictor)
    return {KIND: CheckedVehicle(layer, subject, spy), "predictor": spy}


def check_vehicle_controller(
    controller: LayerLike,
    params: Params | str = "paper",
    *,
    episodes: int = 3,
    seed: int = 0,
    settings: SettingsLike = None,
) -> None:
    """Check a vehicle interaction layer against the VehicleController contract.

    The command and percept rules of this module's docstring in the closed loop
    (:mod:`vpi_marl.testing`). Arguments as :func:`~vpi_marl.testing.check_predictor`.

    Raises:
        AssertionError: naming the controller and what failed.
        ValueError: for an unknown name, a bad spec or an invalid ``episodes``.
        TypeError: for something that is not a layer, or bad ``settings``.
    """
    check_episodes(episodes)
    resolved = harness.resolve_params(params)
    subject = harness.subject(KIND, controller, resolved, settings)
    harness.closed_loop(subject, resolved, episodes, seed, _wrap)
