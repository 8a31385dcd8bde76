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
        self._horizon, self._dt = 0, 0.0
        self._scale = np.zeros((0, 4))

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        """The ``(horizon, 4)`` states 1..horizon steps ahead of ``history[-1]``."""
        if horizon != self._horizon or dt != self._dt:
            # Row n: [n dt, n dt, 0, 0], so that now + scale * [vx, vy, vx, vy] is the
            # prediction; elementwise only, hence bit-identical on every machine.
            self._scale = np.zeros((horizon, 4))
            self._scale[:, 0] = self._scale[:, 1] = np.arange(1, horizon + 1) * dt
            self._horizon, self._dt = horizon, dt
        now = history[-1]
        out = self._scale * now[_VELOCITY_TWICE]
        out += now
        return out  # type: ignore[no-any-return]


_VELOCITY_TWICE = np.array([2, 3, 2, 3])


@hookimpl
def register_predictors(register: Register) -> None:
    """Register ``constant_velocity``."""
    register("constant_velocity", ConstantVelocityPredictor)
