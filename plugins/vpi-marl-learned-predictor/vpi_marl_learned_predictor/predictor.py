"""The learned pedestrian predictor (``predictor="learned_mlp"``).

An MLP trained on pedestrian tracks of this project's own simulation predicts the
correction to the constant-velocity prediction: the states 1..30 steps (3.0 s) ahead
are ``constant velocity + MLP(features)``, with the features of
:mod:`vpi_marl_learned_predictor.features` (the velocities over the last 0.9 s and the
current position). Inference is numpy only (:mod:`vpi_marl_learned_predictor.mlp`).

Horizon and dt
--------------
The model runs on its own 0.1 s grid. At ``dt = 0.1`` s and ``horizon <= 30`` (the
``paper`` MPC's 15 steps, the ``reference`` MPC's and OAC's 30) its output is
truncated. A longer horizon is rolled out autoregressively: the predicted states are
appended to the window and the model is run again from the last of them, 30 steps at a
time. At any other ``dt`` the history is linearly interpolated onto the model's grid,
the model is rolled out over ``horizon * dt``, and its states are linearly
interpolated at the caller's times.

Start of an episode and invalid input
-------------------------------------
With fewer observed states than the window (the first 0.9 s of an episode), the track
is extended backwards at the first observed velocity, as in training. A row of the
history that is not finite (a lost observation) ends the usable track: only the rows
after it are used, as if the track had started there. A non-finite current state, a
history that is not a non-empty ``(k, 4)`` array, a ``horizon`` that is not an integer
>= 1 or a ``dt`` that is not a finite number > 0 raise ``ValueError``.

Settings
--------
One, ``weights`` (:class:`LearnedPredictorSettings`): the ``.npz`` file of the network,
``None`` for the shipped :data:`WEIGHTS`; e.g. ``{"type": "learned_mlp", "weights":
"my/mlp.npz"}``. A missing file, or one that does not hold a network of this model's
sizes, is a ``ValueError`` naming the file when the layer is built.
"""

from __future__ import annotations

import math
import operator
import zipfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from vpi_marl.params import Params
from vpi_marl.settings import Settings, setting
from vpi_marl_learned_predictor import features as feat
from vpi_marl_learned_predictor import mlp

#: The weights shipped with the package, and their training record.
WEIGHTS = Path(str(resources.files("vpi_marl_learned_predictor") / "weights" / "mlp.npz"))
RECORD = WEIGHTS.with_suffix(".json")


@dataclass(frozen=True)
class LearnedPredictorSettings(Settings):
    """Which trained network the predictor runs."""

    weights: str | None = setting(
        None, "-", "the network's .npz file, from the training command (None: the shipped one)"
    )


class LearnedPredictor:
    """Constant velocity corrected by a trained MLP; see the module.

    Attributes:
        network: the numpy network.
        weights: the file it was loaded from.
    """

    def __init__(
        self, params: Params | None = None, settings: LearnedPredictorSettings | None = None
    ) -> None:
        """Load the network.

        Args:
            params: the resolved parameters; the host calls the factory as
                ``factory(params, settings)``. Unused: ``dt`` and the horizon come with
                each :meth:`predict` call.
            settings: which weights to load; ``None`` for the defaults (the shipped
                :data:`WEIGHTS`).

        Raises:
            ValueError: if the weights file does not exist, is not a weights file, or
                does not hold a network of this model's input and output sizes.
        """
        settings = LearnedPredictorSettings() if settings is None else settings
        given = settings.weights
        self.weights = WEIGHTS if given is None else Path(given).resolve()
        where = f"weights = {str(self.weights) if given is None else given!r}"
        if not self.weights.is_file():
            raise ValueError(f"{where}: no such file")
        try:
            self.network = mlp.load(self.weights)
        except ValueError as error:
            raise ValueError(f"{where}: {error}") from None
        except (OSError, EOFError, zipfile.BadZipFile) as error:
            raise ValueError(f"{where}: not a weights file ({error})") from None
        sizes = (self.network.n_inputs, self.network.n_outputs)
        if sizes != (feat.N_FEATURES, feat.N_OUTPUTS):
            raise ValueError(
                f"{where}: a network with {sizes[0]} inputs and {sizes[1]} outputs, "
                f"expected {feat.N_FEATURES} and {feat.N_OUTPUTS}"
            )

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def block(self, window: np.ndarray) -> np.ndarray:
        """``(HORIZON, 4)``: the states 1..HORIZON model steps after ``window``'s last."""
        out = feat.constant_velocity(window[-1])
        out += self.network(feat.features(window)).reshape(feat.HORIZON, 4)
        return out

    def rollout(self, window: np.ndarray, steps: int) -> np.ndarray:
        """``(steps, 4)``: the states 1..steps model steps ahead, in blocks of HORIZON."""
        first = self.block(window)
        if steps <= feat.HORIZON:
            return first[:steps]
        blocks = [first]
        produced = feat.HORIZON
        while produced < steps:
            track = np.concatenate([window, *blocks])
            blocks.append(self.block(track[-feat.HISTORY :]))
            produced += feat.HORIZON
        return np.concatenate(blocks)[:steps]

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        """Predict the pedestrian's states.

        Args:
            history: ``(k, 4)`` observed pedestrian states ``[x, y, vx, vy]``, oldest
                first, last row = now (``k >= 1``). Read only; not kept.
            horizon: number of steps to predict.
            dt: step length [s], also the spacing of ``history``.

        Returns:
            ``(horizon, 4)`` float64: the predicted states 1..horizon steps ahead, a new
            array.

        Raises:
            ValueError: for invalid arguments (see the module).
        """
        try:
            steps = operator.index(horizon)
        except TypeError:
            steps = 0
        if isinstance(horizon, bool) or steps < 1:
            raise ValueError(f"horizon = {horizon!r}: expected an integer >= 1")
        window = feat.window(feat.recent_rows(history, dt), dt)
        if dt == feat.MODEL_DT:
            return self.rollout(window, steps)
        model_steps = math.ceil(steps * dt / feat.MODEL_DT - 1e-9)
        states = np.concatenate([window[-1:], self.rollout(window, model_steps)])
        model_t = np.arange(model_steps + 1, dtype=float) * feat.MODEL_DT
        t = np.arange(1, steps + 1, dtype=float) * dt
        out = np.empty((steps, 4))
        for column in range(4):
            out[:, column] = np.interp(t, model_t, states[:, column])
        return out
