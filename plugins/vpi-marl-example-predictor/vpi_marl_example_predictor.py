"""An example vpi_marl plugin: a constant-acceleration pedestrian predictor.

The built-in ``constant_velocity`` predictor propagates the last observed state at its
velocity. This one also uses the previous observed state to estimate the pedestrian's
acceleration and propagates under that (bounded) acceleration:

    a        = clip((v_k - v_{k-1}) / dt)
    x(k + n) = x_k + n dt v_k + 0.5 (n dt)^2 a
    v(k + n) = v_k + n dt a                      for n = 1..horizon

The plugin is found through the ``vpi_marl`` entry point in this distribution's
``pyproject.toml``; the host then calls :func:`register_predictors` once, when it
collects its registry. After ``pip install``, select it by name, with or without its
setting::

    vpi_marl.run_episode(predictor="constant_acceleration")
    vpi_marl.run_episode(predictor={"type": "constant_acceleration", "max_accel": 0.5})
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vpi_marl import Settings, hookimpl, setting
from vpi_marl.hookspecs import Register
from vpi_marl.params import Params

#: The name this plugin registers its predictor under.
NAME = "constant_acceleration"


@dataclass(frozen=True)
class ConstantAccelerationSettings(Settings):
    """The predictor's own settings: checked when built, listed by ``vpi-marl plugins``."""

    max_accel: float = setting(
        1.5, "m/s^2", "bound on the magnitude of the estimated acceleration", ge=0.0
    )


class ConstantAccelerationPredictor:
    """Propagates the last observed state under the last observed acceleration.

    The acceleration is the finite difference of the last two observed velocities,
    ``(v_k - v_{k-1}) / dt``, with its magnitude clipped to :attr:`max_accel`: walking
    accelerations are small, and a larger difference (a pedestrian stopping at the
    kerb or starting to cross) extrapolated over a horizon of seconds would predict the
    pedestrian far away, or walking backwards. With a single observed state (the
    first step of an episode) the acceleration is taken as zero, i.e. the prediction
    is the constant-velocity one.

    The predictor is stateless between calls, so :meth:`reset` has nothing to forget.

    Attributes:
        max_accel: bound on the magnitude of the estimated acceleration [m/s^2].
    """

    def __init__(
        self, params: Params | None = None, settings: ConstantAccelerationSettings | None = None
    ) -> None:
        """Build the predictor.

        Args:
            params: the resolved parameters; the host calls the factory as
                ``factory(params, settings)``. Unused: the predictor needs only ``dt``
                and the horizon, which it receives in :meth:`predict`.
            settings: the checked settings; ``None`` for their defaults. A
                ``max_accel`` of 0 gives the constant-velocity prediction.
        """
        settings = ConstantAccelerationSettings() if settings is None else settings
        self.max_accel = settings.max_accel
        self._key: tuple[int, float] = (0, 0.0)
        self._t = np.zeros((0, 1))
        self._half_t2 = np.zeros((0, 1))

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def acceleration(self, history: np.ndarray, dt: float) -> np.ndarray:
        """The clipped acceleration estimate ``[ax, ay]`` [m/s^2] from ``history``.

        Args:
            history: ``(k, 4)`` observed states ``[x, y, vx, vy]``, oldest first.
            dt: time between two observed states [s].

        Returns:
            ``(v_k - v_{k-1}) / dt``, scaled down to magnitude :attr:`max_accel` if it
            is larger; zeros when ``k == 1``.
        """
        if len(history) < 2:
            return np.zeros(2)
        accel = (history[-1, 2:4] - history[-2, 2:4]) / dt
        magnitude = math.hypot(accel[0], accel[1])
        if magnitude > self.max_accel:
            accel *= self.max_accel / magnitude
        return accel  # type: ignore[no-any-return]

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        """Predict the pedestrian's states under constant (clipped) acceleration.

        Args:
            history: ``(k, 4)`` observed pedestrian states ``[x, y, vx, vy]``, oldest
                first, last row = now (``k >= 1``). Read only; not kept.
            horizon: number of steps to predict.
            dt: step length [s].

        Returns:
            ``(horizon, 4)``: the predicted states 1..horizon steps ahead of
            ``history[-1]``, a new array.
        """
        if self._key != (horizon, dt):
            # Column vectors of n dt and (n dt)^2 / 2, n = 1..horizon: broadcasting them
            # against [vx, vy] and [ax, ay] gives the whole horizon without a loop.
            t = np.arange(1, horizon + 1, dtype=float)[:, np.newaxis] * dt
            self._t, self._half_t2 = t, 0.5 * t * t
            self._key = (horizon, dt)
        now = history[-1]
        velocity = now[2:4]
        accel = self.acceleration(history, dt)
        out = np.empty((horizon, 4))
        out[:, 0:2] = now[0:2] + self._t * velocity + self._half_t2 * accel
        out[:, 2:4] = velocity + self._t * accel
        return out


@hookimpl
def register_predictors(register: Register) -> None:
    """Register ``constant_acceleration`` with its settings class."""
    register(NAME, ConstantAccelerationPredictor, settings=ConstantAccelerationSettings)
