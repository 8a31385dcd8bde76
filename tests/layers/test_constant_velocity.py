"""The constant-velocity predictor: x(k+n) = x(k) + n dt v(k)."""

import numpy as np

from tests.helpers import close
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor


def test_constant_velocity_prediction():
    history = np.array([[9.0, 9.0, 9.0, 9.0], [0.0, -2.0, 0.1, 1.4]])
    out = ConstantVelocityPredictor().predict(history, 3, 0.1)
    expected = [[n * 0.1 * 0.1, -2.0 + n * 0.1 * 1.4, 0.1, 1.4] for n in (1, 2, 3)]
    assert out.shape == (3, 4)
    assert out == close(np.array(expected))
