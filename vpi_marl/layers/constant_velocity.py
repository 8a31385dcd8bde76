"""Vehicle perception: the paper's linear predictor (Sec. IV-A).

Only the last observed state is used; it is propagated at the last observed velocity.
One equation, :func:`extrapolate`, serves the per-episode predictor and its batched form
(:meth:`ConstantVelocityPredictor.batched`), so the two agree bit for bit.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.params import Params


@functools.lru_cache(maxsize=16)
def times_ahead(horizon: int, dt: float) -> np.ndarray:
    """The read-only ``(horizon,)`` times ``n dt`` [s], n = 1..horizon."""
    times = np.arange(1, horizon + 1) * dt
    times.setflags(write=False)
    return times


@functools.lru_cache(maxsize=16)
def steps_ahead(horizon: int, dt: float) -> np.ndarray:
    """The read-only ``(horizon, 4)`` factors ``[n dt, n dt, 0, 0]``, n = 1..horizon."""
    factors = np.zeros((horizon, 4))
    factors[:, :2] = times_ahead(horizon, dt)[:, None]
    factors.setflags(write=False)
    return factors


def ahead(now: Any, velocity: Any, times: Any) -> Any:
    """``now + n dt v``: a position ``n dt = times`` ahead at velocity ``v`` (one equation).

    Floats or arrays that broadcast; on ``[x, y, vx, vy]`` states with ``velocity``
    ``[vx, vy, vx, vy]`` and ``times`` ``[n dt, n dt, 0, 0]`` it moves the positions and
    keeps the velocities (``0 v + v``: the same bits for finite v).
    """
    return times * velocity + now


def extrapolate(now: np.ndarray, factors: np.ndarray) -> np.ndarray:
    """x(k+n) = x(k) + n dt v(k), v(k+n) = v(k): ``(..., 4)`` states to ``(..., horizon, 4)``.

    ``factors`` is :func:`steps_ahead`. Elementwise only (:func:`ahead`), hence
    bit-identical on every machine and for every leading shape. One state is computed
    as a ``(horizon, 4)`` array (two numpy calls); a batch component by component over
    all its states at once (long inner loops), returned as a view of that
    ``(4, horizon, states)`` array in the ``(..., horizon, 4)`` layout.
    """
    if now.ndim == 1:
        out: np.ndarray = ahead(now, now[_VELOCITY_TWICE], factors)
        return out
    times = factors[:, :1]
    states = now.reshape(-1, 4).T  # (4, states)
    components = np.empty((4, len(factors), states.shape[1]))
    for position, velocity in ((0, 2), (1, 3)):
        components[position] = ahead(states[position], states[velocity], times)
        components[velocity] = states[velocity]  # 0 v + v to the bit, v finite
    view: np.ndarray = components.transpose(2, 1, 0).reshape((*now.shape[:-1], len(factors), 4))
    return view


_VELOCITY_TWICE = np.array([2, 3, 2, 3])


def check_batch(num_envs: int, n_ped: int) -> None:
    """Raise ValueError, naming the parameter, unless both are integers >= 1."""
    for name, value in (("num_envs", num_envs), ("n_ped", n_ped)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} = {value!r}: expected an integer >= 1")


def check_history(
    history: np.ndarray, length: np.ndarray, num_envs: int, n_ped: int
) -> tuple[np.ndarray, np.ndarray]:
    """``history``, ``length`` as float and int arrays, checked for a batched predictor.

    Raises:
        ValueError: unless ``history`` is ``(num_envs, n_ped, T, 4)`` with ``T >= 1`` and
            ``length`` is ``(num_envs,)`` integers in ``[0, T]``.
    """
    history = np.asarray(history, dtype=float)
    shape = history.shape
    if len(shape) != 4 or shape[:2] != (num_envs, n_ped) or shape[3] != 4 or shape[2] == 0:
        raise ValueError(
            f"history of shape {shape}: expected (num_envs, n_ped, T, 4) = "
            f"({num_envs}, {n_ped}, T, 4) with T >= 1"
        )
    length = np.asarray(length)
    if length.shape != (num_envs,) or length.dtype.kind not in "iu":
        raise ValueError(
            f"length of shape {length.shape} and dtype {length.dtype}: expected "
            f"({num_envs},) integers"
        )
    bad = np.flatnonzero((length < 0) | (length > shape[2]))
    if bad.size:
        raise ValueError(
            f"length[{bad[0]}] = {length[bad[0]]}: expected 0 <= length <= {shape[2]} "
            "(the history's T)"
        )
    return history, length


def latest(history: np.ndarray, length: np.ndarray) -> np.ndarray:
    """``(B, n_ped, 4)``: each episode's last observed state (its first row if none yet)."""
    now: np.ndarray = history[np.arange(len(length)), :, np.maximum(length - 1, 0)]
    return now


class ConstantVelocityPredictor:
    """x(k+n) = x(k) + n dt v(k), v(k+n) = v(k) for n = 1..horizon."""

    def __init__(self, params: Params | None = None) -> None:
        """Stateless; ``params`` is unused (``dt`` and the horizon come with each call)."""

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        """The ``(horizon, 4)`` states 1..horizon steps ahead of ``history[-1]``."""
        return extrapolate(history[-1], steps_ahead(horizon, dt))

    def batched(self, num_envs: int, n_ped: int = 1) -> BatchedConstantVelocityPredictor:
        """The batched form for ``num_envs`` episodes of ``n_ped`` pedestrians."""
        return BatchedConstantVelocityPredictor(num_envs, n_ped)


class BatchedConstantVelocityPredictor:
    """:class:`ConstantVelocityPredictor` for B episodes (a ``BatchedPredictor``)."""

    def __init__(self, num_envs: int, n_ped: int = 1) -> None:
        """Predict for ``num_envs`` episodes of ``n_ped`` pedestrians (integers >= 1)."""
        check_batch(num_envs, n_ped)
        self.num_envs, self.n_ped = num_envs, n_ped

    def reset(self, rows: np.ndarray) -> None:
        """Stateless: nothing to forget."""

    def predict(
        self, history: np.ndarray, length: np.ndarray, horizon: int, dt: float
    ) -> np.ndarray:
        """``(B, n_ped, horizon, 4)``: each episode's last observed state extrapolated.

        An episode not observed yet (``length`` 0) gets its history's first row
        extrapolated (finite, and discarded by the engine).

        Raises:
            ValueError: for a history or lengths of the wrong shape (:func:`check_history`).
        """
        history, length = check_history(history, length, self.num_envs, self.n_ped)
        return extrapolate(latest(history, length), steps_ahead(horizon, dt))


@hookimpl
def register_predictors(register: Register) -> None:
    """Register ``constant_velocity``."""
    register("constant_velocity", ConstantVelocityPredictor)
