"""Vehicle contour geometry: closest contour point, distance and the collision test.

The vehicle is an axis-aligned rectangle ``[s - rear_overhang, s + front_overhang] x
[lane_centre_y - width/2, lane_centre_y + width/2]``. All functions take plain floats:
they are on the per-step path.
"""

from __future__ import annotations

import math


def closest_point(
    px: float, py: float, x_min: float, x_max: float, y_min: float, y_max: float
) -> tuple[float, float]:
    """The point of the rectangle closest to ``(px, py)`` (the influential point s_inf)."""
    return min(max(px, x_min), x_max), min(max(py, y_min), y_max)


def distance_to_rectangle(
    px: float, py: float, x_min: float, x_max: float, y_min: float, y_max: float
) -> float:
    """Euclidean distance from ``(px, py)`` to the rectangle; 0 inside it."""
    dx = x_min - px if px < x_min else (px - x_max if px > x_max else 0.0)
    dy = y_min - py if py < y_min else (py - y_max if py > y_max else 0.0)
    return math.hypot(dx, dy)


def inside_inflated(
    px: float,
    py: float,
    x_min: float,
    x_max: float,
    y_min: float,
    y_max: float,
    margin: float,
) -> bool:
    """Whether ``(px, py)`` lies strictly inside the rectangle grown by ``margin`` per side.

    This is the collision test: the pedestrian's centre inside the vehicle rectangle
    inflated by the pedestrian radius R_p.
    """
    return (x_min - margin < px < x_max + margin) and (y_min - margin < py < y_max + margin)
