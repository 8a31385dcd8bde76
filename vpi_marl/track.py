"""The vehicle's view of the pedestrian: the observed track and its predictor's output.

Behind an occluder (a scenario's parked car) the pedestrian is not perceived: the track
starts at the first step the vehicle's line of sight to it is clear
(:func:`vpi_marl.geometry.sight_blocked`) and is kept from then on; until then the
current state is NaN (``x != x``), so no layer finds the pedestrian ahead or in the lane,
and :attr:`ObservedTrack.all_seen` is False.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vpi_marl.geometry import sight_blocked
from vpi_marl.outputs import check_array
from vpi_marl.params import Params
from vpi_marl.protocols import Predictor
from vpi_marl.world import World


class ObservedTrack:
    """The pedestrian track the vehicle has observed, and its prediction from now.

    A :class:`~vpi_marl.protocols.PredictionFeed`. The last row is always the current
    state, also held as floats in :attr:`x`, :attr:`y`, :attr:`vx`, :attr:`vy`. The
    history is a preallocated ``(n_steps + 1, 4)`` array; the prediction is computed at
    most once per step, and only when a layer asks for it.
    """

    def __init__(self, predictor: Predictor, name: str, params: Params) -> None:
        self.predictor = predictor
        self.name = name
        self.horizon = params.prediction_steps
        self._shape = (params.prediction_steps, 4)
        self.dt = params.dt
        self.history = np.zeros((params.n_steps + 1, 4))
        self.length = 0
        self.x = self.y = self.vx = self.vy = math.nan
        self._prediction: np.ndarray | None = None
        self._front_overhang, self._sensor_y = params.front_overhang, params.lane_centre_y
        #: ``(1, K, 4)`` occluders of the episode, None without any.
        self._occluders: np.ndarray | None = None
        #: Whether the pedestrian has been perceived (always, without occluders).
        self.all_seen = True

    def reset(self, occluders: tuple[tuple[float, float, float, float], ...] = ()) -> None:
        """Forget the track and reset the predictor; ``occluders`` block the view."""
        self.predictor.reset()
        self.length = 0
        self._prediction = None
        self._occluders = np.array(occluders, dtype=float).reshape(1, -1, 4) if occluders else None
        self.all_seen = True

    def observe(self, world: World) -> None:
        """Append the current pedestrian state (at most ``n_steps + 1`` per episode).

        Not until the pedestrian is first in the line of sight, in an occluded scenario.
        """
        if self.length == 0 and self._occluders is not None:
            self.all_seen = not bool(
                sight_blocked(
                    np.array([world.veh_s + self._front_overhang]),
                    np.array([self._sensor_y]),
                    np.array([world.ped_x]),
                    np.array([world.ped_y]),
                    self._occluders,
                )[0]
            )
            if not self.all_seen:
                self.x = self.y = self.vx = self.vy = math.nan
                return
        row = self.history[self.length]
        x = self.x = world.ped_x
        y = self.y = world.ped_y
        vx = self.vx = world.ped_vx
        vy = self.vy = world.ped_vy
        row[0], row[1], row[2], row[3] = x, y, vx, vy
        self.length += 1
        self._prediction = None

    def refresh(self) -> None:
        """Forget this step's prediction: the predictor's output has changed (an action)."""
        self._prediction = None

    def current(self) -> np.ndarray:
        """The latest observed state ``[x, y, vx, vy]`` (NaN before it is perceived)."""
        if self.length == 0:
            return np.full(4, np.nan)
        row: np.ndarray = self.history[self.length - 1]
        return row

    def observed(self) -> np.ndarray:
        """Every observed state of the episode, ``(k, 4)``, oldest first (a view)."""
        observed: np.ndarray = self.history[: self.length]
        return observed

    def predicted(self) -> np.ndarray:
        """The predictor's ``(prediction_steps, 4)`` output for the current step."""
        if self._prediction is None:
            out = self.predictor.predict(self.history[: self.length], self.horizon, self.dt)
            check_prediction(self.name, out, self._shape)
            self._prediction = out
        return self._prediction


def check_prediction(name: str, out: Any, shape: tuple[int, int]) -> None:
    """Raise ValueError unless ``out`` is a finite float array of ``shape`` (check_array)."""
    check_array(f"predictor {name!r}", out, shape)
