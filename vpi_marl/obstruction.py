"""Which predicted pedestrian states obstruct the vehicle's lane (paper Sec. IV-C).

A predicted point obstructs the lane when its lateral extent ``[y - r, y + r]``
overlaps the lane ``[0, W_lane]``; its longitudinal target is ``x - r``. The radius r is
R_p (``obstruction_radius="pedestrian_radius"``) or, reproducing the reference code,
the point's v_x (``"velocity_x"``: the code reads column 2 of the prediction array).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from vpi_marl.params import Params
from vpi_marl.protocols import PredictionFeed

if TYPE_CHECKING:
    from vpi_marl.batched.track import BatchedTrack


class ObstructionTest:
    """The lane-obstruction test of OAC and MPC, configured once from the parameters."""

    def __init__(self, params: Params) -> None:
        self.lane_width = params.lane_width
        self.use_velocity_x = params.obstruction_radius == "velocity_x"
        self.radius = params.ped_radius
        self.includes_current = params.obstruction_includes_current

    def radii(self, points: np.ndarray) -> np.ndarray | float:
        """The radius used for each point of ``points`` (``(n, 4)`` states)."""
        return points[:, 2] if self.use_velocity_x else self.radius

    def mask(self, points: np.ndarray) -> np.ndarray:
        """Boolean ``(n,)``: which of ``points`` obstruct the lane.

        ``y + r > 0 and y - r < W`` written as ``|y - W/2| < W/2 + r``.
        """
        half = 0.5 * self.lane_width
        return np.abs(points[:, 1] - half) < half + self.radii(points)

    def targets(self, points: np.ndarray) -> np.ndarray:
        """Longitudinal targets ``x - r`` [m] of ``points``."""
        return points[:, 0] - self.radii(points)

    def first(self, track: PredictionFeed) -> tuple[int, float] | None:
        """``(steps_ahead, target)`` of the first obstructing point of ``track``, or None.

        ``steps_ahead`` is 0 for the current state (tested only when
        ``obstruction_includes_current``), n for the n-th predicted state.
        """
        lane_width = self.lane_width
        if self.includes_current:
            x, y = track.x, track.y
            r = track.vx if self.use_velocity_x else self.radius
            if -r < y < lane_width + r:
                return 0, x - r
        # A Python scan of one column beats the vectorised mask here: it stops at the
        # first hit, and a handful of numpy calls on 30 rows costs more than the loop.
        predicted = track.predicted()
        ys = predicted[:, 1].tolist()
        if self.use_velocity_x:
            for n, (y, r) in enumerate(zip(ys, predicted[:, 2].tolist(), strict=True)):
                if -r < y < lane_width + r:
                    return n + 1, float(predicted[n, 0]) - r
            return None
        r = self.radius
        low, high = -r, lane_width + r  # y + r > 0 and y - r < W, one chained comparison
        for n, y in enumerate(ys):
            if low < y < high:
                return n + 1, float(predicted[n, 0]) - r
        return None

    def first_batch(self, track: BatchedTrack) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(hit, steps_ahead, target)`` of each episode's first obstructing point.

        :meth:`first` for B episodes, ``(B, n_ped)`` each; ``steps_ahead`` and
        ``target`` are meaningless where ``hit`` is False.
        """
        points = track.predicted()
        first_step = 1
        if self.includes_current:
            points = np.concatenate((track.current()[:, :, None], points), axis=2)
            first_step = 0
        y = points[..., 1]
        r = points[..., 2] if self.use_velocity_x else self.radius
        obstructs = (-r < y) & (y < self.lane_width + r)
        index = obstructs.argmax(axis=-1)
        chosen = np.take_along_axis(points, index[..., None, None], axis=2)[..., 0, :]
        radius = chosen[..., 2] if self.use_velocity_x else self.radius
        hit = np.asarray(obstructs.any(axis=-1))
        return hit, index + first_step, chosen[..., 0] - radius
