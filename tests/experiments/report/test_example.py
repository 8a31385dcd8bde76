"""The example episode's rows: the crossing start and the stopped vehicle (Sec. VI-A)."""

import pytest

from vpi_marl import run_episode
from vpi_marl.experiments.report.example import (
    CROSSING_START,
    EXAMPLE_CLAIMS,
    STOPPED_SPEED,
    VEHICLE_STOPPED,
    check_example,
    judge_example,
)
from vpi_marl.experiments.report.verdicts import CANNOT_TELL, DOES_NOT_HOLD, HOLDS
from vpi_marl.params import make_params
from vpi_marl.scenario import QUALITATIVE_SCENARIO

PARAMS = make_params("reference")  # R_p = 0.27 m, W_lane = 3.2 m


def step(t, y, speed, phase="cross"):
    return {"t": t, "ped": [0.0, y, 0.0, 1.0], "ped_state": phase, "veh": [-10.0, speed]}


def verdicts(switch, trajectory):
    """The rows of ``trajectory``, the pedestrian waiting until ``switch`` [s] (None: always)."""
    phased = [
        dict(row, ped_state="wait" if switch is None or row["t"] <= switch + 1e-9 else "cross")
        for row in trajectory
    ]
    found = judge_example(phased, PARAMS)
    assert [c.claim for c in found] == list(EXAMPLE_CLAIMS)
    return {c.claim: c for c in found}


CROSSING = [step(0.1 * k, -1.0 + 0.25 * k, max(0.0, 5.0 - k)) for k in range(1, 31)]


@pytest.mark.parametrize(
    ("start", "verdict"), [(2.2, HOLDS), (2.0, HOLDS), (2.4, HOLDS), (1.9, DOES_NOT_HOLD),
                           (2.6, DOES_NOT_HOLD), (None, DOES_NOT_HOLD)],
)  # fmt: skip
def test_the_pedestrian_switches_to_crossing_within_0_2_s_of_2_2_s(start, verdict):
    assert verdicts(start, CROSSING)[CROSSING_START].verdict == verdict


def test_the_switch_is_the_start_of_the_first_step_spent_crossing():
    # the first row in "cross" is the step from 2.6 s to 2.7 s: the switch is at 2.6 s
    row = verdicts(2.6, CROSSING)[CROSSING_START]
    assert row.reason == "switch to crossing: 0.40 s from 2.2 s (at most 0.2)"
    assert row.estimates[0].text() == "switch to crossing 2.60 s (one episode)"
    assert verdicts(None, CROSSING)[CROSSING_START].reason.endswith("never crossed")


def test_the_vehicle_must_stay_stopped_while_the_pedestrian_is_in_its_lane():
    # In the lane (-0.27 < y < 3.47) from k = 3; the vehicle at 5 - k m/s is at 0.2 m/s
    # or below from k = 5: too fast at k = 3 and 4.
    row = verdicts(2.2, CROSSING)[VEHICLE_STOPPED]
    assert row.verdict == DOES_NOT_HOLD
    assert row.estimates[0].value == 2.0
    assert "above 0.2 m/s over the 15 steps" in row.reason
    slow = [dict(s, veh=[-10.0, min(s["veh"][1], STOPPED_SPEED)]) for s in CROSSING]
    assert verdicts(2.2, slow)[VEHICLE_STOPPED].verdict == HOLDS
    # the body overlapping the lane's edges counts: y = -0.2 and y = 3.4
    edges = [step(0.0, -0.2, 0.5), step(0.1, 3.4, 0.0), step(0.2, 3.5, 9.0)]
    assert verdicts(2.2, edges)[VEHICLE_STOPPED].estimates[0].value == 0.5
    outside = [step(0.0, -1.0, 5.0), step(0.1, 4.0, 5.0)]
    row = verdicts(2.2, outside)[VEHICLE_STOPPED]
    assert row.verdict == DOES_NOT_HOLD and "never entered" in row.reason


def test_the_example_is_simulated_with_the_runs_preset_and_mpcs_layers():
    found = {c.claim: c for c in check_example("reference", {}, {"vehicle": "mpc"})}
    result = run_episode("reference", vehicle="mpc", options=dict(QUALITATIVE_SCENARIO))
    start = found[CROSSING_START].estimates[0].value
    # the switch: one step before the end of the first step spent crossing
    assert start == pytest.approx(result.metrics["crossing_start_time"] - 0.1)
    assert start == pytest.approx(2.3)  # where the gap 5.27 s first exceeds 4.27 s
    # the authors' code stays at about 0.15 m/s while the pedestrian crosses
    assert found[VEHICLE_STOPPED].verdict == HOLDS
    assert found[VEHICLE_STOPPED].estimates[0].value == pytest.approx(0.15, abs=0.02)
    # the run's parameter overrides apply: with a 1 m safety distance it does not stop
    closer = check_example("reference", {"d_safe": 1.0}, {"vehicle": "mpc"})
    result = run_episode(
        make_params("reference", d_safe=1.0), vehicle="mpc", options=dict(QUALITATIVE_SCENARIO)
    )
    assert closer[0].estimates[0].value == pytest.approx(
        result.metrics["crossing_start_time"] - 0.1
    )
    assert closer[0].estimates[0].value != start


def test_the_example_cannot_tell_without_a_preset_an_mpc_or_a_working_layer():
    for preset, layers, reason in [
        (None, {"vehicle": "mpc"}, "the store's configuration names no preset"),
        ("paper", None, "no condition plays MPC"),
        ("paper", {"vehicle": "no_such_layer"}, "the example episode failed: "),
    ]:
        found = check_example(preset, {}, layers)
        assert [c.verdict for c in found] == [CANNOT_TELL, CANNOT_TELL]
        assert all(reason in c.reason for c in found)
