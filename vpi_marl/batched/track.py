"""The vehicles' view of the pedestrians in B episodes: tracks and their predictions.

The batched :class:`~vpi_marl.track.ObservedTrack`: ``history`` is a preallocated
``(B, n_ped, n_steps + 1, 4)`` array of observed states ``[x, y, vx, vy]``, ``length``
the ``(B,)`` number of rows observed in each episode; the current state is also held in
``x``, ``y``, ``vx``, ``vy`` (``(B, n_ped)``). The prediction is computed at most once
per step, for every episode at once, and only when a layer asks for it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vpi_marl.batched.state import BatchedWorld
from vpi_marl.params import Params


class BatchedTrack:
    """The observed pedestrian tracks of B episodes and their predictor's output."""

    def __init__(self, predictor: Any, name: str, params: Params, num_envs: int, n_ped: int = 1):
        self.predictor = predictor
        self.name = name
        self.horizon = params.prediction_steps
        self.dt = params.dt
        self.history = np.zeros((num_envs, params.n_steps + 1, n_ped, 4)).transpose(0, 2, 1, 3)
        self._steps = params.n_steps + 1
        self._flat = self.history.transpose(0, 2, 1, 3).reshape(-1, n_ped, 4)
        self.length = np.zeros(num_envs, dtype=np.int64)
        self._rows = np.arange(num_envs)
        self.x = self.y = self.vx = self.vy = np.full((num_envs, n_ped), np.nan)
        self._prediction: np.ndarray | None = None
        self._shape = (num_envs, n_ped, self.horizon, 4)

    def reset(self, rows: np.ndarray) -> None:
        """Forget the tracks of episodes ``rows`` and reset the predictor's rows."""
        self.predictor.reset(rows)
        self.length[rows] = 0
        self._prediction = None

    def observe(self, world: BatchedWorld, rows: np.ndarray | None = None) -> None:
        """Append each pedestrian's current state to the tracks of ``rows`` (all if None)."""
        self.x, self.y, self.vx, self.vy = world.ped_x, world.ped_y, world.ped_vx, world.ped_vy
        if rows is None:
            slots = self._rows * self._steps + self.length
            self.length += 1
        else:
            slots = rows * self._steps + self.length[rows]
            self.length[rows] += 1
        flat = self._flat  # (B * (n_steps + 1), n_ped, 4): one row per episode and step
        for column, values in enumerate((self.x, self.y, self.vx, self.vy)):
            flat[slots, :, column] = values if rows is None else values[rows]
        self._prediction = None

    def refresh(self) -> None:
        """Forget this step's prediction: the predictor's output has changed (an action)."""
        self._prediction = None

    def current(self) -> np.ndarray:
        """The latest observed states, ``(B, n_ped, 4)``."""
        return np.stack((self.x, self.y, self.vx, self.vy), axis=-1)

    def observed(self, i: int) -> np.ndarray:
        """Episode ``i``'s observed states ``(k, 4)`` of pedestrian 0, oldest first (a view)."""
        observed: np.ndarray = self.history[i, 0, : self.length[i]]
        return observed

    def predicted(self) -> np.ndarray:
        """The predictor's ``(B, n_ped, prediction_steps, 4)`` output for this step."""
        if self._prediction is None:
            out = self.predictor.predict(self.history, self.length, self.horizon, self.dt)
            if not (isinstance(out, np.ndarray) and out.shape == self._shape):
                raise ValueError(
                    f"predictor {self.name!r} (batched) returned "
                    f"{getattr(out, 'shape', type(out).__name__)}; expected an array of "
                    f"shape {self._shape}"
                )
            self._prediction = out
        return self._prediction
