"""Vehicle perception: a Kalman-filter pedestrian predictor (``predictor="kalman"``).

A bank of independent filters in numpy (:class:`KalmanBank`), one per episode and
pedestrian, stepped at once: the per-episode predictor is a bank of one, its batched form
(:meth:`KalmanPredictor.batched`) one of B x n_ped, with the same code. filterpy gives
``Q`` and is the reference the bank is tested against (to 1e-9). Registered through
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
``dt``), i.e. the constant-velocity predictor's equation
(:func:`~vpi_marl.layers.constant_velocity.extrapolate`) applied to ``m``.

Each step is filterpy's: predict ``m = F m``, ``P = F P F' + Q``; update with the
measured state ``z``: ``K = P (P + R)^-1`` (the explicit inverse),
``m = m + K (z - m)``, ``P = (I - K) P (I - K)' + K R K'`` (Joseph form).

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
The predictor remembers, per episode, how many rows of the history it has filtered (and
the last of them). A call whose history continues that one (the same last-seen row, the
same ``dt``, at least as long) filters only the new rows: one predict/update per
simulation step, all episodes' at once.
Anything else (a shorter history, a different ``dt``, a different row where the last
seen one was, e.g. a new episode without :meth:`KalmanPredictor.reset`) re-initialises
the filter and filters the whole history, so a call's result depends only on its
history and ``dt``, however the predictor was called before.

In crowds
---------
The crowd engine runs a bank of one filter per vehicle and pedestrian
(:meth:`KalmanPredictor.filters`, ``crowd_crossing_v0.parallel_env(predictor="kalman")``),
each started at the vehicle's first sight of the pedestrian and stepped once per step
(:mod:`vpi_marl.crowd.vehicles`); the bank gives every filter the bits of a lone one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from filterpy.common import Q_discrete_white_noise

from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.layers.constant_velocity import (
    check_batch,
    check_history,
    extrapolate,
    latest,
    steps_ahead,
)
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


class KalmanBank:
    """Independent filters of the module's model, one per index of ``shape``.

    ``P`` and the gain ``K`` do not depend on the measurements: from ``P = R`` at the
    start, every filter's ``P`` after n steps is the same, so a step works ``P`` and
    ``K`` out once for each age among its filters and hands them to every filter of
    that age (the same bits as each working them out itself).

    Attributes:
        mean: ``(*shape, 4)`` the filters' means ``m``.
        cov: ``(*shape, 4, 4)`` their covariances ``P``.
        age: ``(*shape)`` their steps since they started.
    """

    def __init__(self, shape: tuple[int, ...], settings: KalmanSettings) -> None:
        self.accel_std = settings.sigma_a
        self.r = np.diag([settings.sigma_p**2] * 2 + [settings.sigma_v**2] * 2)
        self.mean = np.zeros((*shape, 4))
        self.cov = np.broadcast_to(self.r, (*shape, 4, 4)).copy()
        self.age = np.zeros(shape, dtype=np.int64)
        self.dt = math.nan
        self.f = self.q = np.full((4, 4), math.nan)
        self._eye = np.eye(4)
        self._index = np.arange(self.age.size).reshape(shape)

    def set_dt(self, dt: float) -> None:
        """Use the step ``dt``: ``F`` and filterpy's white-noise ``Q``.

        For the filters started from now on: those of one age must share their ``P``.
        """
        self.dt = dt
        self.f = transition(dt)
        self.q = Q_discrete_white_noise(
            dim=2, dt=dt, var=self.accel_std**2, block_size=2, order_by_dim=False
        )

    def start(self, rows: Any, state: np.ndarray) -> None:
        """Start the filters ``rows`` (an index of the leading axes) at ``state``, ``P = R``."""
        self.mean[rows] = state
        self.cov[rows] = self.r
        self.age[rows] = 0

    def step(self, rows: Any, z: np.ndarray) -> None:
        """One predict and update of the filters ``rows`` with their measured states ``z``.

        ``F m`` is the constant-velocity equation one step ahead, elementwise
        (:func:`~vpi_marl.layers.constant_velocity.extrapolate`): the same bits for a bank
        of one and for any rows of a bank of many (a matrix product of many rows may
        round ``x + dt v`` differently from one of a single row).
        """
        mean = extrapolate(self.mean[rows], steps_ahead(1, self.dt))[..., 0, :]
        age = self.age[rows]
        if age.ndim == 0:  # one filter
            gain, cov = self._covariance_step(self.cov[rows])
        else:  # P and K once per age (see the class)
            ages = age.reshape(-1)
            one = np.empty(int(ages.max(initial=0)) + 1, dtype=np.int64)
            one[ages] = self._index[rows].reshape(-1)  # a filter of each age
            present = np.flatnonzero(np.bincount(ages))
            gains, covs = self._covariance_step(self.cov.reshape(-1, 4, 4)[one[present]])
            position = np.empty_like(one)
            position[present] = np.arange(present.size)
            shape = (*age.shape, 4, 4)
            gain = gains[position[ages]].reshape(shape)
            cov = covs[position[ages]].reshape(shape)
        mean += (gain @ (z - mean)[..., None])[..., 0]
        self.cov[rows] = cov
        self.mean[rows] = mean
        self.age[rows] += 1

    def _covariance_step(self, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(K, P)`` of one step from the covariances ``cov`` (``(..., 4, 4)``).

        Predict ``P = F P F' + Q``; gain ``K = P (P + R)^-1``; update (Joseph form)
        ``P = (I - K) P (I - K)' + K R K'``.
        """
        f, r = self.f, self.r
        cov = f @ cov @ f.T + self.q
        gain = cov @ np.linalg.inv(cov + r)
        keep = self._eye - gain
        updated = keep @ cov @ keep.swapaxes(-1, -2) + gain @ r @ gain.swapaxes(-1, -2)
        return gain, updated


class BatchedKalmanPredictor:
    """:class:`KalmanPredictor` for ``num_envs`` episodes of ``n_ped`` pedestrians.

    A ``BatchedPredictor``: one :class:`KalmanBank` of ``(num_envs, n_ped)`` filters and,
    per episode, the number of history rows filtered (:attr:`seen`) and the last of them.
    """

    def __init__(self, settings: KalmanSettings, num_envs: int, n_ped: int = 1) -> None:
        """Filters of ``settings`` for ``num_envs`` episodes of ``n_ped`` pedestrians (>= 1)."""
        check_batch(num_envs, n_ped)
        self.num_envs, self.n_ped = num_envs, n_ped
        self.bank = KalmanBank((num_envs, n_ped), settings)
        self.seen = np.zeros(num_envs, dtype=np.int64)
        self._last = np.zeros((num_envs, n_ped, 4))
        self._rows = np.arange(num_envs)

    def reset(self, rows: np.ndarray) -> None:
        """Forget the tracks of episodes ``rows``: their next call starts new filters."""
        self.seen[rows] = 0

    def predict(
        self, history: np.ndarray, length: np.ndarray, horizon: int, dt: float
    ) -> np.ndarray:
        """Filter each episode's rows not seen yet, then propagate the means: ``F^n m``.

        An episode whose history does not continue the one seen (see the module) starts
        again from its first row; one not observed yet (``length`` 0) gets its history's
        first row extrapolated (finite, and discarded by the engine).

        Returns:
            ``(B, n_ped, horizon, 4)`` float64, a new array.

        Raises:
            ValueError: for a history or lengths of the wrong shape (the message names
                which and what is expected).
        """
        history, length = check_history(history, length, self.num_envs, self.n_ped)
        bank, seen = self.bank, self.seen
        if dt != bank.dt:
            bank.set_dt(dt)
            seen[:] = 0
        seen_row = history[self._rows, :, np.maximum(seen - 1, 0)]
        moved = (seen_row != self._last).any(axis=(1, 2))
        fresh = np.flatnonzero((seen == 0) | (length < seen) | moved)
        if fresh.size:
            bank.start(fresh, history[fresh, :, 0])
            seen[fresh] = np.minimum(length[fresh], 1)
        while (rows := np.flatnonzero(seen < length)).size:
            bank.step(rows, history[rows, :, seen[rows]])
            seen[rows] += 1
        self._last = latest(history, length)
        return extrapolate(bank.mean, steps_ahead(horizon, dt))


class KalmanPredictor:
    """A nearly-constant-velocity Kalman filter on ``[x, y, vx, vy]``; see the module.

    Attributes:
        accel_std: white-noise acceleration standard deviation sigma_a [m/s^2].
        position_std: measurement noise of x and y, sigma_p [m].
        velocity_std: measurement noise of vx and vy, sigma_v [m/s].
        bank: the track's filter, a :class:`KalmanBank` of one (shape ``()``).
        seen: the number of history rows filtered (0: none, a new track).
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
        self.settings = KalmanSettings() if settings is None else settings
        self.accel_std = self.settings.sigma_a
        self.position_std = self.settings.sigma_p
        self.velocity_std = self.settings.sigma_v
        self.bank = KalmanBank((), self.settings)
        self.seen = 0
        self._last: list[float] = []

    def reset(self) -> None:
        """Forget the filter: the next :meth:`predict` starts a new track."""
        self.seen = 0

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
        bank, seen = self.bank, self.seen
        if dt != bank.dt:
            bank.set_dt(dt)
            seen = 0
        # The batched form's bookkeeping on one episode, with floats (faster at B = 1).
        if seen == 0 or k < seen or history[seen - 1].tolist() != self._last:
            bank.start(..., history[0])
            seen = 1
        for i in range(seen, k):
            bank.step(..., history[i])
        self.seen = k
        self._last = history[k - 1].tolist()
        return extrapolate(bank.mean, steps_ahead(horizon, dt))

    def batched(self, num_envs: int, n_ped: int = 1) -> BatchedKalmanPredictor:
        """The batched form, same settings, for ``num_envs`` episodes of ``n_ped`` pedestrians."""
        return BatchedKalmanPredictor(self.settings, num_envs, n_ped)

    def filters(self, shape: tuple[int, ...]) -> KalmanBank:
        """Its crowd form: a bank of filters of its settings, one per index of ``shape``.

        The crowd engine keeps one per vehicle and pedestrian, ``(B, n_veh, n_ped)``,
        starts each at the pedestrian's first observed state and steps it with each
        further one (:class:`vpi_marl.crowd.vehicles.Watcher`); the prediction is the
        mean extrapolated, as :meth:`predict`'s.
        """
        return KalmanBank(shape, self.settings)


@hookimpl
def register_predictors(register: Register) -> None:
    """Register ``kalman``."""
    register(NAME, KalmanPredictor, settings=KalmanSettings)
