"""The verdict table's intervals: Wilson score for rates, the seeded bootstrap for means."""

import math

import numpy as np
import pytest

from vpi_marl.experiments.report.intervals import (
    RESAMPLES,
    Z_95,
    bootstrap_difference,
    bootstrap_mean,
    generator,
    wilson,
)


def textbook_wilson(k, n, z=Z_95):
    """Wilson (1927), as printed: (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)."""
    p = k / n
    centre = p + z**2 / (2 * n)
    spread = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
    return (centre - spread) / (1 + z**2 / n), (centre + spread) / (1 + z**2 / n)


# scipy 1.17.1: scipy.stats.binomtest(k, n).proportion_ci(0.95, method="wilson")
SCIPY_WILSON = {
    (0, 200): (0.0, 0.018845326377266575),
    (5, 100): (0.021543679154367973, 0.11175046923191914),
    (13, 40): (0.20084502231782703, 0.4798225381012233),
    (200, 200): (0.9811546736227335, 1.0),
    (1, 1): (0.20654931437723745, 1.0),
}


@pytest.mark.parametrize(("k", "n"), list(SCIPY_WILSON))
def test_wilson_matches_the_textbook_formula_and_scipy(k, n):
    low, high = wilson(k, n)
    book_low, book_high = textbook_wilson(k, n)
    assert low == pytest.approx(max(0.0, book_low), abs=1e-12)
    assert high == pytest.approx(min(1.0, book_high), abs=1e-12)
    assert (low, high) == pytest.approx(SCIPY_WILSON[(k, n)], abs=1e-12)


def test_wilson_of_no_events_starts_at_zero_and_of_all_events_ends_at_one():
    assert wilson(0, 200)[0] == 0.0
    assert wilson(200, 200)[1] == 1.0
    assert wilson(0, 200)[1] < wilson(0, 100)[1]  # more trials, a tighter bound


@pytest.mark.parametrize(
    ("k", "n", "message"),
    [
        (1, 0, r"n = 0: expected an integer >= 1"),
        (3, 2, r"k = 3: expected an integer from 0 to n = 2"),
        (-1, 2, r"k = -1"),
        (0.5, 2, r"k = 0.5"),
        (1, 2.0, r"n = 2.0"),
        (True, 2, r"k = True"),
    ],
)
def test_wilson_rejects_bad_counts(k, n, message):
    with pytest.raises(ValueError, match=message):
        wilson(k, n)


def test_wilson_rejects_a_bad_z():
    with pytest.raises(ValueError, match=r"z = 0: expected a positive number"):
        wilson(1, 2, z=0)


def test_the_bootstrap_of_a_large_normal_sample_matches_the_normal_interval():
    values = np.random.default_rng(7).normal(3.0, 2.0, size=4000)
    low, high = bootstrap_mean(values, generator())
    half = Z_95 * values.std(ddof=1) / math.sqrt(values.size)
    assert low == pytest.approx(values.mean() - half, abs=0.15 * half)
    assert high == pytest.approx(values.mean() + half, abs=0.15 * half)


def test_the_bootstrap_is_reproducible_from_its_seed():
    values = np.arange(50.0) ** 1.5
    first = bootstrap_mean(values, generator(3))
    assert bootstrap_mean(values, generator(3)) == first
    assert bootstrap_mean(values, generator(4)) != first
    assert bootstrap_mean(values, generator(3), resamples=RESAMPLES // 2) != first
    # each row its own generator: the same seed, another row, other draws
    assert bootstrap_mean(values, generator(3, "row")) == bootstrap_mean(
        values, generator(3, "row")
    )
    assert bootstrap_mean(values, generator(3, "row")) != bootstrap_mean(values, generator(3))


def test_a_constant_sample_has_a_single_point_interval():
    assert bootstrap_mean(np.full(30, 1.1), generator()) == pytest.approx((1.1, 1.1))


def test_the_paired_difference_resamples_the_pairs_together():
    rng = np.random.default_rng(1)
    shared = rng.normal(0.0, 5.0, size=200)  # the pedestrian's draw, common to both
    a, b = shared + 0.3, shared
    paired = bootstrap_mean(a - b, generator())  # the pairs resampled together
    assert paired == pytest.approx((0.3, 0.3))  # the common part cancels
    unpaired = bootstrap_difference(a, b, generator())
    assert unpaired[0] < 0.0 < 0.3 < unpaired[1]  # ignoring the pairing loses it


def test_the_difference_of_independent_samples_centres_on_the_difference_of_means():
    rng = np.random.default_rng(2)
    a, b = rng.normal(1.0, 1.0, size=3000), rng.normal(0.0, 1.0, size=1000)
    low, high = bootstrap_difference(a, b, generator())
    half = Z_95 * math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    centre = a.mean() - b.mean()
    assert (low, high) == pytest.approx((centre - half, centre + half), abs=0.15 * half)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda rng: bootstrap_mean([], rng), r"values: expected a non-empty 1-D"),
        (lambda rng: bootstrap_mean([[1.0]], rng), r"values: expected a non-empty 1-D"),
        (lambda rng: bootstrap_mean([1.0, np.nan], rng), r"values: expected finite numbers"),
        (lambda rng: bootstrap_mean([1.0], rng, resamples=0), r"resamples = 0"),
        (lambda rng: bootstrap_difference([1.0], [np.inf], rng), r"b: expected finite"),
    ],
)
def test_the_bootstrap_rejects_bad_samples(call, message):
    with pytest.raises(ValueError, match=message):
        call(generator())
