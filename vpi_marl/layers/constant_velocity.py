"""Vehicle perception: the paper's linear predictor (Sec. IV-A).

Only the last observed state is used; it is propagated at the last observed velocity.
"""

from __future__ import annotations

import numpy as np

from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.params import Params


class ConstantVelocityPredictor:
    """x(k+n) = x(k) + n dt v(k), v(k+n) = v(k) for n = 1..horizon."""

    def __init__(self, params: Params | None = None) -> None:
        self._steps = np.empty((0, 1))

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        """The ``(horizon, 4)`` states 1..horizon steps ahead of ``history[-1]``."""
        if self._steps.shape[0] != horizon:
            self._steps = np.arange(1, horizon + 1, dtype=float).reshape(-1, 1)
        now = history[-1]
        out = np.empty((horizon, 4))
        np.multiply(self._steps, now[2:4] * dt, out=out[:, 0:2])
        out[:, 0:2] += now[0:2]
        out[:, 2:4] = now[2:4]
        return out


@hookimpl
def register_predictors(register: Register) -> None:
    """Register ``constant_velocity``."""
    register("constant_velocity", ConstantVelocityPredictor)
