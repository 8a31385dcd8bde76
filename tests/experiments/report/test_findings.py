"""The paper's findings: each criterion, and the groups of conditions they are checked on."""

import re

import pytest

from tests.experiments.report.rows import SPEEDS, edit, failed, paper_like
from vpi_marl.experiments.config import ExperimentConfig, stored_conditions
from vpi_marl.experiments.report.findings import (
    CRITERIA,
    YIELD_DISTANCE_TOLERANCE,
    Finding,
    FindingGroup,
    check_findings,
    check_groups,
    paper_groups,
)
from vpi_marl.kinds import DEFAULT_LAYERS


def by_name(findings):
    return {finding.name: finding for finding in findings}


def verdicts(rows, **kwargs):
    return {f.name: f.supported for f in check_findings(rows, **kwargs)}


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
        lambda r: r["condition"] == "vkc" and r["speed"] <= 4.0 and r["replicate"] == 3,
        collided=1,
        yielded="collision",
    )
    assert verdicts(rows)["vkc_collides_at_high_speed"] is False


def test_finding_1_needs_vkc_and_both_speed_ranges():
    no_vkc = [r for r in paper_like() if r["condition"] != "vkc"]
    finding = by_name(check_findings(no_vkc))["vkc_collides_at_high_speed"]
    assert finding.supported is None
    assert "VKC" in finding.evidence
    only_high = [r for r in paper_like() if r["speed"] >= 8.0]
    assert verdicts(only_high)["vkc_collides_at_high_speed"] is None


def test_finding_2_fails_when_mpc_keeps_more_distance_than_oac():
    rows = edit(
        paper_like(),
        lambda r: r["condition"] == "mpc" and r["yielded"] != "pedestrian",
        min_distance=3.5,
    )
    finding = by_name(check_findings(rows))["oac_safest_when_not_yielding"]
    assert finding.supported is False
    assert "MPC 3.50 m" in finding.evidence


def test_finding_2_uses_only_the_episodes_where_the_pedestrian_did_not_yield():
    # Yielding episodes with a huge MPC distance must not matter.
    rows = edit(
        paper_like(),
        lambda r: r["condition"] == "mpc" and r["yielded"] == "pedestrian",
        min_distance=50.0,
    )
    assert verdicts(rows)["oac_safest_when_not_yielding"] is True


def test_finding_2_needs_all_three_controllers():
    rows = [r for r in paper_like() if r["condition"] != "mpc"]
    finding = by_name(check_findings(rows))["oac_safest_when_not_yielding"]
    assert finding.supported is None
    assert "MPC" in finding.evidence


def test_finding_3_fails_when_mpc_is_rougher_than_oac():
    rows = edit(paper_like(), lambda r: r["condition"] == "mpc", max_abs_accel=6.5)
    finding = by_name(check_findings(rows))["mpc_smoother_than_oac"]
    assert finding.supported is False
    assert "MPC lower in 0 of 4 conditions" in finding.evidence


def test_finding_3_fails_when_mpc_is_smoother_overall_but_not_in_most_conditions():
    # Much smoother at 2 m/s, slightly rougher everywhere else: the overall mean is
    # lower (4.6 < 6.0) but MPC wins 1 of 4 conditions.
    rows = edit(paper_like(), lambda r: r["condition"] == "mpc", max_abs_accel=6.1)
    rows = edit(rows, lambda r: r["condition"] == "mpc" and r["speed"] == 2.0, max_abs_accel=0.1)
    finding = by_name(check_findings(rows))["mpc_smoother_than_oac"]
    assert finding.details["overall"]["mpc"] < finding.details["overall"]["oac"]
    assert finding.supported is False


def test_finding_3_needs_oac_and_mpc():
    rows = [r for r in paper_like() if r["condition"] != "oac"]
    assert verdicts(rows)["mpc_smoother_than_oac"] is None


@pytest.mark.parametrize(
    ("speed", "controller", "value"),
    [(10.0, "mpc", 9.8), (2.0, "oac", 1.99)],
    ids=["mpc-faster-at-high-speed", "oac-faster-at-low-speed"],
)
def test_finding_4_fails_when_either_half_fails(speed, controller, value):
    rows = edit(
        paper_like(),
        lambda r: r["speed"] == speed and r["condition"] == controller,
        mean_speed=value,
    )
    assert verdicts(rows)["oac_efficient_high_mpc_efficient_low"] is False


def test_finding_4_is_judged_on_efficiency_where_the_store_has_it():
    name = "oac_efficient_high_mpc_efficient_low"
    # OAC faster on average at 10 m/s (its mean speed), but MPC keeps closer to v_0,veh
    efficiencies = {(10.0, "oac"): 0.70, (10.0, "mpc"): 0.75, (2.0, "oac"): 0.8}
    rows = paper_like()
    for row in rows:
        row["efficiency"] = efficiencies.get((row["speed"], row["condition"]), 0.9)
    finding = by_name(check_findings(rows))[name]
    assert finding.supported is False
    assert finding.evidence.startswith("Efficiency at 10 m/s: OAC 0.700, MPC 0.750")
    assert finding.details["metric"] == "efficiency"
    older = by_name(check_findings(paper_like()))[name]  # rows without efficiency
    assert older.supported is True
    assert older.evidence.startswith("Mean speed (the store has no efficiency)")
    for row in rows:  # defined at 10 m/s only: said so, not "no episodes"
        if row["speed"] == 2.0:
            row["efficiency"] = None
    assert "OAC's efficiency is undefined at 2 m/s" in by_name(check_findings(rows))[name].evidence


def test_finding_4_needs_a_high_and_a_low_speed():
    rows = paper_like(speeds=(4.0, 6.0))
    finding = by_name(check_findings(rows))["oac_efficient_high_mpc_efficient_low"]
    assert finding.supported is None
    assert "speeds: 4, 6 m/s" in finding.evidence


def test_finding_5_fails_when_the_yielding_distances_differ():
    rows = edit(
        paper_like(),
        lambda r: r["condition"] == "mpc" and r["yielded"] == "pedestrian",
        min_distance=1.10 + YIELD_DISTANCE_TOLERANCE + 0.3,
    )
    finding = by_name(check_findings(rows))["similar_distance_when_pedestrian_yields"]
    assert finding.supported is False
    assert "spread 0.50 m" in finding.evidence


def test_finding_5_tolerates_small_differences():
    rows = edit(
        paper_like(),
        lambda r: r["condition"] == "oac" and r["yielded"] == "pedestrian",
        min_distance=1.10 + 0.5 * YIELD_DISTANCE_TOLERANCE,
    )
    assert verdicts(rows)["similar_distance_when_pedestrian_yields"] is True


def test_finding_5_needs_yielding_episodes_for_two_controllers():
    rows = edit(
        paper_like(),
        lambda r: r["condition"] != "vkc" and r["yielded"] == "pedestrian",
        yielded="vehicle",
    )
    assert verdicts(rows)["similar_distance_when_pedestrian_yields"] is None


def test_findings_use_the_paper_d_front_when_present_else_all_rows():
    # At 16.5 m MPC is rougher than OAC: ignored while 21.5 m is in the data...
    rough = edit(paper_like(d_front=16.5), lambda r: r["condition"] == "mpc", max_abs_accel=9.0)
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
    rows = [dict(r, condition=r["condition"].upper()) for r in paper_like()]
    assert all(verdicts(rows).values())


def test_other_conditions_do_not_count_for_the_controllers_findings():
    # A plugin controller far from the others when the pedestrian yields: not one of the
    # paper's controllers, so finding 5 is still supported.
    rows = paper_like() + edit(
        paper_like(controllers=("vkc",), names={"vkc": "zzz"}), lambda r: True, min_distance=9.0
    )
    assert all(verdicts(rows).values())


# ---------------------------------------------------------------------------------------
# groups


def layers(vehicle, **others):
    return {**DEFAULT_LAYERS, "vehicle": vehicle, **others}


KALMAN = {"type": "kalman", "sigma_a": 0.5}


def test_a_paper_run_is_one_group_of_its_three_controllers():
    conditions = stored_conditions(ExperimentConfig(episodes=1).resolved().as_dict())
    (group,) = paper_groups(list(conditions), conditions)
    assert group.roles == {"vkc": "vkc", "oac": "oac", "mpc": "mpc"}
    assert group.label == "VKC = vkc, OAC = oac, MPC = mpc"
    assert group.shared == {k: v for k, v in DEFAULT_LAYERS.items() if k != "vehicle"}


def test_conditions_are_grouped_by_every_layer_but_the_vehicles():
    conditions = {
        "vkc": layers("vkc"),
        "oac": layers("oac"),
        "mpc": layers("mpc"),
        "vkc-k": layers("vkc", predictor=KALMAN),
        "oac-k": layers("oac", predictor=KALMAN),
        "mpc-k": layers({"type": "mpc"}, predictor=KALMAN),
        "ppo": layers({"type": "policy", "checkpoint": "x.pt"}),
        "ped": layers("oac", pedestrian={"type": "policy", "checkpoint": "p.pt"}),
    }
    groups = paper_groups(list(conditions), conditions)
    assert [g.roles for g in groups] == [
        {"vkc": "vkc", "oac": "oac", "mpc": "mpc"},
        {"vkc": "vkc-k", "oac": "oac-k", "mpc": "mpc-k"},
    ]  # "ppo" plays nothing; "ped" alone in its group is left out
    assert groups[1].shared["predictor"] == KALMAN


def test_several_candidates_for_a_role_make_a_group_each():
    conditions = {
        "oac": layers("oac"),
        "mpc": layers("mpc"),
        "mpc-30": layers({"type": "mpc", "x": 1}),
    }
    groups = paper_groups(list(conditions), conditions)
    assert [g.roles for g in groups] == [
        {"oac": "oac", "mpc": "mpc"},
        {"oac": "oac", "mpc": "mpc-30"},
    ]


def test_with_no_group_of_two_the_groups_of_one_are_checked():
    conditions = {"vkc": layers("vkc"), "x": layers("oac", predictor=KALMAN)}
    assert [g.roles for g in paper_groups(list(conditions), conditions)] == [
        {"vkc": "vkc"},
        {"oac": "x"},
    ]
    assert paper_groups(["a"], {"a": layers("oac", pedestrian="x")}) == [
        FindingGroup(
            {"oac": "a"}, {k: v for k, v in layers("oac", pedestrian="x").items() if k != "vehicle"}
        )
    ]
    assert paper_groups(["z"], {"z": layers("zzz")}) == []


def test_conditions_without_layer_records_play_the_controller_they_are_named_after():
    (group,) = paper_groups(["VKC", "oac", "mpc", "other"], {})
    assert group.roles == {"vkc": "VKC", "oac": "oac", "mpc": "mpc"}
    assert group.shared is None
    rows = [dict(r, condition=r["condition"].upper()) for r in paper_like()]
    ((_, findings),) = check_groups(rows, {})
    assert all(f.supported for f in findings)


def test_the_findings_are_checked_once_per_group():
    # The kalman group's MPC is rough: finding 3 fails there, and only there.
    names = {"vkc": "vkc-k", "oac": "oac-k", "mpc": "mpc-k"}
    rough = edit(paper_like(names=names), lambda r: r["condition"] == "mpc-k", max_abs_accel=9.0)
    conditions = {
        **{c: layers(c) for c in ("vkc", "oac", "mpc")},
        **{n: layers(c, predictor=KALMAN) for c, n in names.items()},
    }
    checked = check_groups(paper_like() + rough, conditions)
    assert [group.roles["mpc"] for group, _ in checked] == ["mpc", "mpc-k"]
    plain, kalman = ({f.name: f.supported for f in found} for _, found in checked)
    assert all(plain.values())
    assert kalman["mpc_smoother_than_oac"] is False
    assert [v for k, v in kalman.items() if k != "mpc_smoother_than_oac"] == [True] * 4
