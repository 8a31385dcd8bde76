"""The crossing phases of the layer contract and the phase of a position."""

import pytest

from vpi_marl.params import make_params
from vpi_marl.phases import Phase, PhaseOfPosition

APPROACH, WAIT, CROSS, FINISH = Phase


def test_codes_and_labels_are_stable():
    assert [(p.name, int(p), p.label) for p in Phase] == [
        ("APPROACH", 0, "approach"),
        ("WAIT", 1, "wait"),
        ("CROSS", 2, "cross"),
        ("FINISH", 3, "finish"),
    ]
    assert Phase.CROSS == 2  # an int: infos carry it as a number


@pytest.mark.parametrize(
    ("y", "phase"),
    [
        (-2.0, APPROACH),
        (-1.0, APPROACH),  # not beyond wait_y - tol = -1.0
        (-0.99, WAIT),
        (-0.1, WAIT),
        (0.0, CROSS),
        (3.0, CROSS),
        (3.46, CROSS),
        (3.47, FINISH),  # the body has left the lane: 3.2 + 0.27
        (10.0, FINISH),
    ],
)
def test_phase_of_position(y, phase):
    assert PhaseOfPosition(make_params())(y) is phase


@pytest.mark.parametrize(("y", "phase"), [(5.89, CROSS), (5.91, FINISH)])
def test_phase_of_position_with_the_reference_finish_rule(y, phase):
    # |y - 6.4| < 0.5
    assert PhaseOfPosition(make_params("reference"))(y) is phase
