"""Vehicle contour geometry: closest contour point, distance and the collision test.

The vehicle is an axis-aligned rectangle ``[s - rear_overhang, s + front_overhang] x
[lane_centre_y - width/2, lane_centre_y + width/2]``. Every function takes floats (one
episode) or numpy arrays (the batched engine) alike (:mod:`vpi_marl.ops`).
"""

from __future__ import annotations

from typing import Any

from vpi_marl.ops import clip, maximum, norm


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
