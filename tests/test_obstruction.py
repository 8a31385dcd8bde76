"""The lane-obstruction test of OAC and MPC (paper Sec. IV-C), with both radius rules."""

import itertools

import numpy as np
import pytest

from tests.helpers import FakeFeed, close
from vpi_marl.layers.constant_velocity import extrapolate, steps_ahead, times_ahead
from vpi_marl.obstruction import ObstructionTest
from vpi_marl.params import make_params

POINTS = np.array(
    [
        [1.0, -0.3, 0.0, 1.0],  # -0.3 + 0.27 < 0: outside with R_p
        [2.0, -0.2, 0.3, 1.0],  # -0.2 + 0.27 > 0: inside with R_p; -0.2 + 0.3 > 0 with v_x
        [3.0, 3.4, 0.0, 1.0],  # 3.4 - 0.27 < 3.2: inside with R_p; 3.4 - 0 > 3.2 with v_x
        [4.0, 3.5, 0.0, 1.0],  # 3.5 - 0.27 > 3.2: outside
        [5.0, -0.2, 0.1, 1.0],  # R_p: inside; v_x: -0.2 + 0.1 < 0 outside
    ]
)


def test_obstruction_with_pedestrian_radius():
    test = ObstructionTest(make_params())
    assert test.mask(POINTS).tolist() == [False, True, True, False, True]
    assert test.targets(POINTS) == close(
        [1.0 - 0.27, 2.0 - 0.27, 3.0 - 0.27, 4.0 - 0.27, 5.0 - 0.27]
    )
    assert test.first(FakeFeed(POINTS[0], POINTS)) == (2, close(2.0 - 0.27))


def test_obstruction_with_velocity_x_radius():
    test = ObstructionTest(make_params(obstruction_radius="velocity_x"))
    assert test.mask(POINTS).tolist() == [False, True, False, False, False]
    assert test.targets(POINTS) == close([1.0, 2.0 - 0.3, 3.0, 4.0, 5.0 - 0.1])
    assert test.first(FakeFeed(POINTS[0], POINTS)) == (2, close(2.0 - 0.3))


def test_obstruction_boundaries_are_strict():
    # dyadic numbers, exact arithmetic: W = 3.25, r = v_x = 0.25
    # y + r = 0 (touching the near edge) and y - r = W (touching the far edge) do not
    # obstruct; 0.125 m further inside does
    test = ObstructionTest(make_params(lane_width=3.25, obstruction_radius="velocity_x"))
    points = np.array(
        [
            [0.0, -0.25, 0.25, 1.0],  # y + r = 0
            [0.0, -0.125, 0.25, 1.0],  # y + r = 0.125 > 0
            [0.0, 3.5, 0.25, 1.0],  # y - r = 3.25 = W
            [0.0, 3.375, 0.25, 1.0],  # y - r = 3.125 < W
        ]
    )
    assert test.mask(points).tolist() == [False, True, False, True]
    with_current = ObstructionTest(
        make_params(
            lane_width=3.25, obstruction_radius="velocity_x", obstruction_includes_current=True
        )
    )
    assert with_current.first(FakeFeed(points[0], points[[0, 2]])) is None
    assert with_current.first(FakeFeed(points[2], points[[0, 2]])) is None
    assert with_current.first(FakeFeed(points[1], points[[0, 2]])) == (0, close(0.0 - 0.25))


def test_obstruction_none():
    test = ObstructionTest(make_params())
    assert test.first(FakeFeed(POINTS[0], POINTS[[0, 3]])) is None


def test_obstruction_includes_current():
    current = np.array([-0.5, 1.0, 0.4, 1.0])  # in the lane
    paper = ObstructionTest(make_params())
    with_current = ObstructionTest(make_params(obstruction_includes_current=True))
    ref = ObstructionTest(make_params("reference"))
    assert paper.first(FakeFeed(current, POINTS)) == (2, close(2.0 - 0.27))
    assert with_current.first(FakeFeed(current, POINTS)) == (0, close(-0.5 - 0.27))
    assert ref.first(FakeFeed(current, POINTS)) == (0, close(-0.5 - 0.4))
    # a current state outside the lane falls through to the predictions
    outside = np.array([0.0, -2.0, 0.0, 1.0])
    assert with_current.first(FakeFeed(outside, POINTS)) == (2, close(2.0 - 0.27))


def test_constant_velocity_shortcut_is_the_test_on_the_prediction():
    # first_ahead (the constant-velocity predictor's points, not built) gives the bits of
    # first_of on the built prediction, for one state and for a batch, every rule
    from vpi_marl.layers.constant_velocity import extrapolate, steps_ahead, times_ahead

    rng = np.random.default_rng(4)
    near = np.column_stack(
        [rng.uniform(-3, 3, 400), rng.uniform(-3, 6, 400), rng.uniform(-2, 2, (400, 2))]
    )
    near[::7, 1] = -0.27  # on the near edge with R_p
    near[::11, 3] = 0.0  # standing still
    far = near.copy()  # most of them out of reach of the lane: only a few are moved
    far[::3, 1] = -20.0
    far[1::3, 1] = 20.0
    for states, settings in itertools.product(
        (near, far),
        (
            {},
            {"obstruction_radius": "velocity_x"},
            {"obstruction_includes_current": True},
            {"obstruction_radius": "velocity_x", "obstruction_includes_current": True},
        ),
    ):
        test = ObstructionTest(make_params(**settings))
        first_step = 0 if test.includes_current else 1
        predicted = extrapolate(states, steps_ahead(15, 0.1))
        points = predicted
        if test.includes_current:
            points = np.concatenate((states[:, None], predicted), axis=1)
        hit, steps, target = test.first_of(points, first_step)
        x, y, vx, vy = states.T
        got = test.first_ahead(x, y, vx, vy, times_ahead(15, 0.1))
        np.testing.assert_array_equal(got[0], hit)
        np.testing.assert_array_equal(got[1][hit], steps[hit])
        np.testing.assert_array_equal(got[2][hit], target[hit])
        assert 0 < hit.sum() < len(hit)
        for i in range(0, 400, 13):  # one state, floats
            one = test.first_ahead(*states[i].tolist(), times_ahead(15, 0.1))
            assert bool(one[0]) == hit[i]
            if hit[i]:
                assert (int(one[1]), float(one[2])) == (steps[i], target[i])


@pytest.mark.parametrize("radius", ["pedestrian_radius", "velocity_x"])
def test_the_batch_finds_the_first_obstructing_step_of_every_kind_of_state(radius):
    # the first step from the crossing of the lane's edge (give or take a step of
    # rounding, tested exactly), against the test on every built point: states that land
    # on an edge at some step, creep, stand, rush across within one step, or are unseen
    from vpi_marl.layers.constant_velocity import extrapolate, steps_ahead, times_ahead

    test = ObstructionTest(make_params(obstruction_radius=radius))
    rng = np.random.default_rng(7)
    n, horizon = 20_000, 30
    times = times_ahead(horizon, 0.1)
    y = rng.uniform(-12.0, 15.0, n)
    vy = rng.normal(0.0, 2.0, n)
    step = rng.integers(1, horizon + 1, n)
    edges = np.array([-0.27, 3.47, 0.0, 3.2])
    lands = rng.random(n) < 0.3  # exactly on an edge at step `step`
    y = np.where(lands, rng.choice(edges, n) - vy * times[step - 1], y)
    vy[::17] = 0.0
    vy[1::17] = 1e-13
    vy[2::17] = 80.0  # across the lane within one step
    x, vx = rng.uniform(-5.0, 40.0, n), rng.normal(0.0, 0.5, n)
    y[:5] = np.nan
    states = np.column_stack([x, y, vx, vy])
    hit, steps, target = test.first_of(extrapolate(states, steps_ahead(horizon, 0.1)), 1)
    got = test.first_ahead(x, y, vx, vy, times)
    np.testing.assert_array_equal(got[0], hit)
    np.testing.assert_array_equal(got[1][hit], steps[hit])
    np.testing.assert_array_equal(got[2][hit], target[hit])
    assert 0.1 < hit.mean() < 0.9


def test_the_batch_is_exact_where_a_step_is_a_few_ulps_of_the_position():
    # |vy dt| of a few ulps of y: rounding can move the crossing by many steps there
    from vpi_marl.layers.constant_velocity import extrapolate, steps_ahead, times_ahead

    test = ObstructionTest(make_params())
    rng = np.random.default_rng(11)
    n, horizon = 40_000, 30
    edge = test.lane_width + test.radius
    y = edge + rng.choice([-1.0, 1.0], n) * rng.uniform(0.0, 4e-15, n)
    vy = rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-17.0, -13.0, n)
    x, vx = np.zeros(n), np.zeros(n)
    states = np.column_stack([x, y, vx, vy])
    hit, steps, _ = test.first_of(extrapolate(states, steps_ahead(horizon, 0.1)), 1)
    got = test.first_ahead(x, y, vx, vy, times_ahead(horizon, 0.1))
    np.testing.assert_array_equal(got[0], hit)
    np.testing.assert_array_equal(got[1][hit], steps[hit])
    assert 0 < hit.sum() < n


@pytest.mark.parametrize("preset", ["paper", "reference"])
def test_within_reach_keeps_every_obstruction_of_a_prediction_from_an_estimate(preset):
    """A filter's estimate predicts; the current state is tested with ``includes_current``.

    ``within_reach(..., now=current)`` may prune only states that cannot obstruct:
    every hit of ``first_in(current, prediction)`` must be within reach. ``reference``
    tests the current state too, so leaving ``now`` out would miss hits there.
    """
    params = make_params(preset)
    test = ObstructionTest(params)
    rng = np.random.default_rng(0)
    n = 20_000
    current = np.stack(
        [
            rng.uniform(0, 30, n),
            rng.uniform(-6, 9, n),
            rng.normal(0, 1, n),
            rng.normal(0, 1.5, n),
        ],
        axis=-1,
    )
    estimate = current + rng.normal(0, 0.5, (n, 4))
    times = times_ahead(params.prediction_steps, params.dt)
    steps = steps_ahead(params.prediction_steps, params.dt)
    now = (current[:, 1], current[:, 2])
    reach = test.within_reach(estimate[:, 1], estimate[:, 2], estimate[:, 3], times, now=now)
    hit, _, _ = test.first_in(current, extrapolate(estimate, steps))
    assert hit.sum() > 1_000 and (~reach).sum() > 1_000  # both cases are exercised
    assert not (hit & ~reach).any()
    if params.obstruction_includes_current:
        without_now = test.within_reach(estimate[:, 1], estimate[:, 2], estimate[:, 3], times)
        assert (hit & ~without_now).any()  # the current state's hits need ``now``
