"""The batched MPC against B per-episode MPCs fed the same percepts."""

from __future__ import annotations

import numpy as np
import pytest

from vpi_marl.obstruction import ObstructionTest
from vpi_marl.params import make_params

PRESETS = ("paper", "reference")


@pytest.mark.parametrize("preset", PRESETS)
def test_obstruction_mask_and_targets_on_a_batch_equal_them_row_by_row(preset):
    test = ObstructionTest(make_params(preset))
    rng = np.random.default_rng(7)
    points = rng.uniform(-1.0, 1.0, (5, 3, 15, 4)) * [5.0, 4.0, 0.5, 2.0] + [0.0, 1.6, 0.0, 0.0]
    mask, targets = test.mask(points), test.targets(points)
    assert mask.shape == targets.shape == (5, 3, 15)
    assert 0 < mask.sum() < mask.size
    for i in range(5):
        for j in range(3):
            assert np.array_equal(mask[i, j], test.mask(points[i, j]))
            assert np.array_equal(targets[i, j], test.targets(points[i, j]))
