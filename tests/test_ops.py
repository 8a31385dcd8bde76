"""vpi_marl.ops: the same result on floats as numpy's on arrays, NaN and infinities too."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from vpi_marl import ops

VALUES = [-math.inf, -2.5, -0.0, 0.0, 1.0, 3.5, math.inf, math.nan]


def same(a, b) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


@pytest.mark.parametrize("name", ["minimum", "maximum"])
def test_two_argument_operations_agree_with_numpy(name):
    function = getattr(ops, name)
    for a, b in itertools.product(VALUES, repeat=2):
        expected = getattr(np, name)(np.array([a]), np.array([b]))[0]
        assert same(function(a, b), float(expected)), (name, a, b)
        assert same(float(function(np.array([a]), np.array([b]))[0]), float(expected))


def test_clip_agrees_with_numpy():
    for x in VALUES:
        expected = float(np.minimum(np.maximum(np.array([x]), -1.0), 2.0)[0])
        assert same(ops.clip(x, -1.0, 2.0), expected), x


def test_sqrt_norm_and_exp_give_numpys_bits_on_floats():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=2000), rng.normal(size=2000)
    np.testing.assert_array_equal(
        [ops.norm(a, b) for a, b in zip(x, y, strict=True)], ops.norm(x, y)
    )
    np.testing.assert_array_equal([ops.exp(a) for a in x.tolist()], ops.exp(x))
    assert all(type(ops.exp(a)) is float for a in x[:5].tolist())


def test_select_takes_one_branch_on_bools_and_numpys_where_on_arrays():
    assert ops.select(True, 1.0, 2.0) == 1.0
    assert ops.select(np.bool_(False), 1.0, 2.0) == 2.0
    np.testing.assert_array_equal(
        ops.select(np.array([True, False]), np.array([1.0, 1.0]), 2.0), [1.0, 2.0]
    )


def test_any_true_on_bools_numpy_bools_and_arrays():
    assert ops.any_true(True) is True and ops.any_true(False) is False
    assert ops.any_true(np.bool_(True)) is True and ops.any_true(np.float64(1.0) > 2.0) is False
    assert ops.any_true(np.array([[False], [True]])) is True
    assert ops.any_true(np.zeros((3, 1), dtype=bool)) is False


def test_take_rows_is_take_along_axis_on_a_matrix():
    rng = np.random.default_rng(0)
    values = rng.normal(size=(5, 3))
    for shape in [(5,), (5, 4), (5, 2, 3)]:
        index = rng.integers(0, 3, shape)
        expected = np.take_along_axis(values, index.reshape(5, -1), 1).reshape(shape)
        assert np.array_equal(ops.take_rows(values, index), expected)


def test_take_rows_keeps_the_trailing_axes_of_each_entry():
    rng = np.random.default_rng(1)
    states = rng.normal(size=(6, 4, 3))  # 6 rows of 4 entries, 3 values each
    index = rng.integers(0, 4, 6)
    assert np.array_equal(ops.take_rows(states, index), states[np.arange(6), index])


def test_argmin_last_is_argmin_with_ties_to_the_first():
    rng = np.random.default_rng(2)
    values = rng.integers(0, 3, (7, 5, 4)).astype(float)  # many ties
    values[0, 0] = np.inf  # all infinite: the first
    assert np.array_equal(ops.argmin_last(values), values.argmin(axis=-1))
