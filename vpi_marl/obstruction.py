"""Which predicted pedestrian states obstruct the vehicle's lane (paper Sec. IV-C).

A predicted point obstructs the lane when its lateral extent ``[y - r, y + r]``
overlaps the lane ``[0, W_lane]``; its longitudinal target is ``x - r``. The radius r is
R_p (``obstruction_radius="pedestrian_radius"``) or, reproducing the reference code,
the point's v_x (``"velocity_x"``: the code reads column 2 of the prediction array).
"""

from __future__ import annotations

import numpy as np

from vpi_marl.params import Params
from vpi_marl.protocols import PredictionFeed


class ObstructionTest:
    """The lane-obstruction test of OAC and MPC, configured once from the parameters."""

    def __init__(self, params: Params) -> None:
        self.lane_width = params.lane_width
        self.use_velocity_x = params.obstruction_radius == "velocity_x"
        self.radius = params.ped_radius
        self.includes_current = params.obstruction_includes_current

    def radii(self, points: np.ndarray) -> np.ndarray | float:
        """The radius used for each point of ``points`` (``(..., n, 4)`` states)."""
        return points[..., 2] if self.use_velocity_x else self.radius

    def mask(self, points: np.ndarray) -> np.ndarray:
        """Boolean ``(..., n)``: which of ``points`` (``(..., n, 4)``) obstruct the lane.

        ``y + r > 0 and y - r < W`` written as ``|y - W/2| < W/2 + r``.
        """
        half = 0.5 * self.lane_width
        return np.abs(points[..., 1] - half) < half + self.radii(points)

    def targets(self, points: np.ndarray) -> np.ndarray:
        """Longitudinal targets ``x - r`` [m] of ``points`` (``(..., n)`` of ``(..., n, 4)``)."""
        return points[..., 0] - self.radii(points)

    def first(self, track: PredictionFeed) -> tuple[int, float] | None:
        """``(steps_ahead, target)`` of the first obstructing point of ``track``, or None.

        ``steps_ahead`` is 0 for the current state (tested only when
        ``obstruction_includes_current``), n for the n-th predicted state.
        """
        lane_width = self.lane_width
        if self.includes_current:
            x, y = track.x, track.y
            r = track.vx if self.use_velocity_x else self.radius
            if y + r > 0.0 and y - r < lane_width:
                return 0, x - r
        # A Python scan of one column beats the vectorised mask here: it stops at the
        # first hit, and a handful of numpy calls on 30 rows costs more than the loop.
        predicted = track.predicted()
        ys = predicted[:, 1].tolist()
        if self.use_velocity_x:
            for n, (y, r) in enumerate(zip(ys, predicted[:, 2].tolist(), strict=True)):
                if y + r > 0.0 and y - r < lane_width:
                    return n + 1, float(predicted[n, 0]) - r
            return None
        r = self.radius
        low, high = -r, lane_width + r  # y + r > 0 and y - r < W, one chained comparison
        for n, y in enumerate(ys):
            if low < y < high:
                return n + 1, float(predicted[n, 0]) - r
        return None
