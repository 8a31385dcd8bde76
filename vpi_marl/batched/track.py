"""The vehicles' view of the pedestrians in B episodes: tracks and their predictions.

The batched :class:`~vpi_marl.track.ObservedTrack`: ``history`` is a preallocated
``(B, n_ped, n_steps + 1, 4)`` array of observed states ``[x, y, vx, vy]``, ``length``
the ``(B,)`` number of rows observed in each episode; the current state is also held in
``x``, ``y``, ``vx``, ``vy`` (``(B, n_ped)``). The prediction is computed at most once
per step, for every episode at once, and only when a layer asks for it. An episode with
occluders starts its track at the first step in the line of sight, as the single
engine's (:mod:`vpi_marl.track`): until then its row of ``x`` ... is NaN and its
``length`` 0.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vpi_marl.batched.state import BatchedWorld
from vpi_marl.geometry import sight_blocked
from vpi_marl.outputs import check_array
from vpi_marl.params import Params


class BatchedTrack:
    """The observed pedestrian tracks of B episodes and their predictor's output."""

    def __init__(
        self,
        predictor: Any,
        name: str,
        params: Params,
        num_envs: int,
        n_ped: int = 1,
        check: bool = True,
    ):
        """``check``: check the predictor's output (all but a built-in predictor's)."""
        self.predictor = predictor
        self.name = name
        self.check = check
        self.horizon = params.prediction_steps
        self.dt = params.dt
        self.history = np.zeros((num_envs, params.n_steps + 1, n_ped, 4)).transpose(0, 2, 1, 3)
        flat = self.history.transpose(0, 2, 1, 3).reshape(-1, n_ped, 4)
        #: One 1-D view of ``history`` per pedestrian and column, indexed by episode and
        #: step (``(B * (n_steps + 1),)``): a scatter into it is twice as fast as into the
        #: 3-D array.
        self._columns = [[flat[:, i, column] for i in range(n_ped)] for column in range(4)]
        self.length = np.zeros(num_envs, dtype=np.int64)
        #: The slot of each episode's first step in those views.
        self._starts = np.arange(num_envs) * (params.n_steps + 1)
        self.x = self.y = self.vx = self.vy = np.full((num_envs, n_ped), np.nan)
        self._prediction: np.ndarray | None = None
        self._shape = (num_envs, n_ped, self.horizon, 4)
        self._front_overhang, self._sensor_y = params.front_overhang, params.lane_centre_y
        #: ``(B, K, 4)`` occluders per episode (NaN rows: none), and the episodes whose
        #: pedestrian is not perceived yet.
        self._occluders = np.full((num_envs, 0, 4), np.nan)
        self.waiting = np.zeros(num_envs, dtype=bool)
        #: Whether every episode's pedestrian is perceived (the usual case: no occluders).
        self.all_seen = True

    def reset(
        self,
        rows: np.ndarray,
        occluders: list[tuple[tuple[float, float, float, float], ...]] | None = None,
    ) -> None:
        """Forget the tracks of episodes ``rows`` and reset the predictor's rows.

        ``occluders[n]`` are those of ``rows[n]``'s new episode (none if None).
        """
        self.predictor.reset(rows)
        self.length[rows] = 0
        self._prediction = None
        if self._occluders.shape[1]:
            self._occluders[rows] = np.nan
        if occluders is not None and any(occluders):
            most = max(len(boxes) for boxes in occluders)
            if most > self._occluders.shape[1]:
                grown = np.full((len(self.length), most, 4), np.nan)
                grown[:, : self._occluders.shape[1]] = self._occluders
                self._occluders = grown
            for row, boxes in zip(rows.tolist(), occluders, strict=True):
                if boxes:
                    self._occluders[row, : len(boxes)] = boxes
        if self._occluders.shape[1]:
            self.waiting[rows] = np.isfinite(self._occluders[rows]).all(axis=-1).any(axis=-1)
            self.all_seen = not self.waiting.any()

    def _in_sight(self, world: BatchedWorld, rows: np.ndarray | None) -> np.ndarray | None:
        """``rows`` without those whose pedestrian is still hidden (marked as seen else)."""
        candidates = np.flatnonzero(self.waiting)
        if rows is not None:
            candidates = np.intersect1d(candidates, rows)
        if candidates.size:
            hidden = sight_blocked(
                world.veh_s[candidates, 0] + self._front_overhang,
                np.full(candidates.size, self._sensor_y),
                world.ped_x[candidates, 0],
                world.ped_y[candidates, 0],
                self._occluders[candidates],
            )
            self.waiting[candidates[~hidden]] = False
        self.all_seen = not self.waiting.any()
        observed = np.arange(len(self.length)) if rows is None else rows
        return observed[~self.waiting[observed]]

    def observe(self, world: BatchedWorld, rows: np.ndarray | None = None) -> None:
        """Append each pedestrian's current state to the tracks of ``rows`` (all if None).

        Not for episodes whose pedestrian is still hidden behind an occluder.
        """
        self.x, self.y, self.vx, self.vy = world.ped_x, world.ped_y, world.ped_vx, world.ped_vy
        if not self.all_seen:
            rows = self._in_sight(world, rows)
            hidden = self.waiting[:, None]
            self.x, self.y, self.vx, self.vy = (
                np.where(hidden, np.nan, value) for value in (self.x, self.y, self.vx, self.vy)
            )
        slots = self._starts + self.length
        if rows is None:
            self.length += 1
        else:
            slots = slots[rows]
            self.length[rows] += 1
        for columns, values in zip(self._columns, (self.x, self.y, self.vx, self.vy), strict=True):
            for i, column in enumerate(columns):
                column[slots] = values[:, i] if rows is None else values[:, i][rows]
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
        """The predictor's ``(B, n_ped, prediction_steps, 4)`` output for this step.

        Checked as the single engine's (:func:`vpi_marl.outputs.check_array`), unless
        the predictor is a built-in one.
        """
        if self._prediction is None:
            out = self.predictor.predict(self.history, self.length, self.horizon, self.dt)
            if self.check:
                check_array(f"predictor {self.name!r}", out, self._shape, rows=True)
            self._prediction = out
        return self._prediction
