"""Vehicle contour geometry: the closest point, the distance and the collision test."""

import math

import pytest

from tests.helpers import close
from vpi_marl.geometry import closest_point, distance_to_rectangle, inside_inflated


@pytest.mark.parametrize(
    ("point", "closest", "distance"),
    [
        ((2.0, 5.0), (2.0, 2.0), 3.0),  # above a side
        ((-3.0, 1.0), (0.0, 1.0), 3.0),  # left of a side
        ((7.0, 6.0), (4.0, 2.0), 5.0),  # corner: sqrt(3^2 + 4^2)
        ((-1.0, -1.0), (0.0, 0.0), math.sqrt(2.0)),  # corner
        ((1.0, 1.0), (1.0, 1.0), 0.0),  # inside
        ((4.0, 2.0), (4.0, 2.0), 0.0),  # on the corner
    ],
)
def test_distance_to_rectangle(point, closest, distance):
    box = (0.0, 4.0, 0.0, 2.0)
    assert closest_point(*point, *box) == close(closest)
    assert distance_to_rectangle(*point, *box) == close(distance)


@pytest.mark.parametrize(
    ("point", "inside"),
    [
        ((2.0, 1.0), True),
        ((4.49, 1.0), True),
        ((4.5, 1.0), False),  # strict
        ((-0.5, 1.0), False),
        ((2.0, -0.49), True),
        ((4.4, 2.4), True),  # the rectangle is grown per side, corners stay square
        ((5.0, 1.0), False),
    ],
)
def test_inside_inflated(point, inside):
    assert inside_inflated(*point, 0.0, 4.0, 0.0, 2.0, 0.5) is inside
