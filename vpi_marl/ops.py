"""Elementwise operations on floats or numpy arrays: one equation for both engines.

The models' equations are written once, with these and plain arithmetic, and run on
the floats of one episode (:mod:`vpi_marl.simulation`) and on the arrays of many
(:mod:`vpi_marl.batched`). On floats each takes the cheap Python path; on arrays,
numpy's. Both give the same bits: :func:`exp` is numpy's on floats too (the standard
library's differs from it in the last bit for a few per cent of arguments), and
distances are ``sqrt(dx^2 + dy^2)`` (:func:`norm`), correctly rounded by both.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def select(condition: Any, if_true: Any, if_false: Any) -> Any:
    """``if_true`` where ``condition`` holds, else ``if_false`` (``np.where`` on arrays).

    Both operands are evaluated: guard divisions with a ``select`` of the divisor.
    """
    if condition is True:
        return if_true
    if condition is False:
        return if_false
    if isinstance(condition, np.bool_):
        return if_true if condition else if_false
    return np.where(condition, if_true, if_false)


def any_true(condition: Any) -> bool:
    """Whether ``condition`` holds (a bool) or holds anywhere (an array).

    On arrays ``count_nonzero``, a third of ``any()``'s cost (which goes through Python).
    """
    if type(condition) is bool:
        return condition
    return bool(np.count_nonzero(condition))


def minimum(a: Any, b: Any) -> Any:
    """The smaller of ``a`` and ``b``, elementwise (NaN if either is, as numpy)."""
    if type(a) is float and type(b) is float:
        return a if a <= b or a != a else b
    return np.minimum(a, b)


def maximum(a: Any, b: Any) -> Any:
    """The larger of ``a`` and ``b``, elementwise (NaN if either is, as numpy)."""
    if type(a) is float and type(b) is float:
        return a if a >= b or a != a else b
    return np.maximum(a, b)


def clip(x: Any, low: Any, high: Any) -> Any:
    """``x`` within ``[low, high]``: ``min(max(x, low), high)`` (NaN stays NaN)."""
    if type(x) is float and type(low) is float and type(high) is float:
        x = x if x >= low or x != x else low
        return x if x <= high or x != x else high
    return np.minimum(np.maximum(x, low), high)


def sqrt(x: Any) -> Any:
    """The square root (IEEE: the same bits on floats and arrays)."""
    if type(x) is float:
        return math.sqrt(x)
    return np.sqrt(x)


def norm(x: Any, y: Any) -> Any:
    """``sqrt(x^2 + y^2)``, the length of ``(x, y)``."""
    return sqrt(x * x + y * y)


def exp(x: Any) -> Any:
    """``e^x``, numpy's on floats and arrays alike."""
    if type(x) is float:
        return float(np.exp(x))
    return np.exp(x)


def argmin_last(values: np.ndarray) -> np.ndarray:
    """``values.argmin(axis=-1)`` one slice at a time; no NaN.

    numpy reduces a short last axis (a crowd's few vehicles) one output at a time, several
    times slower than a few whole-array passes, one per slice (docs/performance.md).
    """
    best = values[..., 0].copy()
    index = np.zeros(best.shape, dtype=np.int64)
    for j in range(1, values.shape[-1]):
        better = values[..., j] < best
        np.copyto(best, values[..., j], where=better)
        index[better] = j
    return index


def take_rows(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``values[r, index[r, ...]]``: the entries ``index`` picks in each row r of ``values``.

    ``values`` is ``(rows, n, ...)``, ``index`` ``(rows, ...)``; for a 2-D ``values`` this
    is ``np.take_along_axis(values, index, 1)``, by one flat index (take_along_axis builds
    an index array per axis on every call).
    """
    rows, n = values.shape[:2]
    offsets = np.arange(0, rows * n, n).reshape(rows, *([1] * (index.ndim - 1)))
    picked: np.ndarray = values.reshape(rows * n, *values.shape[2:])[offsets + index]
    return picked
