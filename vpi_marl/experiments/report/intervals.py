"""95 % intervals for the verdict table: Wilson score for rates, seeded bootstrap for means.

* :func:`wilson`: the Wilson score interval of a rate k / n (Wilson 1927), which stays
  inside [0, 1] and is not degenerate at k = 0 or k = n (0 of 200 gives [0, 1.9 %]).
* :func:`bootstrap_mean`: the percentile bootstrap interval of a mean (Efron and
  Tibshirani 1993, ch. 13): the mean of :data:`RESAMPLES` resamples with replacement,
  its 2.5 % and 97.5 % quantiles.
  A paired difference (the same pedestrian met by two conditions) is the mean of the
  pairs' differences a - b: the pairs are resampled together.
* :func:`bootstrap_difference`: the difference of two independent samples' means, each
  resampled on its own.

Every bootstrap draws from the numpy Generator it is given; the report gives each row
its own (:func:`generator`), seeded with :data:`DEFAULT_SEED` and the row's name, so a
report is reproducible and a row's interval does not depend on the other rows. The
resamples are drawn in blocks of about a million indices, so memory stays small for the
18,000-episode grid.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence

import numpy as np

#: The interval's confidence level.
LEVEL = 0.95
#: The standard normal's (1 + LEVEL) / 2 quantile (scipy.stats.norm.ppf(0.975)).
Z_95 = 1.959963984540054
#: Bootstrap resamples per interval.
RESAMPLES = 2000
#: The seed of the report's generator (:func:`generator`).
DEFAULT_SEED = 0
#: Indices drawn per block of resamples.
_BLOCK = 1 << 20


def generator(seed: int = DEFAULT_SEED, key: str = "") -> np.random.Generator:
    """A random generator for the bootstraps of the row named ``key``, from ``seed``."""
    return np.random.default_rng([seed, zlib.crc32(key.encode())])


def wilson(k: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of the rate ``k / n``, at the level of ``z``.

    Raises:
        ValueError: unless ``0 <= k <= n`` and ``n >= 1`` (integers), and ``z > 0``.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"n = {n!r}: expected an integer >= 1 (the number of trials)")
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or not 0 <= k <= n:
        raise ValueError(f"k = {k!r}: expected an integer from 0 to n = {n}")
    if not z > 0.0:
        raise ValueError(f"z = {z!r}: expected a positive number")
    p = k / n
    shrink = 1.0 + z * z / n
    centre = (p + z * z / (2.0 * n)) / shrink
    half = z / shrink * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n))
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return low, high


def _sample(values: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1 or array.size == 0:
        raise ValueError(f"{name}: expected a non-empty 1-D sequence of numbers, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: expected finite numbers, got NaN or infinity")
    return array


def _resampled_means(array: np.ndarray, rng: np.random.Generator, resamples: int) -> np.ndarray:
    """The means of ``resamples`` resamples of ``array`` with replacement."""
    n = array.size
    means = np.empty(resamples)
    block = max(1, _BLOCK // n)
    for start in range(0, resamples, block):
        stop = min(resamples, start + block)
        index = rng.integers(0, n, size=(stop - start, n), dtype=np.int32)
        means[start:stop] = array[index].mean(axis=1)
    return means


def _percentiles(means: np.ndarray) -> tuple[float, float]:
    tail = 0.5 * (1.0 - LEVEL)
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return float(low), float(high)


def _count(resamples: int) -> int:
    if isinstance(resamples, bool) or not isinstance(resamples, int) or resamples < 1:
        raise ValueError(f"resamples = {resamples!r}: expected an integer >= 1")
    return resamples


def bootstrap_mean(
    values: Sequence[float] | np.ndarray,
    rng: np.random.Generator,
    resamples: int = RESAMPLES,
) -> tuple[float, float]:
    """The percentile bootstrap interval of the mean of ``values``.

    Raises:
        ValueError: for no values, values that are not finite, or ``resamples < 1``.
    """
    array = _sample(values, "values")
    return _percentiles(_resampled_means(array, rng, _count(resamples)))


def bootstrap_difference(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    rng: np.random.Generator,
    resamples: int = RESAMPLES,
) -> tuple[float, float]:
    """The bootstrap interval of mean(a) - mean(b), the samples resampled independently.

    Raises:
        ValueError: for an empty sample or values that are not finite.
    """
    first, second = _sample(a, "a"), _sample(b, "b")
    count = _count(resamples)
    return _percentiles(_resampled_means(first, rng, count) - _resampled_means(second, rng, count))
