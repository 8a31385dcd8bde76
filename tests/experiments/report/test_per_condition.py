"""The per-condition summary: counts, rates, shares, means and spreads per grid cell."""

import math

import pytest

from tests.experiments.report.rows import failed, row
from vpi_marl.experiments.report.per_condition import summarise


def test_summary_counts_rates_shares_means_and_spreads():
    rows = [
        row("oac", 21.5, 10.0, 0, min_distance=1.0, yielded="pedestrian"),
        row("oac", 21.5, 10.0, 1, min_distance=3.0, yielded="vehicle"),
        row("oac", 21.5, 10.0, 2, min_distance=0.0, yielded="collision", collided=1),
        row("oac", 21.5, 10.0, 3, min_distance=2.0, yielded="vehicle", mpc_infeasible_steps=0),
    ]
    (summary,) = summarise(rows)
    assert (summary["d_front"], summary["speed"], summary["condition"]) == (21.5, 10.0, "oac")
    assert summary["episodes"] == summary["valid"] == 4
    assert summary["failures"] == 0
    assert summary["collisions"] == 1
    assert summary["collision_rate"] == pytest.approx(0.25)
    assert summary["yield_pedestrian"] == pytest.approx(0.25)
    assert summary["yield_vehicle"] == pytest.approx(0.5)
    assert summary["yield_collision"] == pytest.approx(0.25)
    assert summary["yield_none"] == 0.0
    assert summary["min_distance_mean"] == pytest.approx(1.5)
    assert summary["min_distance_std"] == pytest.approx(math.sqrt(5.0 / 3.0))  # ddof = 1
    assert summary["min_distance_n"] == 4
    assert summary["mean_speed_mean"] == pytest.approx(9.5)
    assert summary["mean_speed_std"] == pytest.approx(0.0)
    assert summary["max_abs_accel_mean"] == pytest.approx(6.0)
    for metric in ("waiting_time", "post_encroachment_time", "mpc_infeasible_steps"):
        assert f"{metric}_mean" in summary and f"{metric}_std" in summary


def test_summary_orders_the_runs_conditions_first_then_the_papers_then_the_rest():
    rows = [
        row(c, d, s, 0)
        for d in (26.5, 21.5)
        for s in (10.0, 2.0)
        for c in ("mpc", "zzz_plugin", "oac", "vkc", "aaa")
    ]
    keys = [(s["d_front"], s["speed"], s["condition"]) for s in summarise(rows)]
    order = ["vkc", "oac", "mpc", "aaa", "zzz_plugin"]
    assert keys == [(d, s, c) for d in (21.5, 26.5) for s in (2.0, 10.0) for c in order]
    keys = [s["condition"] for s in summarise(rows, ["zzz_plugin", "mpc"])][:5]
    assert keys == ["zzz_plugin", "mpc", "vkc", "oac", "aaa"]


def test_summary_leaves_null_metrics_out_of_their_statistics_only():
    rows = [
        row("mpc", 21.5, 4.0, 0, post_encroachment_time=None, mpc_infeasible_steps=4),
        row("mpc", 21.5, 4.0, 1, post_encroachment_time=2.0, mpc_infeasible_steps=2),
    ]
    (summary,) = summarise(rows)
    assert summary["post_encroachment_time_mean"] == pytest.approx(2.0)
    assert summary["post_encroachment_time_n"] == 1
    assert summary["post_encroachment_time_std"] is None  # one value: no spread
    assert summary["mpc_infeasible_steps_mean"] == pytest.approx(3.0)
    assert summary["min_distance_n"] == 2


def test_failed_rows_are_counted_and_excluded_from_the_summary():
    good = [row("vkc", 21.5, 8.0, r, min_distance=1.0 + r) for r in range(3)]
    bad = [failed("vkc", 21.5, 8.0, 3), failed("vkc", 21.5, 8.0, 4)]
    (summary,) = summarise(good + bad)
    assert summary["episodes"] == 5
    assert summary["failures"] == 2
    assert summary["valid"] == 3
    assert summary["collision_rate"] == 0.0
    assert summary["yield_collision"] == 0.0
    assert summary["min_distance_mean"] == pytest.approx(2.0)
    assert summary["mean_speed_mean"] == pytest.approx(8.0 * 0.99)


def test_a_condition_with_only_failures_has_no_rates_or_means():
    (summary,) = summarise([failed("oac", 21.5, 2.0, 0)])
    assert (summary["episodes"], summary["failures"], summary["valid"]) == (1, 1, 0)
    assert summary["collision_rate"] is None
    assert summary["yield_pedestrian"] is None
    assert summary["min_distance_mean"] is None
