"""The report: per-condition summaries, the paper's findings checked, report.md."""

import math
import re

import pytest

from vpi_marl.experiments.report import (
    CRITERIA,
    YIELD_DISTANCE_TOLERANCE,
    Finding,
    check_findings,
    summarise,
    write_report,
)
from vpi_marl.experiments.store import COLUMN_NAMES

SPEEDS = (2.0, 4.0, 8.0, 10.0)
CONTROLLERS = ("vkc", "oac", "mpc")

# Hand-made numbers in the shape of the paper's Fig. 5 (d_front,0 = 21.5 m): the
# pedestrian yields in replicates 0 and 1 (min distance ~1.1 m, kerb to vehicle side),
# not in 2 and 3; VKC collides in replicate 3 at the higher speeds; OAC keeps the
# largest distance and brakes hardest; MPC is smooth, slower than OAC at high speed and
# faster at low speed.
NOT_YIELDING_DISTANCE = {"vkc": 1.0, "oac": 3.0, "mpc": 2.0}
MAX_ACCEL = {"vkc": 0.5, "oac": 6.0, "mpc": 2.0}
SPEED_RATIO = {"vkc": 0.99, "oac": 0.95, "mpc": 0.9}
MEAN_SPEED = {(10.0, "oac"): 9.5, (10.0, "mpc"): 7.5, (2.0, "oac"): 1.90, (2.0, "mpc"): 1.95}


def row(controller, d_front, speed, replicate, **overrides):
    """One results-store row with every column (defaults: a yielding pedestrian)."""
    out = dict.fromkeys(COLUMN_NAMES)
    out.update(
        controller=controller,
        d_front=d_front,
        speed=speed,
        replicate=replicate,
        seed=0,
        gap_threshold=3.0 + replicate,
        ped_desired_speed=1.4,
        error=None,
        collided=0,
        min_distance=1.10,
        mean_speed=speed * SPEED_RATIO.get(controller, 1.0),
        max_abs_accel=MAX_ACCEL.get(controller, 1.0),
        min_vehicle_speed=speed * 0.5,
        crossing_start_time=4.0,
        yielded="pedestrian",
        waiting_time=2.0,
        accepted_gap=5.0,
        crossing_duration=7.0,
        post_encroachment_time=3.0,
        mpc_infeasible_steps=0,
        final_ped_state="finish",
        steps=100,
        duration=10.0,
    )
    out.update(overrides)
    return out


def paper_like(d_front=21.5, speeds=SPEEDS, controllers=CONTROLLERS):
    rows = []
    for speed in speeds:
        for controller in controllers:
            mean_speed = MEAN_SPEED.get((speed, controller), speed * SPEED_RATIO[controller])
            for replicate in range(4):
                values = {"mean_speed": mean_speed}
                if replicate >= 2:
                    values.update(
                        yielded="vehicle",
                        waiting_time=0.0,
                        min_distance=NOT_YIELDING_DISTANCE[controller],
                    )
                if controller == "vkc" and speed >= 8.0 and replicate == 3:
                    values.update(collided=1, yielded="collision", min_distance=0.0)
                rows.append(row(controller, d_front, speed, replicate, **values))
    return rows


def failed(controller, d_front, speed, replicate):
    """A failed episode: error set, garbage in the metric columns."""
    return row(
        controller,
        d_front,
        speed,
        replicate,
        error="Traceback ...\nRuntimeError: plugin exploded",
        collided=1,
        min_distance=99.0,
        mean_speed=-50.0,
        max_abs_accel=99.0,
        yielded="collision",
    )


def by_name(findings):
    return {finding.name: finding for finding in findings}


def verdicts(rows, **kwargs):
    return {f.name: f.supported for f in check_findings(rows, **kwargs)}


def edit(rows, test, **values):
    return [dict(r, **values) if test(r) else r for r in rows]


# ---------------------------------------------------------------------------------------
# summarise


def test_summary_counts_rates_shares_means_and_spreads():
    rows = [
        row("oac", 21.5, 10.0, 0, min_distance=1.0, yielded="pedestrian"),
        row("oac", 21.5, 10.0, 1, min_distance=3.0, yielded="vehicle"),
        row("oac", 21.5, 10.0, 2, min_distance=0.0, yielded="collision", collided=1),
        row("oac", 21.5, 10.0, 3, min_distance=2.0, yielded="vehicle", mpc_infeasible_steps=0),
    ]
    (summary,) = summarise(rows)
    assert (summary["d_front"], summary["speed"], summary["controller"]) == (21.5, 10.0, "oac")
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


def test_summary_groups_and_orders_conditions_with_the_paper_controllers_first():
    rows = [
        row(c, d, s, 0)
        for d in (26.5, 21.5)
        for s in (10.0, 2.0)
        for c in ("mpc", "zzz_plugin", "oac", "vkc")
    ]
    keys = [(s["d_front"], s["speed"], s["controller"]) for s in summarise(rows)]
    order = ["vkc", "oac", "mpc", "zzz_plugin"]
    expected = [(d, s, c) for d in (21.5, 26.5) for s in (2.0, 10.0) for c in order]
    assert keys == expected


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


# ---------------------------------------------------------------------------------------
# check_findings


def test_every_finding_is_supported_on_a_paper_like_table():
    findings = check_findings(paper_like())
    assert [f.name for f in findings] == list(CRITERIA)
    for finding in findings:
        assert isinstance(finding, Finding)
        assert finding.supported is True, (finding.name, finding.evidence)
        assert finding.criterion == CRITERIA[finding.name]
        assert finding.figures == ("quantitative_dfront_21.5.png",)
        assert re.search(r"\d", finding.evidence)
        assert "21.5" in finding.scope


def test_finding_1_fails_without_vkc_collisions_at_high_speed():
    rows = edit(paper_like(), lambda r: True, collided=0)
    rows = edit(rows, lambda r: r["yielded"] == "collision", yielded="vehicle")
    finding = by_name(check_findings(rows))["vkc_collides_at_high_speed"]
    assert finding.supported is False
    assert "0%" in finding.evidence


def test_finding_1_fails_when_vkc_collides_as_often_at_low_speed():
    rows = edit(
        paper_like(),
        lambda r: r["controller"] == "vkc" and r["speed"] <= 4.0 and r["replicate"] == 3,
        collided=1,
        yielded="collision",
    )
    assert verdicts(rows)["vkc_collides_at_high_speed"] is False


def test_finding_1_needs_vkc_and_both_speed_ranges():
    no_vkc = [r for r in paper_like() if r["controller"] != "vkc"]
    finding = by_name(check_findings(no_vkc))["vkc_collides_at_high_speed"]
    assert finding.supported is None
    assert "VKC" in finding.evidence
    only_high = [r for r in paper_like() if r["speed"] >= 8.0]
    assert verdicts(only_high)["vkc_collides_at_high_speed"] is None


def test_finding_2_fails_when_mpc_keeps_more_distance_than_oac():
    rows = edit(
        paper_like(),
        lambda r: r["controller"] == "mpc" and r["yielded"] != "pedestrian",
        min_distance=3.5,
    )
    finding = by_name(check_findings(rows))["oac_safest_when_not_yielding"]
    assert finding.supported is False
    assert "MPC 3.50 m" in finding.evidence


def test_finding_2_uses_only_the_episodes_where_the_pedestrian_did_not_yield():
    # Yielding episodes with a huge MPC distance must not matter.
    rows = edit(
        paper_like(),
        lambda r: r["controller"] == "mpc" and r["yielded"] == "pedestrian",
        min_distance=50.0,
    )
    assert verdicts(rows)["oac_safest_when_not_yielding"] is True


def test_finding_2_needs_all_three_controllers():
    rows = [r for r in paper_like() if r["controller"] != "mpc"]
    finding = by_name(check_findings(rows))["oac_safest_when_not_yielding"]
    assert finding.supported is None
    assert "MPC" in finding.evidence


def test_finding_3_fails_when_mpc_is_rougher_than_oac():
    rows = edit(paper_like(), lambda r: r["controller"] == "mpc", max_abs_accel=6.5)
    finding = by_name(check_findings(rows))["mpc_smoother_than_oac"]
    assert finding.supported is False
    assert "MPC lower in 0 of 4 conditions" in finding.evidence


def test_finding_3_fails_when_mpc_is_smoother_overall_but_not_in_most_conditions():
    # Much smoother at 2 m/s, slightly rougher everywhere else: the overall mean is
    # lower (4.6 < 6.0) but MPC wins 1 of 4 conditions.
    rows = edit(paper_like(), lambda r: r["controller"] == "mpc", max_abs_accel=6.1)
    rows = edit(rows, lambda r: r["controller"] == "mpc" and r["speed"] == 2.0, max_abs_accel=0.1)
    finding = by_name(check_findings(rows))["mpc_smoother_than_oac"]
    assert finding.details["overall"]["mpc"] < finding.details["overall"]["oac"]
    assert finding.supported is False


def test_finding_3_needs_oac_and_mpc():
    rows = [r for r in paper_like() if r["controller"] != "oac"]
    assert verdicts(rows)["mpc_smoother_than_oac"] is None


@pytest.mark.parametrize(
    ("speed", "controller", "value"),
    [(10.0, "mpc", 9.8), (2.0, "oac", 1.99)],
    ids=["mpc-faster-at-high-speed", "oac-faster-at-low-speed"],
)
def test_finding_4_fails_when_either_half_fails(speed, controller, value):
    rows = edit(
        paper_like(),
        lambda r: r["speed"] == speed and r["controller"] == controller,
        mean_speed=value,
    )
    assert verdicts(rows)["oac_efficient_high_mpc_efficient_low"] is False


def test_finding_4_needs_a_high_and_a_low_speed():
    rows = paper_like(speeds=(4.0, 6.0))
    finding = by_name(check_findings(rows))["oac_efficient_high_mpc_efficient_low"]
    assert finding.supported is None
    assert "speeds: 4, 6 m/s" in finding.evidence


def test_finding_5_fails_when_the_yielding_distances_differ():
    rows = edit(
        paper_like(),
        lambda r: r["controller"] == "mpc" and r["yielded"] == "pedestrian",
        min_distance=1.10 + YIELD_DISTANCE_TOLERANCE + 0.3,
    )
    finding = by_name(check_findings(rows))["similar_distance_when_pedestrian_yields"]
    assert finding.supported is False
    assert "spread 0.50 m" in finding.evidence


def test_finding_5_tolerates_small_differences():
    rows = edit(
        paper_like(),
        lambda r: r["controller"] == "oac" and r["yielded"] == "pedestrian",
        min_distance=1.10 + 0.5 * YIELD_DISTANCE_TOLERANCE,
    )
    assert verdicts(rows)["similar_distance_when_pedestrian_yields"] is True


def test_finding_5_needs_yielding_episodes_for_two_controllers():
    rows = edit(
        paper_like(),
        lambda r: r["controller"] != "vkc" and r["yielded"] == "pedestrian",
        yielded="vehicle",
    )
    assert verdicts(rows)["similar_distance_when_pedestrian_yields"] is None


def test_findings_use_the_paper_d_front_when_present_else_all_rows():
    # At 16.5 m MPC is rougher than OAC: ignored while 21.5 m is in the data...
    rough = edit(paper_like(d_front=16.5), lambda r: r["controller"] == "mpc", max_abs_accel=9.0)
    assert verdicts(paper_like() + rough)["mpc_smoother_than_oac"] is True
    # ... used when it is the only d_front, or when asked for all rows.
    findings = by_name(check_findings(rough))
    assert findings["mpc_smoother_than_oac"].supported is False
    assert findings["mpc_smoother_than_oac"].scope.startswith("all d_front")
    assert findings["mpc_smoother_than_oac"].figures == ("quantitative_dfront_16.5.png",)
    pooled = by_name(check_findings(paper_like() + rough, d_front=None))
    assert pooled["mpc_smoother_than_oac"].supported is False  # wins 4 of 8: not most


def test_failed_rows_are_excluded_from_the_findings():
    # Failed VKC rows at low speed "collide" and failed MPC rows are "rough": ignored.
    bad = [failed("vkc", 21.5, 2.0, r) for r in range(10, 20)]
    bad += [failed("mpc", 21.5, s, r) for s in SPEEDS for r in range(10, 20)]
    assert all(verdicts(paper_like() + bad).values())


def test_no_successful_episode_decides_nothing():
    findings = check_findings([failed("vkc", 21.5, 10.0, 0)])
    assert len(findings) == len(CRITERIA)
    assert all(f.supported is None for f in findings)
    assert check_findings([])[0].supported is None


def test_controller_names_match_case_insensitively():
    rows = [dict(r, controller=r["controller"].upper()) for r in paper_like()]
    assert all(verdicts(rows).values())


# ---------------------------------------------------------------------------------------
# write_report


def _table_widths(text):
    widths = set()
    for line in text.splitlines():
        if line.startswith("|"):
            widths.add(len(re.findall(r"(?<!\\)\|", line)))
    return widths


def test_report_has_configuration_totals_table_findings_and_figure_links(tmp_path):
    figures_dir = tmp_path / "figures"
    figures_dir.mkdir()
    figure = figures_dir / "quantitative_dfront_21.5.png"
    figure.write_bytes(b"\x89PNG\r\n\x1a\n")
    rows = [*paper_like(), failed("oac", 21.5, 4.0, 9)]
    config = {"preset": "paper", "episodes": 4, "controllers": ["vkc", "oac", "mpc"]}
    config["wall_time_s"] = 12.5
    path = write_report(rows, config, tmp_path, [figure])
    assert path == tmp_path / "report.md"
    text = path.read_text()
    for heading in ("## Configuration", "## Totals", "## Per condition", "## The paper's"):
        assert heading in text
    assert '| `preset` | "paper" |' in text
    assert "Episodes: 49 (48 ran, 1 failed)" in text
    assert "RuntimeError: plugin exploded" in text
    assert "Wall time: 12.5 s" in text
    assert "| 21.5 | 10 | VKC | 4 | 0 | 25% | 50% | 25% |" in text
    assert "| 21.5 | 4 | OAC | 5 | 1 | 0% |" in text
    assert text.count("- Verdict: **supported**") == 5
    assert "[quantitative_dfront_21.5.png](figures/quantitative_dfront_21.5.png)" in text
    assert "![quantitative_dfront_21.5](figures/quantitative_dfront_21.5.png)" in text
    assert not re.search(r"<[a-zA-Z/!]", text)  # markdown only, no HTML
    assert _table_widths(text) == {3, 8, 17}  # config, per-condition and whole-grid tables
    assert re.search(r"^\| VKC \| \d+ \| \d+% \|", text, flags=re.MULTILINE)


def test_report_marks_unsupported_and_undecided_findings(tmp_path):
    rows = edit(paper_like(), lambda r: r["controller"] == "mpc", max_abs_accel=6.5)
    rows = [r for r in rows if r["controller"] != "vkc"]
    text = write_report(rows, {}, tmp_path, []).read_text()
    assert "- Verdict: **not supported**" in text
    assert "- Verdict: **not enough data**" in text
    assert "No configuration was recorded." in text
    assert "quantitative_dfront_21.5.png (not generated)" in text
    assert "Wall time" not in text
