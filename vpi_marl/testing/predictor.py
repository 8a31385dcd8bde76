"""The Predictor check: vehicle perception, the pedestrian's future from its track.

Besides the closed loop (:mod:`vpi_marl.testing.harness`), :func:`check_predictor` calls
``predict`` directly, as the host does, on observed tracks (histories of 1..n rows,
views into one buffer) with the configured horizon and a horizon of 1: the output must
be a finite float array of shape ``(horizon, 4)`` sharing no memory with the history,
the history must be left untouched, and the same history must give the same prediction
(the same call twice in a row, except for a layer that draws random numbers; the same
track after a restart; a freshly built predictor). A history containing NaN must be
rejected (``ValueError``, or a non-finite output, which the host's
:func:`~vpi_marl.track.check_prediction` turns into a ``ValueError`` naming the
predictor) or handled (a finite prediction); any other exception fails, and so does a
predictor that, after ``reset()``, still predicts differently on a clean track.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vpi_marl.params import Params
from vpi_marl.protocols import Stochastic
from vpi_marl.scenario import Scenario
from vpi_marl.settings import check_episodes
from vpi_marl.simulation import Layers, Simulation, build_layers
from vpi_marl.testing import harness
from vpi_marl.testing.harness import Checked, LayerLike, SettingsLike, Subject
from vpi_marl.track import check_prediction

KIND = "predictor"


def expect_prediction(name: str, out: Any, horizon: int, given: str) -> None:
    """AssertionError unless ``out`` is a finite float array of shape ``(horizon, 4)``."""
    try:
        check_prediction(name, out, (horizon, 4))
    except ValueError as error:
        raise AssertionError(f"{error} (given a {given}, horizon {horizon})") from None


class CheckedPredictor(Checked):
    """Checks every ``predict`` call of the closed loop: output, history, world."""

    def __init__(self, inner: Any, subject: Subject) -> None:
        super().__init__(inner, KIND, subject.label)
        self.name = subject.name

    def reset(self) -> None:
        """Reset the predictor."""
        self.inner.reset()

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        """The predictor's output, checked; the history must be left untouched."""
        before, world = history.copy(), self.world_before()
        out = self.inner.predict(history, horizon, dt)
        expect_prediction(self.name, out, horizon, f"{len(history)}-row history")
        if not np.array_equal(history, before):
            raise AssertionError(f"{self.label}: predict() modified the history it was given")
        self.expect_world_unchanged("predict()", world)
        return out  # type: ignore[no-any-return]


def _wrap(subject: Subject, layer: Any, params: Params, layers: Layers) -> dict[str, Any]:
    return {KIND: CheckedPredictor(layer, subject)}


def _tracks(params: Params, chosen: list[Scenario]) -> list[np.ndarray]:
    """Observed pedestrian tracks ``(n, 4)`` of the default layers in ``chosen``."""
    tracks = []
    for scenario in chosen:
        sim = Simulation(params, build_layers(params))
        sim.reset(scenario)
        sim.run()
        tracks.append(sim.track.observed().copy())
    return tracks


def _replay(
    subject: Subject, predictor: Any, track: np.ndarray, horizon: int, dt: float, lengths: range
) -> list[np.ndarray]:
    """Predict from ``track[:k]`` for each k, as the host does, checking every output."""
    label = subject.label
    buffer = track.copy()
    outputs = []
    for k in lengths:
        history = buffer[:k]
        try:
            out = predictor.predict(history, horizon, dt)
        except Exception as error:
            raise AssertionError(
                f"{label}: predict() raised {type(error).__name__}: {error} "
                f"(given a {k}-row history, horizon {horizon})"
            ) from error
        expect_prediction(subject.name, out, horizon, f"{k}-row history")
        if not np.array_equal(buffer, track):
            raise AssertionError(
                f"{label}: predict() modified the history it was given ({k} rows, horizon "
                f"{horizon}); it is a view into the host's buffer and must be left untouched"
            )
        if np.may_share_memory(out, buffer):
            raise AssertionError(
                f"{label}: predict() returned an array sharing memory with the history "
                f"({k} rows); it must return a new array"
            )
        outputs.append(out.copy())
    return outputs


def _first_mismatch(a: list[np.ndarray], b: list[np.ndarray]) -> int | None:
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        if not np.array_equal(x, y):
            return k + 1
    return None


def _directly(subject: Subject, params: Params, tracks: list[np.ndarray], seed: int) -> None:
    label, predictor, dt = subject.label, subject.layer, params.dt
    stochastic = isinstance(predictor, Stochastic)
    for horizon in dict.fromkeys((params.prediction_steps, 1)):
        track, other = tracks[0], tracks[-1]
        lengths = range(1, len(track) + 1)
        harness.restart(predictor, seed)
        first = _replay(subject, predictor, track, horizon, dt, lengths)
        again = _replay(subject, predictor, track, horizon, dt, range(len(track), len(track) + 1))
        if not stochastic and not np.array_equal(again[0], first[-1]):
            raise AssertionError(
                f"{label}: the same {len(track)}-row history predicted twice in a row gave "
                f"different predictions (horizon {horizon})"
            )
        _replay(subject, predictor, other, horizon, dt, range(1, len(other) + 1))
        harness.restart(predictor, seed)
        k = _first_mismatch(first, _replay(subject, predictor, track, horizon, dt, lengths))
        if k is not None:
            raise AssertionError(
                f"{label}: after reset() the same track gave a different prediction from "
                f"the {k}-row history on (horizon {horizon}): reset() must forget the "
                "previous track, and predict() must be deterministic"
                + (" given the generator of reseed()" if stochastic else "")
            )
        if subject.make is not None:
            fresh = subject.make()
            harness.restart(fresh, seed)
            k = _first_mismatch(first, _replay(subject, fresh, track, horizon, dt, lengths))
            if k is not None:
                raise AssertionError(
                    f"{label}: a freshly built predictor predicted differently from the "
                    f"{k}-row history on (horizon {horizon})"
                )
    _nan(subject, params, tracks[0], seed)


def _nan(subject: Subject, params: Params, track: np.ndarray, seed: int) -> None:
    label, predictor = subject.label, subject.layer
    horizon, dt = params.prediction_steps, params.dt
    lengths = range(1, len(track) + 1)
    harness.restart(predictor, seed)
    clean = _replay(subject, predictor, track, horizon, dt, lengths)
    n = min(len(track), 5)
    for row, column in ((n - 1, 0), (n - 1, 3), (0, 1)):
        history = track[:n].copy()
        history[row, column] = math.nan
        where = f"a {n}-row history with NaN at [{row}, {column}]"
        harness.restart(predictor, seed)
        try:
            out = predictor.predict(history, horizon, dt)
        except ValueError:
            pass  # rejected, as the contract allows
        except Exception as error:
            raise AssertionError(
                f"{label}: given {where}, predict() raised {type(error).__name__}: {error}; "
                "reject NaN input with ValueError, or handle it"
            ) from error
        else:
            finite = isinstance(out, np.ndarray) and bool(np.isfinite(out).all())
            if finite:  # handled: it must still be a valid prediction
                expect_prediction(subject.name, out, horizon, where)
        harness.restart(predictor, seed)
        k = _first_mismatch(clean, _replay(subject, predictor, track, horizon, dt, lengths))
        if k is not None:
            raise AssertionError(
                f"{label}: after {where} and reset(), a clean track gave a different "
                f"prediction from the {k}-row history on: NaN input must not outlive reset()"
            )


def check_predictor(
    predictor: LayerLike,
    params: Params | str = "paper",
    *,
    episodes: int = 3,
    seed: int = 0,
    settings: SettingsLike = None,
) -> None:
    """Check a vehicle perception layer against the Predictor contract.

    The direct calls of this module's docstring, then the closed loop with the
    predictor in place of the default (:mod:`vpi_marl.testing`).

    Args:
        predictor: a registered predictor name, a spec ``{"type": name, **settings}``,
            a factory (e.g. the class) or a built predictor (then the fresh-object
            checks are skipped).
        params: the parameters (or a preset name) to build and run it with.
        episodes: closed-loop episodes (and observed tracks) to use, >= 1.
        seed: seeds the one generator behind the scenarios, the actions and the
            layers' random numbers.
        settings: for a factory, the :class:`~vpi_marl.settings.Settings` instance (or
            class, for its defaults) to call it with, as ``factory(params, settings)``;
            without it a factory registered with a settings class gets that class's
            defaults, any other ``factory(params)``.

    Raises:
        AssertionError: naming the predictor and what failed.
        ValueError: for an unknown name, a bad spec or an invalid ``episodes``.
        TypeError: for something that is not a layer, or bad ``settings``.
    """
    check_episodes(episodes)
    resolved = harness.resolve_params(params)
    subject = harness.subject(KIND, predictor, resolved, settings)
    chosen = harness.scenarios(resolved, max(episodes, 2), np.random.default_rng(seed))
    tracks = _tracks(resolved, chosen)
    with harness.own_randomness(subject.label, "predict()"):
        _directly(subject, resolved, tracks, seed)
    harness.closed_loop(subject, resolved, episodes, seed, _wrap)
