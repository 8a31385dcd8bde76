"""The verdict table's vocabulary: estimates with 95 % intervals, judged against a claim.

An :class:`Estimate` is one statistic (a rate, a mean, a paired difference, or one
deterministic episode's value) with its interval and its own verdict against the side
of the claim (:class:`Side`): **holds** when the interval lies on the claim's side,
**does not hold** when it lies on the other side (or the data clearly contradicts the
claim: a collision where the paper says none), **cannot tell** when it straddles the
boundary or rests on fewer than :data:`MIN_SAMPLE` episodes. A :class:`Check` is one row
of the table, a claim on one scope (a d_front,0, all of them, or the example episode):
it holds when every estimate holds, does not hold when any does not, else cannot tell,
and says why.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vpi_marl.experiments.report.common import fmt
from vpi_marl.experiments.report.intervals import (
    bootstrap_difference,
    bootstrap_mean,
    wilson,
)

HOLDS = "holds"
DOES_NOT_HOLD = "does not hold"
CANNOT_TELL = "cannot tell"
#: The verdicts, in the order the report counts them.
VERDICTS: tuple[str, ...] = (HOLDS, DOES_NOT_HOLD, CANNOT_TELL)
#: Fewest values a bootstrap interval is computed from; fewer: cannot tell.
MIN_SAMPLE = 10


@dataclass(frozen=True)
class Side:
    """The claim's side: the statistic is above ``low`` and below ``high`` (either optional)."""

    low: float | None = None
    high: float | None = None

    def text(self, unit: str = "", digits: int = 2) -> str:
        """``> 0``, ``< 0.5`` or ``in (-0.2, 0.2) m``."""
        u = f" {unit}" if unit else ""
        if self.high is None:
            return f"> {self.low:g}{u}"
        if self.low is None:
            return f"< {self.high:g}{u}"
        return f"in ({fmt(self.low, digits)}, {fmt(self.high, digits)}){u}"

    def judge(self, low: float, high: float, unit: str = "", digits: int = 2) -> tuple[str, str]:
        """The verdict of the interval [low, high] and why (its boundaries are the other side)."""
        inside = (self.low is None or low > self.low) and (self.high is None or high < self.high)
        outside = (self.low is not None and high <= self.low) or (
            self.high is not None and low >= self.high
        )
        claim = self.text(unit, digits)
        if inside:
            return HOLDS, f"interval {claim}"
        if outside:
            return DOES_NOT_HOLD, f"interval not {claim}"
        return CANNOT_TELL, f"interval straddles the claim's boundary ({claim})"


@dataclass(frozen=True)
class Estimate:
    """One statistic with its 95 % interval, judged against the claim."""

    label: str  #: what it is, e.g. ``VKC - OAC`` or ``21.5 m, 2 m/s``
    value: float | None  #: the statistic; None without data
    interval: tuple[float, float] | None  #: None for one deterministic episode or no data
    n: int  #: episodes (or pedestrians, for paired statistics) behind it
    verdict: str  #: one of :data:`VERDICTS`
    why: str  #: the reason for the verdict
    unit: str = ""  #: the statistic's unit
    digits: int = 2  #: decimals shown
    count: int | None = None  #: for a rate: the episodes that count (k of n)

    def text(self) -> str:
        """``VKC - OAC 0.031 [0.025, 0.037] (n = 1000)``; ``OAC 0.0% [0.0%, 0.4%] (0 of 1000)``."""
        if self.value is None:
            return f"{self.label}: no data"
        if self.count is not None:
            shown = f"{self.label} {_pct(self.value)}"
            if self.interval is not None:
                shown += f" [{_pct(self.interval[0])}, {_pct(self.interval[1])}]"
            return f"{shown} ({self.count} of {self.n})"
        unit = f" {self.unit}" if self.unit else ""
        shown = f"{self.label} {fmt(self.value, self.digits)}{unit}"
        if self.interval is not None:
            low, high = (fmt(v, self.digits) for v in self.interval)
            shown += f" [{low}, {high}]"
        elif self.n == 1:
            return f"{shown} (one episode)"
        return f"{shown} (n = {self.n})"


def _pct(value: float) -> str:
    return f"{100.0 * value:.1f}%"


@dataclass(frozen=True)
class Check:
    """One row of the verdict table: a claim checked on one scope."""

    claim: str  #: the claim's name (:data:`vpi_marl.experiments.report.findings.CLAIMS`)
    scope: str  #: ``"21.5"`` (a d_front,0 [m]), ``"all"`` or ``"example"``
    estimates: tuple[Estimate, ...]  #: the statistics behind the verdict
    verdict: str  #: one of :data:`VERDICTS`
    reason: str  #: why, in words


def combine(claim: str, scope: str, estimates: Sequence[Estimate]) -> Check:
    """The row of ``estimates``: holds if all hold, does not hold if any does not.

    Without estimates it cannot tell.
    """
    estimates = tuple(estimates)
    if not estimates:
        return undecided(claim, scope, "no estimates")
    failing = [e for e in estimates if e.verdict == DOES_NOT_HOLD]
    unsure = [e for e in estimates if e.verdict == CANNOT_TELL]
    if failing:
        verdict, which = DOES_NOT_HOLD, failing
    elif unsure:
        verdict, which = CANNOT_TELL, unsure
    else:
        verdict, which = HOLDS, list(estimates)
    if verdict == HOLDS and len(estimates) > 1:
        many = "both" if len(estimates) == 2 else f"all {len(estimates)}"
        reason = f"{many} estimates on the claim's side"
    else:
        reason = "; ".join(f"{e.label}: {e.why}" for e in which)
    return Check(claim, scope, estimates, verdict, reason)


def undecided(claim: str, scope: str, reason: str) -> Check:
    """A row that cannot tell, for ``reason`` (a controller missing, say)."""
    return Check(claim, scope, (), CANNOT_TELL, reason)


def _too_few(
    label: str, n: int, what: str, unit: str, digits: int, value: float | None
) -> Estimate:
    why = f"only {n} {what} (needs {MIN_SAMPLE})"
    return Estimate(label, value, None, n, CANNOT_TELL, why, unit, digits)


def mean_estimate(
    label: str,
    values: np.ndarray,
    rng: np.random.Generator,
    side: Side,
    *,
    unit: str = "",
    digits: int = 2,
    what: str = "pedestrians",
) -> Estimate:
    """The mean of ``values`` (a paired difference's per-pair values, say), bootstrapped."""
    n = int(values.size)
    if n < MIN_SAMPLE:
        return _too_few(label, n, what, unit, digits, float(values.mean()) if n else None)
    low, high = bootstrap_mean(values, rng)
    verdict, why = side.judge(low, high, unit, digits)
    return Estimate(label, float(values.mean()), (low, high), n, verdict, why, unit, digits)


def difference_estimate(
    label: str,
    a: np.ndarray,
    b: np.ndarray,
    rng: np.random.Generator,
    side: Side,
    *,
    unit: str = "",
    digits: int = 2,
) -> Estimate:
    """mean(a) - mean(b) of two independent samples, bootstrapped; n is the smaller sample."""
    n = int(min(a.size, b.size))
    if n < MIN_SAMPLE:
        value = float(a.mean() - b.mean()) if n else None
        return _too_few(label, n, "episodes in the smaller sample", unit, digits, value)
    low, high = bootstrap_difference(a, b, rng)
    verdict, why = side.judge(low, high, unit, digits)
    return Estimate(label, float(a.mean() - b.mean()), (low, high), n, verdict, why, unit, digits)


def rate_estimate(label: str, k: int, n: int, side: Side) -> Estimate:
    """The rate ``k / n`` with its Wilson interval, judged against ``side``."""
    if n == 0:
        return Estimate(label, None, None, 0, CANNOT_TELL, "no episodes", count=0)
    low, high = wilson(k, n)
    verdict, why = side.judge(100.0 * low, 100.0 * high, "%", 1)
    return Estimate(label, k / n, (low, high), n, verdict, why, count=k)


def count_estimate(label: str, k: int, n: int, *, some: bool) -> Estimate:
    """A rate that the claim says is above zero (``some``) or zero; the Wilson interval shown.

    One event contradicts "never" and proves "in some cases", so those verdicts are the
    count's. No event says something only over at least :data:`MIN_SAMPLE` episodes:
    fewer cannot tell (as without episodes).
    """
    if n == 0:
        return Estimate(label, None, None, 0, CANNOT_TELL, "no episodes", count=0)
    interval = wilson(k, n)
    if k > 0:
        verdict = HOLDS if some else DOES_NOT_HOLD
        why = f"{k} collision{'s' if k > 1 else ''}"
    elif n < MIN_SAMPLE:
        verdict, why = CANNOT_TELL, f"no collision in only {n} episodes (needs {MIN_SAMPLE})"
    elif some:
        verdict, why = DOES_NOT_HOLD, f"no collision in {n} episodes"
    else:
        verdict, why = HOLDS, f"no collision (at most {_pct(interval[1])} at 95 %)"
    return Estimate(label, k / n, interval, n, verdict, why, count=k)


def value_estimate(label: str, value: float | None, ok: bool, why: str, unit: str) -> Estimate:
    """One deterministic episode's value: no interval; holds if ``ok``, else does not."""
    return Estimate(label, value, None, 1, HOLDS if ok else DOES_NOT_HOLD, why, unit)
