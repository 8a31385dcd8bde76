"""The verdict vocabulary: an interval against the claim's side, and a row's verdict."""

import numpy as np
import pytest

from vpi_marl.experiments.report.intervals import generator
from vpi_marl.experiments.report.verdicts import (
    CANNOT_TELL,
    DOES_NOT_HOLD,
    HOLDS,
    MIN_SAMPLE,
    Side,
    combine,
    count_estimate,
    difference_estimate,
    mean_estimate,
    rate_estimate,
    undecided,
    value_estimate,
)


@pytest.mark.parametrize(
    ("side", "interval", "verdict"),
    [
        (Side(0.0), (0.1, 0.3), HOLDS),
        (Side(0.0), (-0.1, 0.3), CANNOT_TELL),
        (Side(0.0), (-0.3, -0.1), DOES_NOT_HOLD),
        (Side(0.0), (0.0, 0.0), DOES_NOT_HOLD),  # no difference at all is not "higher"
        (Side(0.0), (0.0, 0.2), CANNOT_TELL),
        (Side(high=0.5), (0.2, 0.4), HOLDS),
        (Side(high=0.5), (0.5, 0.7), DOES_NOT_HOLD),
        (Side(-0.2, 0.2), (-0.1, 0.15), HOLDS),
        (Side(-0.2, 0.2), (0.1, 0.3), CANNOT_TELL),
        (Side(-0.2, 0.2), (0.25, 0.3), DOES_NOT_HOLD),
        (Side(-0.2, 0.2), (-0.5, -0.2), DOES_NOT_HOLD),
    ],
)
def test_an_interval_holds_on_the_claims_side_and_fails_on_the_other(side, interval, verdict):
    assert side.judge(*interval)[0] == verdict


def test_the_reasons_name_the_claims_side():
    assert Side(0.0).judge(0.1, 0.2, "m") == (HOLDS, "interval > 0 m")
    assert Side(0.0).judge(-0.2, -0.1) == (DOES_NOT_HOLD, "interval not > 0")
    assert Side(-0.2, 0.2).judge(-0.3, 0.1, "m")[1] == (
        "interval straddles the claim's boundary (in (-0.20, 0.20) m)"
    )


def test_a_mean_needs_enough_values():
    rng = generator()
    few = mean_estimate("OAC - MPC", np.full(MIN_SAMPLE - 1, 2.0), rng, Side(0.0), unit="m")
    assert few.verdict == CANNOT_TELL
    assert few.why == f"only {MIN_SAMPLE - 1} pedestrians (needs {MIN_SAMPLE})"
    assert few.value == 2.0 and few.interval is None
    assert mean_estimate("x", np.array([]), rng, Side(0.0)).value is None
    enough = mean_estimate("OAC - MPC", np.full(MIN_SAMPLE, 2.0), rng, Side(0.0), unit="m")
    assert enough.verdict == HOLDS
    assert enough.text() == f"OAC - MPC 2.00 m [2.00, 2.00] (n = {MIN_SAMPLE})"


def test_a_difference_of_independent_samples_counts_the_smaller_one():
    rng = generator()
    high, low = np.r_[np.ones(5), np.zeros(15)], np.zeros(30)
    found = difference_estimate("excess", high, low, rng, Side(0.0), digits=3)
    assert found.n == 20 and found.verdict == HOLDS and found.value == 0.25
    short = difference_estimate("excess", high, np.zeros(3), rng, Side(0.0))
    assert short.verdict == CANNOT_TELL and "only 3 episodes in the smaller sample" in short.why


def test_a_rate_is_judged_on_its_wilson_interval():
    rng_free = rate_estimate("VKC", 19, 20, Side(50.0))
    assert rng_free.verdict == HOLDS
    assert rng_free.text() == "VKC 95.0% [76.4%, 99.1%] (19 of 20)"
    assert rate_estimate("VKC", 11, 20, Side(50.0)).verdict == CANNOT_TELL
    assert rate_estimate("VKC", 2, 20, Side(50.0)).verdict == DOES_NOT_HOLD
    assert rate_estimate("VKC", 0, 0, Side(50.0)).verdict == CANNOT_TELL


def test_never_fails_on_one_event_and_some_fails_on_none():
    never = count_estimate("OAC", 0, 1000, some=False)
    assert never.verdict == HOLDS
    assert never.why == "no collision (at most 0.4% at 95 %)"
    assert never.text() == "OAC 0.0% [0.0%, 0.4%] (0 of 1000)"
    assert count_estimate("OAC", 1, 1000, some=False).verdict == DOES_NOT_HOLD
    assert count_estimate("VKC", 1, 1000, some=True).verdict == HOLDS
    assert count_estimate("VKC", 0, 1000, some=True).verdict == DOES_NOT_HOLD
    assert count_estimate("VKC", 0, 0, some=True).verdict == CANNOT_TELL
    # no event says nothing on a handful of episodes: the Wilson upper end of 0 of 2 is 66 %
    for some in (False, True):
        few = count_estimate("OAC", 0, 2, some=some)
        assert few.verdict == CANNOT_TELL and "only 2 episodes" in few.why
    assert count_estimate("VKC", 1, 2, some=True).verdict == HOLDS  # one proves "some"
    assert count_estimate("OAC", 1, 2, some=False).verdict == DOES_NOT_HOLD


def test_a_row_holds_only_if_every_estimate_holds():
    good = value_estimate("a", 1.0, True, "fine", "s")
    bad = value_estimate("b", 3.0, False, "too late", "s")
    unsure = rate_estimate("c", 11, 20, Side(50.0))
    assert combine("x", "21.5", []).verdict == CANNOT_TELL
    assert combine("x", "21.5", [good, good]).verdict == HOLDS
    assert combine("x", "21.5", [good, good]).reason == "both estimates on the claim's side"
    row = combine("x", "21.5", [good, unsure])
    assert row.verdict == CANNOT_TELL and row.reason.startswith("c: interval straddles")
    row = combine("x", "21.5", [good, unsure, bad])
    assert row.verdict == DOES_NOT_HOLD and row.reason == "b: too late"
    assert good.text() == "a 1.00 s (one episode)"
    assert undecided("x", "all", "no episodes of MPC").verdict == CANNOT_TELL
