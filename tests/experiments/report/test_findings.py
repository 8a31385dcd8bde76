"""The verdict table: each claim's holds / does not hold / cannot tell, and the groups."""

import pytest

from tests.experiments.report.rows import SPEEDS, edit, failed, paper_like
from vpi_marl.experiments.config import ExperimentConfig, stored_conditions
from vpi_marl.experiments.report import findings
from vpi_marl.experiments.report.claims import (
    CLAIMS,
    GRID_CLAIMS,
    YIELD_DISTANCE_TOLERANCE,
    check_findings,
)
from vpi_marl.experiments.report.example import EXAMPLE_CLAIMS
from vpi_marl.experiments.report.findings import FindingGroup, check_groups, paper_groups
from vpi_marl.experiments.report.verdicts import CANNOT_TELL, DOES_NOT_HOLD, HOLDS
from vpi_marl.kinds import DEFAULT_LAYERS


def checked(rows, claim, scope="21.5"):
    (found,) = [c for c in check_findings(rows) if c.claim == claim and c.scope == scope]
    return found


def verdict(rows, claim, scope="21.5"):
    return checked(rows, claim, scope).verdict


def alternate(rows, test, column, centre, half):
    """``rows`` with ``column`` = centre -+ half in the ones that pass ``test``, by replicate."""
    return [
        dict(r, **{column: centre + (half if r["replicate"] % 2 else -half)}) if test(r) else r
        for r in rows
    ]


def mpc(r):
    return r["condition"] == "mpc"


def yielding(r):
    return r["yielded"] == "pedestrian"


def not_yielding(r):
    return r["yielded"] != "pedestrian"


# ---------------------------------------------------------------------------------------
# the table's rows


def test_every_claim_holds_on_a_paper_like_table_at_every_d_front_and_on_all():
    rows = paper_like() + paper_like(d_front=16.5)
    found = check_findings(rows)
    assert [(c.claim, c.scope) for c in found] == [
        (claim, scope) for claim in GRID_CLAIMS for scope in ("16.5", "21.5", "all")
    ]
    for check in found:
        assert check.verdict == HOLDS, (check.claim, check.scope, check.reason)
        assert check.estimates and all(e.verdict == HOLDS for e in check.estimates)
    assert [c.name for c in CLAIMS] == [*EXAMPLE_CLAIMS, *GRID_CLAIMS]


def test_one_d_front_has_no_all_row():
    assert {c.scope for c in check_findings(paper_like())} == {"21.5"}


# Each claim: an edit of the paper-like table that must make it not hold, and one that
# must leave it undecided (an interval across the claim's boundary, or too few pedestrians).
CASES = {
    "yield_when_threshold_exceeds_initial_gap": [
        (lambda rows: edit(rows, yielding, yielded="vehicle"), DOES_NOT_HOLD),
        # half of them yield: 12 of 24, the interval spans 50 %
        (lambda rows: edit(rows, lambda r: r["replicate"] < 3, yielded="vehicle"), CANNOT_TELL),
        (lambda rows: edit(rows, lambda r: True, gap_threshold=0.0), CANNOT_TELL),
    ],
    "similar_distance_when_pedestrian_yields": [
        (
            lambda rows: edit(rows, lambda r: mpc(r) and yielding(r), min_distance=1.6),
            DOES_NOT_HOLD,
        ),
        # MPC 0.2 m (the tolerance) farther on average: the interval spans its edge
        (
            lambda rows: alternate(
                rows,
                lambda r: mpc(r) and yielding(r),
                "min_distance",
                1.10 + YIELD_DISTANCE_TOLERANCE,
                0.1,
            ),
            CANNOT_TELL,
        ),
        # OAC's pedestrians 0-3 cross: 2 per speed yield to all three, 8 < 10
        (
            lambda rows: edit(
                rows, lambda r: r["condition"] == "oac" and r["replicate"] < 4, yielded="vehicle"
            ),
            CANNOT_TELL,
        ),
        (lambda rows: [r for r in rows if r["condition"] == "vkc"], CANNOT_TELL),
    ],
    "yield_distance_value": [
        (lambda rows: edit(rows, yielding, min_distance=2.0), DOES_NOT_HOLD),
        (lambda rows: alternate(rows, yielding, "min_distance", 1.3, 0.1), CANNOT_TELL),
    ],
    "oac_safest_when_not_yielding": [
        (
            lambda rows: edit(rows, lambda r: mpc(r) and not_yielding(r), min_distance=3.5),
            DOES_NOT_HOLD,
        ),
        (
            lambda rows: alternate(
                rows, lambda r: mpc(r) and not_yielding(r), "min_distance", 3.0, 0.5
            ),
            CANNOT_TELL,
        ),
        (lambda rows: [r for r in rows if not mpc(r)], CANNOT_TELL),
    ],
    "vkc_collides_at_high_speed": [
        (lambda rows: edit(rows, lambda r: True, collided=0), DOES_NOT_HOLD),
        # VKC collides more often at the low speeds: 12 of 24 against 6 of 24
        (
            lambda rows: edit(
                rows,
                lambda r: r["condition"] == "vkc" and r["speed"] <= 4.0 and not_yielding(r),
                collided=1,
            ),
            DOES_NOT_HOLD,
        ),
        # ... as often (the same replicates): the excess spans 0
        (
            lambda rows: edit(
                rows,
                lambda r: (
                    r["condition"] == "vkc" and r["speed"] <= 4.0 and r["replicate"] in (7, 9, 11)
                ),
                collided=1,
            ),
            CANNOT_TELL,
        ),
        (lambda rows: [r for r in rows if r["speed"] < 8.0], CANNOT_TELL),
    ],
    "oac_mpc_never_collide": [
        (
            lambda rows: edit(
                rows, lambda r: mpc(r) and r["replicate"] == 6 and r["speed"] == 2.0, collided=1
            ),
            DOES_NOT_HOLD,
        ),
        (lambda rows: [r for r in rows if r["condition"] == "vkc"], CANNOT_TELL),
    ],
    "vkc_most_efficient": [
        (lambda rows: edit(rows, lambda r: r["condition"] == "oac", efficiency=1.0), DOES_NOT_HOLD),
        # OAC as efficient as VKC on average, 0.05 above or below it
        (
            lambda rows: alternate(
                edit(rows, lambda r: r["condition"] == "vkc", efficiency=0.99),
                lambda r: r["condition"] == "oac",
                "efficiency",
                0.99,
                0.05,
            ),
            CANNOT_TELL,
        ),
    ],
    "oac_more_efficient_at_high_speed": [
        (
            lambda rows: edit(rows, lambda r: mpc(r) and r["speed"] == 10.0, efficiency=0.99),
            DOES_NOT_HOLD,
        ),
        (lambda rows: [r for r in rows if r["speed"] <= 4.0], CANNOT_TELL),
    ],
    "mpc_more_efficient_at_low_speed": [
        (
            lambda rows: edit(
                rows, lambda r: r["condition"] == "oac" and r["speed"] == 2.0, efficiency=0.99
            ),
            DOES_NOT_HOLD,
        ),
        (
            lambda rows: alternate(
                rows,
                lambda r: r["condition"] == "oac" and r["speed"] == 2.0,
                "efficiency",
                0.92,
                0.05,
            ),
            CANNOT_TELL,
        ),
        (lambda rows: [r for r in rows if r["speed"] >= 8.0], CANNOT_TELL),
    ],
    "mpc_smoother_than_oac": [
        # much smoother everywhere but rougher at 2 m/s: not "always"
        (
            lambda rows: edit(rows, lambda r: mpc(r) and r["speed"] == 2.0, max_abs_accel=6.5),
            DOES_NOT_HOLD,
        ),
        (
            lambda rows: alternate(
                rows, lambda r: mpc(r) and r["speed"] == 4.0, "max_abs_accel", 6.0, 1.0
            ),
            CANNOT_TELL,
        ),
        (lambda rows: [r for r in rows if r["replicate"] < 9], CANNOT_TELL),  # 9 per cell
    ],
}


@pytest.mark.parametrize(
    ("claim", "change", "expected"),
    [(claim, change, expected) for claim, cases in CASES.items() for change, expected in cases],
    ids=[f"{claim}-{i}" for claim, cases in CASES.items() for i in range(len(cases))],
)
def test_each_claim_does_not_hold_or_cannot_tell_on_tables_made_to(claim, change, expected):
    assert verdict(paper_like(), claim) == HOLDS
    found = checked(change(paper_like()), claim)
    assert found.verdict == expected, found.reason
    assert found.reason


def test_every_claim_has_its_cases():
    assert set(CASES) == set(GRID_CLAIMS)
    for cases in CASES.values():
        assert {expected for _, expected in cases} == {DOES_NOT_HOLD, CANNOT_TELL}


def test_the_rows_give_the_numbers_and_the_reasons():
    rows = edit(paper_like(), lambda r: mpc(r) and r["speed"] == 2.0, max_abs_accel=6.5)
    found = checked(rows, "mpc_smoother_than_oac")
    assert [e.label for e in found.estimates] == ["2 m/s", "4 m/s", "8 m/s", "10 m/s"]
    assert found.reason == "2 m/s: interval not > 0 m/s^2"
    assert found.estimates[0].text().startswith("2 m/s -0.48 m/s^2 [-0.4")
    assert found.estimates[0].text().endswith("] (n = 12)")
    never = checked(paper_like(), "oac_mpc_never_collide")
    assert [e.text() for e in never.estimates] == [
        "OAC 0.0% [0.0%, 7.4%] (0 of 48)",
        "MPC 0.0% [0.0%, 7.4%] (0 of 48)",
    ]
    assert "at most 7.4% at 95 %" in never.estimates[0].why
    rule = checked(paper_like(), "yield_when_threshold_exceeds_initial_gap")
    assert rule.estimates[0].text() == "VKC 100.0% [86.2%, 100.0%] (24 of 24)"
    missing = checked([r for r in paper_like() if not mpc(r)], "oac_safest_when_not_yielding")
    assert missing.reason == "no episodes of MPC" and not missing.estimates


def test_a_claim_that_fails_at_one_d_front_fails_there_and_not_elsewhere():
    rough = edit(paper_like(d_front=16.5), mpc, max_abs_accel=9.0)
    rows = paper_like() + rough
    assert verdict(rows, "mpc_smoother_than_oac", "21.5") == HOLDS
    assert verdict(rows, "mpc_smoother_than_oac", "16.5") == DOES_NOT_HOLD
    assert verdict(rows, "mpc_smoother_than_oac", "all") == DOES_NOT_HOLD
    labels = [e.label for e in checked(rows, "mpc_smoother_than_oac", "all").estimates]
    assert labels[0] == "16.5 m, 2 m/s" and len(labels) == 8


def test_the_intervals_are_reproducible_and_follow_the_seed():
    rows = alternate(paper_like(), lambda r: r["condition"] == "oac", "efficiency", 0.9, 0.05)
    first = [e.interval for c in check_findings(rows) for e in c.estimates]
    assert [e.interval for c in check_findings(rows) for e in c.estimates] == first
    other = [e.interval for c in check_findings(rows, seed=1) for e in c.estimates]
    assert other != first


def test_the_efficiency_claims_use_the_mean_speed_for_a_store_without_efficiency():
    rows = edit(paper_like(), lambda r: True, efficiency=None)
    found = checked(rows, "oac_more_efficient_at_high_speed")
    assert found.verdict == HOLDS  # mean speed 9.5 against 7.5 at 10 m/s
    assert found.estimates[0].label == "OAC - MPC at 10 m/s (mean speed; no efficiency stored)"
    assert found.estimates[0].value == pytest.approx(2.0)
    # with efficiency stored, it is used: an MPC faster than OAC (12 m/s against 9.5,
    # speeding) is still the less efficient one at 10 m/s
    rows = edit(paper_like(), lambda r: mpc(r) and r["speed"] == 10.0, mean_speed=12.0)
    assert verdict(rows, "oac_more_efficient_at_high_speed") == HOLDS
    without = edit(rows, lambda r: True, efficiency=None)  # the mean speed says otherwise
    assert verdict(without, "oac_more_efficient_at_high_speed") == DOES_NOT_HOLD


def test_failed_rows_are_excluded():
    # failed VKC rows at low speed "collide", failed MPC rows are "rough": ignored
    bad = [failed("vkc", 21.5, 2.0, r) for r in range(20, 30)]
    bad += [failed("mpc", 21.5, s, r) for s in SPEEDS for r in range(20, 30)]
    assert {c.verdict for c in check_findings(paper_like() + bad)} == {HOLDS}


def test_no_successful_episode_cannot_tell():
    found = check_findings([failed("vkc", 21.5, 10.0, 0)])
    assert [c.claim for c in found] == list(GRID_CLAIMS)
    assert {c.verdict for c in found} == {CANNOT_TELL}
    assert found[0].reason == "no successful episodes"


def test_controller_names_match_case_insensitively_and_others_do_not_count():
    rows = [dict(r, condition=r["condition"].upper()) for r in paper_like()]
    assert {c.verdict for c in check_findings(rows)} == {HOLDS}
    far = edit(paper_like(controllers=("vkc",), names={"vkc": "zzz"}), lambda r: True,
               min_distance=9.0)  # fmt: skip
    assert {c.verdict for c in check_findings(paper_like() + far)} == {HOLDS}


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


def test_the_report_says_why_there_are_several_groups(tmp_path):
    rows = paper_like(controllers=("oac", "mpc"))
    rows += paper_like(controllers=("mpc",), names={"mpc": "mpc-tuned"})
    by_settings = {"oac": layers("oac"), "mpc": layers("mpc")}
    by_settings["mpc-tuned"] = layers({"type": "mpc", "w_u": 0.3})
    by_predictor = {**by_settings, "mpc-tuned": layers("mpc", predictor=KALMAN)}
    by_predictor["oac-k"] = layers("oac", predictor=KALMAN)
    same = "\n".join(findings.section(rows, by_settings, [], tmp_path))
    assert "2 groups with the same other layers, several conditions playing one" in same
    assert "differ in layers other than the vehicle's" not in same
    rows_k = rows + paper_like(controllers=("oac",), names={"oac": "oac-k"})
    apart = "\n".join(findings.section(rows_k, by_predictor, [], tmp_path))
    assert "2 groups that differ in layers other than the vehicle's" in apart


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
    ((_, found),) = check_groups(rows, {}, preset="reference")
    assert {c.verdict for c in found} == {HOLDS}
    assert [c.claim for c in found[:2]] == list(EXAMPLE_CLAIMS)  # simulated with vehicle mpc


def test_the_findings_are_checked_once_per_group():
    # The kalman group's MPC is rough: the smoothness claim fails there, and only there.
    names = {"vkc": "vkc-k", "oac": "oac-k", "mpc": "mpc-k"}
    rough = edit(paper_like(names=names), lambda r: r["condition"] == "mpc-k", max_abs_accel=9.0)
    conditions = {
        **{c: layers(c) for c in ("vkc", "oac", "mpc")},
        **{n: layers(c, predictor=KALMAN) for c, n in names.items()},
    }
    checked_groups = check_groups(paper_like() + rough, conditions)
    assert [group.roles["mpc"] for group, _ in checked_groups] == ["mpc", "mpc-k"]
    plain, kalman = ({(c.claim, c.scope): c.verdict for c in found} for _, found in checked_groups)
    # no preset given: the example cannot be simulated
    assert {v for (claim, _), v in plain.items() if claim in EXAMPLE_CLAIMS} == {CANNOT_TELL}
    assert {v for (claim, _), v in plain.items() if claim not in EXAMPLE_CLAIMS} == {HOLDS}
    assert kalman.pop(("mpc_smoother_than_oac", "21.5")) == DOES_NOT_HOLD
    assert {v for (claim, _), v in kalman.items() if claim not in EXAMPLE_CLAIMS} == {HOLDS}


def test_each_group_simulates_the_example_with_its_mpc_conditions_layers():
    conditions = {
        "oac": layers("oac"),
        "mpc": layers("mpc"),
        "mpc-close": layers({"type": "mpc"}, predictor=KALMAN),
        "oac-close": layers("oac", predictor=KALMAN),
    }
    rows = paper_like(controllers=("oac", "mpc")) + paper_like(
        controllers=("oac", "mpc"), names={"oac": "oac-close", "mpc": "mpc-close"}
    )
    found = check_groups(rows, conditions, preset="reference", overrides={"d_safe": 1.0})
    assert len(found) == 2
    for _, checks in found:  # d_safe = 1 m: the MPC does not stop for the pedestrian
        assert checks[1].claim == EXAMPLE_CLAIMS[1] and checks[1].verdict == DOES_NOT_HOLD
    # each group's own predictor: the Kalman filter's lag moves the switch to crossing
    switches = {g.roles["mpc"]: checks[0].estimates[0].value for g, checks in found}
    assert switches == {"mpc": pytest.approx(4.1), "mpc-close": pytest.approx(4.3)}
    vkc_only = check_groups(paper_like(controllers=("vkc",)), {}, preset="reference")
    assert vkc_only[0][1][0].reason == "no condition plays MPC"
