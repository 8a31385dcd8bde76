"""Geometry: the vehicle contour, distances, the collision test, the line of sight.

The vehicle is an axis-aligned rectangle ``[s - rear_overhang, s + front_overhang] x
[lane_centre_y - width/2, lane_centre_y + width/2]``. Every function but
:func:`sight_blocked` (arrays only) takes floats (one episode) or numpy arrays (the
batched engine) alike (:mod:`vpi_marl.ops`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vpi_marl.ops import clip, maximum, norm, select


def closest_point(
    px: Any, py: Any, x_min: Any, x_max: Any, y_min: Any, y_max: Any
) -> tuple[Any, Any]:
    """The point of the rectangle closest to ``(px, py)`` (the influential point s_inf)."""
    return clip(px, x_min, x_max), clip(py, y_min, y_max)


def distance_to_rectangle(px: Any, py: Any, x_min: Any, x_max: Any, y_min: Any, y_max: Any) -> Any:
    """Euclidean distance from ``(px, py)`` to the rectangle; 0 inside it."""
    dx = maximum(maximum(x_min - px, px - x_max), 0.0)
    dy = maximum(maximum(y_min - py, py - y_max), 0.0)
    return norm(dx, dy)


def inside_inflated(
    px: Any,
    py: Any,
    x_min: Any,
    x_max: Any,
    y_min: Any,
    y_max: Any,
    margin: float,
) -> Any:
    """Whether ``(px, py)`` lies strictly inside the rectangle grown by ``margin`` per side.

    This is the collision test: the pedestrian's centre inside the vehicle rectangle
    inflated by the pedestrian radius R_p.
    """
    return (
        (x_min - margin < px)
        & (px < x_max + margin)
        & (y_min - margin < py)
        & (py < y_max + margin)
    )


def across_lane(y: Any, from_far_side: Any, lane_width: float) -> Any:
    """How far across the lane a pedestrian is, for the conflict-area tests [m].

    ``y`` for one who crosses from the near kerb; ``W_lane - y`` (mirrored about the
    lane) for one who starts beyond its far edge and crosses the other way.
    """
    return select(from_far_side, lane_width - y, y)


def sight_blocked(
    x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray, boxes: np.ndarray
) -> np.ndarray:
    """Whether the segment from ``(x0, y0)`` to ``(x1, y1)`` crosses any of ``boxes``.

    ``x0 ... y1`` are ``(...)`` arrays, ``boxes`` ``(..., K, 4)`` rectangles ``(x_min,
    x_max, y_min, y_max)`` (rows of NaN are no box); the Liang-Barsky clip of the segment
    against each box, where a segment that only touches a box's edge is not blocked.
    Both engines call it on arrays, so they decide alike.
    """
    dx, dy = (x1 - x0)[..., None], (y1 - y0)[..., None]
    x0, y0 = x0[..., None], y0[..., None]
    enter = np.zeros(np.broadcast_shapes(dx.shape, boxes.shape[:-1]))
    leave = np.ones_like(enter)
    inside = np.isfinite(boxes).all(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        for p, q in (
            (-dx, x0 - boxes[..., 0]),
            (dx, boxes[..., 1] - x0),
            (-dy, y0 - boxes[..., 2]),
            (dy, boxes[..., 3] - y0),
        ):
            parallel = p == 0.0
            inside &= ~(parallel & (q <= 0.0))  # parallel to this edge and outside it
            t = q / p
            enter = np.where(~parallel & (p < 0.0), np.maximum(enter, t), enter)
            leave = np.where(~parallel & (p > 0.0), np.minimum(leave, t), leave)
    blocked: np.ndarray = (inside & (enter < leave)).any(axis=-1)
    return blocked
