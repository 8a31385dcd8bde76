"""The model's view of a track: a fixed window on its own time grid, and its features.

The network works on a fixed grid of :data:`MODEL_DT` = 0.1 s (the simulator's step):
it reads the last :data:`HISTORY` states (now included) and predicts :data:`HORIZON`
states ahead. A caller's history at another ``dt`` is linearly interpolated onto that
grid. Training builds its inputs with the same functions, so the start of an episode
(fewer states than the window) looks the same to the model in training and in use.
"""

from __future__ import annotations

import math

import numpy as np

#: The model's time step [s].
MODEL_DT = 0.1
#: States in the model's input window, now included (0.9 s of track).
HISTORY = 10
#: States the model predicts, 1..HORIZON steps of MODEL_DT ahead (3.0 s).
HORIZON = 30
#: Length of a feature vector: the window's velocities and the current position.
N_FEATURES = 2 * HISTORY + 2
#: Length of a model output: a residual [x, y, vx, vy] for each predicted step.
N_OUTPUTS = 4 * HORIZON

# Row j of the window lies (HISTORY - 1 - j) model steps before now.
_LAGS = np.arange(HISTORY - 1, -1, -1, dtype=float)


def recent_rows(history: object, dt: float) -> np.ndarray:
    """The rows of ``history`` that the window reads, after checking it and ``dt``.

    Those are the rows of the last ``(HISTORY - 1) * MODEL_DT`` seconds (fewer at the
    start of an episode), and of them only the ones after the last row that is not
    finite: a lost observation ends the usable track, as if it had started after it.

    Raises:
        ValueError: unless ``history`` is a non-empty ``(k, 4)`` array of numbers whose
            last row (now) is finite, and ``dt`` a finite number > 0.
    """
    if isinstance(dt, bool) or not isinstance(dt, int | float) or not math.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt = {dt!r}: expected a finite number > 0 [s]")
    array = np.asarray(history, dtype=float)
    if array.ndim != 2 or array.shape[1] != 4 or array.shape[0] == 0:
        raise ValueError(
            f"history of shape {array.shape}: expected (k, 4) states [x, y, vx, vy] with k >= 1"
        )
    reach = HISTORY if dt == MODEL_DT else math.ceil((HISTORY - 1) * MODEL_DT / dt - 1e-9) + 1
    tail = array[-reach:]
    # One reduction: the sum is finite unless a value is NaN or infinite (or absurdly
    # large, > 1e300 m, which is as wrong here).
    if math.isfinite(np.add.reduce(tail, None)):
        return tail
    finite = np.isfinite(tail).all(axis=1)
    if not finite[-1]:
        raise ValueError(f"history[-1] = {array[-1].tolist()}: the current state must be finite")
    return tail[np.flatnonzero(~finite)[-1] + 1 :]


def window(history: np.ndarray, dt: float) -> np.ndarray:
    """The ``(HISTORY, 4)`` states on the model grid ending now, oldest first.

    ``history`` is a checked ``(k, 4)`` array spaced ``dt`` apart (last row = now) whose
    rows are finite (see :func:`recent_rows`). Before its first row, the track is
    extended backwards at that row's velocity (a pedestrian who was walking as first
    observed), as the simulator's pedestrians start already walking at their desired
    speed.
    """
    k = history.shape[0]
    if dt == MODEL_DT:
        if k >= HISTORY:
            return history[k - HISTORY :].copy()
        out = np.empty((HISTORY, 4))
        out[HISTORY - k :] = history
        _extend_backwards(out, history[0], HISTORY - k, MODEL_DT)
        return out
    # Times of the rows and of the window, in seconds before now (negative).
    rows_t = (np.arange(k, dtype=float) - (k - 1)) * dt
    window_t = -_LAGS * MODEL_DT
    inside = window_t >= rows_t[0] - 1e-12 * dt
    out = np.empty((HISTORY, 4))
    for column in range(4):
        out[inside, column] = np.interp(window_t[inside], rows_t, history[:, column])
    n_before = HISTORY - int(inside.sum())
    if n_before:
        first = history[0].copy()
        # The window's newest row before the track starts lies (rows_t[0] - window_t)
        # seconds before the first observed state.
        gap = rows_t[0] - window_t[n_before - 1]
        first[0:2] -= gap * history[0, 2:4]
        out[n_before - 1] = first
        _extend_backwards(out, first, n_before - 1, MODEL_DT)
    return out


def _extend_backwards(out: np.ndarray, first: np.ndarray, n: int, dt: float) -> None:
    """Fill ``out[:n]`` with ``first`` moved back 1..n steps of ``dt`` at its velocity."""
    if n == 0:
        return
    back = (np.arange(n, 0, -1, dtype=float) * dt)[:, np.newaxis]
    out[:n, 0:2] = first[0:2] - back * first[2:4]
    out[:n, 2:4] = first[2:4]


def features(windows: np.ndarray) -> np.ndarray:
    """``(..., N_FEATURES)`` inputs of ``(..., HISTORY, 4)`` windows.

    The velocities of the whole window (how the pedestrian has been speeding up or
    slowing down) and the current position: where the pedestrian is relative to the
    kerb and the destination is what the constant-velocity model cannot know.
    """
    if windows.ndim == 2:  # the per-step path: one window
        return np.concatenate((windows[:, 2:4].ravel(), windows[-1, 0:2]))
    lead = windows.shape[:-2]
    out = np.empty((*lead, N_FEATURES))
    out[..., : 2 * HISTORY] = windows[..., 2:4].reshape(*lead, 2 * HISTORY)
    out[..., 2 * HISTORY :] = windows[..., -1, 0:2]
    return out


def constant_velocity(now: np.ndarray) -> np.ndarray:
    """``(..., HORIZON, 4)``: ``now`` (``(..., 4)``) propagated 1..HORIZON model steps."""
    if now.ndim == 1:  # the per-step path: plain indexing is the cheaper
        out = _CV_SCALE * now[_VELOCITY_TWICE]
        out += now
    else:
        out = _CV_SCALE * now[..., np.newaxis, _VELOCITY_TWICE]
        out += now[..., np.newaxis, :]
    return out  # type: ignore[no-any-return]


# Row n: [n dt, n dt, 0, 0], so that now + scale * [vx, vy, vx, vy] is the prediction.
_CV_SCALE = np.zeros((HORIZON, 4))
_CV_SCALE[:, 0] = _CV_SCALE[:, 1] = np.arange(1, HORIZON + 1) * MODEL_DT
_VELOCITY_TWICE = np.array([2, 3, 2, 3])
