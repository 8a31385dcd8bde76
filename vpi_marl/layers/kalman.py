"""Vehicle perception: a Kalman-filter pedestrian predictor (``predictor="kalman"``).

Built on :class:`filterpy.kalman.KalmanFilter`; registered through
``register_predictors`` like any third-party predictor.

Model
-----
A nearly-constant-velocity model on the state ``[x, y, vx, vy]``, with white-noise
acceleration driving each axis independently::

    F = [[1, 0, dt, 0],          Q = sigma_a^2 * [[dt^4/4, dt^3/2],   (per axis,
         [0, 1, 0, dt],                            [dt^3/2, dt^2  ]]    x and y alike)
         [0, 0, 1,  0],
         [0, 0, 0,  1]]

(``filterpy.common.Q_discrete_white_noise(2, dt, sigma_a^2, block_size=2,
order_by_dim=False)``). The whole observed state is measured (``H = I``), with
``R = diag(sigma_p^2, sigma_p^2, sigma_v^2, sigma_v^2)``. The filter starts from the
first observed state with ``P = R``, so the first prediction of an episode is exactly the
constant-velocity one. The prediction is the filter's mean ``m`` propagated without
process noise: ``F^n m`` for n = 1..horizon (``F^n`` is ``F`` with ``n dt`` in place of
``dt``, precomputed for the horizon).

Noise (the settings of :class:`KalmanSettings`, e.g. ``{"type": "kalman", "sigma_a": 0.5}``)
--------------------------------------------------------------------------------------------
- ``sigma_a`` = 1.0 m/s^2 by default: a pedestrian starting or
  stopping reaches or leaves walking speed (~1.4 m/s) in about 1-1.5 s, i.e. ~1 m/s^2,
  while steady walking varies much less. sigma_a is set to the size of those manoeuvres,
  so that they are within the model rather than outliers to it.
- ``sigma_p`` = 0.05 m and ``sigma_v`` = 0.15 m/s by default: the accuracy of a typical pedestrian
  tracker (a few cm in position; velocity, differentiated from positions, to
  ~0.1-0.2 m/s).

The trade-off
-------------
sigma_a sets how fast the filter follows a change of velocity against how much it
smooths the measured one. Measured at dt = 0.1 s with sigma_p, sigma_v as above, on
(a) a straight 1.4 m/s walk observed with that noise (200 seeded tracks; RMS error of
the predicted position 3 s ahead), (b) a noise-free walker who stops in 1 s
(-1.4 m/s^2) and (c) starts again in 0.5 s (+2.8 m/s^2):

=======  ==================  ==================  ===================  ============
sigma_a  (a) 3 s position    (b) largest         (b) estimate below   (c) largest
[m/s^2]  error (RMS)         velocity error      0.05 m/s after stop  velocity err
=======  ==================  ==================  ===================  ============
0.3      0.18 m              0.48 m/s            0.7 s                0.78 m/s
0.5      0.25 m              0.29 m/s            0.4 s                0.54 m/s
1.0      0.35 m              0.13 m/s            0.1 s                0.26 m/s
2.0      0.48 m              0.05 m/s            0.1 s                0.09 m/s
=======  ==================  ==================  ===================  ============

The constant-velocity predictor's error in (a) is 0.64 m (all of the velocity noise
times the 3 s horizon). sigma_a = 1.0 m/s^2 (steady-state gain of a measured velocity on
the estimate ~0.45) still halves it, while a pedestrian who stops at the kerb or starts
to cross is followed within a step or two; a smaller sigma_a smooths more but keeps
predicting a stopped pedestrian walking on (into the road) for half a second or more,
which for a vehicle deciding whether to brake is the costlier error. The simulator's
observations are noise-free, so there the filter only lags the constant-velocity
prediction slightly while the pedestrian changes speed.

Incremental processing
----------------------
The predictor remembers how many rows of the history it has filtered (and the last of
them). A call whose history continues that one (the same last-seen row, the same ``dt``,
at least as long) filters only the new rows: one predict/update per simulation step.
Anything else (a shorter history, a different ``dt``, a different row where the last
seen one was, e.g. a new episode without :meth:`KalmanPredictor.reset`) re-initialises
the filter and filters the whole history, so a call's result depends only on its
history and ``dt``, however the predictor was called before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.params import Params
from vpi_marl.settings import Settings, setting

#: The name this module registers its predictor under.
NAME = "kalman"


@dataclass(frozen=True)
class KalmanSettings(Settings):
    """The Kalman predictor's noise model (see the module for the trade-off)."""

    sigma_a: float = setting(1.0, "m/s^2", "white-noise acceleration std sigma_a", gt=0.0)
    sigma_p: float = setting(0.05, "m", "position measurement noise std sigma_p", gt=0.0)
    sigma_v: float = setting(0.15, "m/s", "velocity measurement noise std sigma_v", gt=0.0)


def transition(dt: float) -> np.ndarray:
    """``F`` of the constant-velocity model: the identity with ``dt`` at (0, 2) and (1, 3)."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    return f


class KalmanPredictor:
    """A nearly-constant-velocity Kalman filter on ``[x, y, vx, vy]``; see the module.

    Attributes:
        accel_std: white-noise acceleration standard deviation sigma_a [m/s^2].
        position_std: measurement noise of x and y, sigma_p [m].
        velocity_std: measurement noise of vx and vy, sigma_v [m/s].
    """

    def __init__(
        self, params: Params | None = None, settings: KalmanSettings | None = None
    ) -> None:
        """Build the predictor.

        Args:
            params: the resolved parameters (unused: ``dt`` and the horizon come with
                each :meth:`predict` call).
            settings: the noise model; ``None`` for :class:`KalmanSettings`' defaults.
        """
        settings = KalmanSettings() if settings is None else settings
        self.accel_std = settings.sigma_a
        self.position_std = settings.sigma_p
        self.velocity_std = settings.sigma_v
        self._R = np.diag([self.position_std**2] * 2 + [self.velocity_std**2] * 2).astype(float)
        #: The filter of the current track, or None before the first call / after reset.
        self.filter: KalmanFilter | None = None
        self._dt = math.nan
        self._seen = 0
        self._last: list[float] = []
        self._key: tuple[int, float] = (-1, math.nan)
        self._powers = np.zeros((0, 4))

    def reset(self) -> None:
        """Forget the filter: the next :meth:`predict` starts a new track."""
        self.filter = None
        self._seen = 0
        self._last = []

    def _start(self, state: np.ndarray, dt: float) -> KalmanFilter:
        kf = KalmanFilter(dim_x=4, dim_z=4)
        kf.F = transition(dt)
        kf.H = np.eye(4)
        kf.R = self._R.copy()
        kf.Q = Q_discrete_white_noise(
            dim=2, dt=dt, var=self.accel_std**2, block_size=2, order_by_dim=False
        )
        kf.x = np.array(state, dtype=float).reshape(4, 1)
        kf.P = self._R.copy()
        return kf

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        """Filter the rows not seen yet, then propagate the filter's mean.

        Args:
            history: ``(k, 4)`` observed pedestrian states ``[x, y, vx, vy]``, oldest
                first, last row = now (``k >= 1``). Read only; not kept.
            horizon: number of steps to predict.
            dt: step length [s].

        Returns:
            ``(horizon, 4)`` float64: the predicted states 1..horizon steps ahead, a new
            array.

        Raises:
            ValueError: if ``history`` is not a non-empty ``(k, 4)`` array.
        """
        history = np.asarray(history, dtype=float)
        if history.ndim != 2 or history.shape[1] != 4 or history.shape[0] == 0:
            raise ValueError(f"history of shape {history.shape}: expected (k, 4) with k >= 1")
        k = history.shape[0]
        seen = self._seen
        kf = self.filter
        if kf is None or dt != self._dt or k < seen or history[seen - 1].tolist() != self._last:
            kf = self.filter = self._start(history[0], dt)
            self._dt = dt
            seen = 1
        for i in range(seen, k):
            kf.predict()
            kf.update(history[i])
        self._seen = k
        self._last = history[k - 1].tolist()
        if self._key != (horizon, dt):
            # Rows 4(n-1)..4n-1 hold F^n, so one matrix-vector product gives the horizon.
            # n dt as the constant-velocity predictor computes it, so that the two agree
            # on the first step.
            powers = np.tile(np.eye(4), (horizon, 1, 1))
            powers[:, 0, 2] = powers[:, 1, 3] = np.arange(1, horizon + 1) * dt
            self._powers = powers.reshape(4 * horizon, 4)
            self._key = (horizon, dt)
        return (self._powers @ kf.x).reshape(horizon, 4)  # type: ignore[no-any-return]


@hookimpl
def register_predictors(register: Register) -> None:
    """Register ``kalman``."""
    register(NAME, KalmanPredictor, settings=KalmanSettings)
