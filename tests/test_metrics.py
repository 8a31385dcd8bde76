"""Episode metrics: waiting time, accepted gap, crossing duration, conflict area, PET.

The scenarios are chosen so that the answers follow from the geometry (paper preset:
dt = 0.1 s, R_p = 0.27 m, W_lane = 3.2 m, the front bumper at s + 3.5 m, the rear at
s - 1.0 m, the pedestrian starting at y = -2.0 m and waiting once y > -1.0 m), and are
checked against the recorded trajectory with the documented definitions, written out
here independently of the simulator.
"""

import math

import numpy as np
import pytest

from vpi_marl import run_episode
from vpi_marl.params import make_params

P = make_params("paper")
DT = P.dt
R = P.ped_radius
FRONT = P.vehicle_length - P.rear_overhang  # 3.5 m
REAR = P.rear_overhang  # 1.0 m

NEW_KEYS = {
    "waiting_time",
    "accepted_gap",
    "crossing_duration",
    "ped_conflict_entry_time",
    "ped_conflict_exit_time",
    "vehicle_conflict_entry_time",
    "vehicle_conflict_exit_time",
    "post_encroachment_time",
    "yielded",
}


def scenario(d_front, speed, gap_threshold, v0=1.4):
    return {
        "d_front": d_front,
        "vehicle_speed": speed,
        "gap_threshold": gap_threshold,
        "ped_desired_speed": v0,
    }


def vkc(options, preset="paper"):
    return run_episode(preset, vehicle="vkc", options=options, record=True)


def first_t(rows, condition):
    return next((row["t"] for row in rows if condition(row)), None)


def conflict_times(rows, params):
    """(ped entry, ped exit, vehicle entry, vehicle exit) read off the trajectory."""
    r = params.ped_radius
    front = params.vehicle_length - params.rear_overhang
    lane = params.lane_width
    return (
        first_t(rows, lambda row: row["ped"][1] + r > 0.0),
        first_t(rows, lambda row: row["ped"][1] - r > lane),
        first_t(rows, lambda row: row["veh"][0] + front >= -r),
        first_t(rows, lambda row: row["veh"][0] - params.rear_overhang > r),
    )


def test_every_metric_is_reported_and_layer_metrics_are_unchanged():
    for vehicle in ("vkc", "oac"):
        m = run_episode(vehicle=vehicle, seed=1).metrics
        assert NEW_KEYS <= set(m)
        assert "mpc_infeasible_steps" not in m
    m = run_episode(vehicle="mpc", seed=1, time_limit=0.5).metrics
    assert NEW_KEYS <= set(m) and isinstance(m["mpc_infeasible_steps"], int)


def test_a_pedestrian_with_a_huge_gap_threshold_waits_for_the_vehicle():
    """VKC at 10 m/s from d_front 21.5 m: the pedestrian crosses once the rear is past."""
    result = vkc(scenario(21.5, 10.0, 1e6))
    m, rows = result.metrics, result.trajectory
    assert m["yielded"] == "pedestrian" and not m["collided"]
    # Waiting area (y > -1.0 m) after walking > 1.0 m at <= 1.4 m/s, >= ~0.6 m/s: 0.7-2.0 s.
    # The rear bumper (-26 m at t = 0) passes x = 0 at 26 m / (9.6..10 m/s) = 2.6-2.71 s
    # (VKC loses up to 4 % to the drag: its integral, x dt, catches up slowly);
    # the transition is judged on the pre-step state: "cross" at the end of the next step.
    assert 2.7 - 1e-9 <= m["crossing_start_time"] <= 2.9 + 1e-9
    assert 0.7 <= m["waiting_time"] <= 2.2
    t_wait = first_t(rows, lambda row: row["ped_state"] == "wait")
    assert m["waiting_time"] == pytest.approx(m["crossing_start_time"] - t_wait)
    # The vehicle occupies the area from front >= -0.27 m (21.23 m: ~2.2 s) to
    # rear > 0.27 m (26.27 m: 2.63-2.74 s, the step after: 2.8 s); the pedestrian
    # enters only after that.
    assert m["vehicle_conflict_entry_time"] == pytest.approx(2.2)
    assert m["vehicle_conflict_exit_time"] == pytest.approx(2.8)
    ped_in, _, _, veh_out = conflict_times(rows, P)
    assert m["post_encroachment_time"] > 0.0
    assert m["post_encroachment_time"] == pytest.approx(ped_in - veh_out)
    # The vehicle has passed: the estimated gap is negative when the pedestrian accepts.
    assert m["accepted_gap"] < 0.0


def test_a_pedestrian_that_never_crosses():
    """A 2 m/s vehicle 36.5 m away reaches the crossing after the 10 s episode."""
    result = vkc(scenario(36.5, 2.0, 1e6))
    m, rows = result.metrics, result.trajectory
    assert m["final_ped_state"] == "wait" and m["crossing_start_time"] is None
    assert m["accepted_gap"] is None and m["crossing_duration"] is None
    assert m["ped_conflict_entry_time"] is None and m["vehicle_conflict_entry_time"] is None
    assert m["yielded"] == "none" and m["post_encroachment_time"] is None
    # It waits from reaching the waiting area (0.7-2.0 s) to the end of the episode.
    assert 8.0 <= m["waiting_time"] <= 9.3
    t_wait = first_t(rows, lambda row: row["ped_state"] == "wait")
    assert m["waiting_time"] == pytest.approx(10.0 - t_wait)


@pytest.mark.parametrize("speed", [2.0, 4.0])
def test_a_pedestrian_accepting_any_gap_crosses_before_a_far_slow_vehicle(speed):
    result = vkc(scenario(36.5, speed, -1.0))
    m, rows = result.metrics, result.trajectory
    # It goes first, but VKC never slows: nobody gave way.
    assert m["first_through"] == "pedestrian" and m["yielded"] == "none"
    assert m["final_ped_state"] == "finish"
    # Any gap is accepted: one step in "wait", then "cross".
    assert m["waiting_time"] == pytest.approx(DT)
    # The gap used is (distance left) / v at the start of that step; VKC keeps v within
    # 5 % of its start (against the drag), so it lies between the constant-speed value
    # and the value for a vehicle that drove and drives 5 % slower.
    assert m["min_vehicle_speed"] >= 0.95 * speed
    t_before = m["crossing_start_time"] - DT
    slow = 0.95 * speed
    assert (36.5 - speed * t_before) / speed <= m["accepted_gap"]
    assert m["accepted_gap"] <= (36.5 - slow * t_before) / slow
    first_cross = next(row for row in rows if row["ped_state"] == "cross")
    assert m["accepted_gap"] == first_cross["gap"]
    # Walking from y ~ -1 m to y >= W_lane + R_p = 3.47 m at <= 1.4 m/s, accelerating
    # from ~0.6 m/s, then "finish" on the next step: 3.0-3.8 s.
    assert 3.0 <= m["crossing_duration"] <= 3.8
    t_finish = first_t(rows, lambda row: row["ped_state"] == "finish")
    assert m["crossing_duration"] == pytest.approx(t_finish - m["crossing_start_time"])
    _, ped_out, veh_in, _ = conflict_times(rows, P)
    assert m["ped_conflict_exit_time"] == pytest.approx(ped_out)
    if speed == 2.0:
        # The front needs (36.5 - 0.27) m / 2 m/s ~ 18 s to reach the area: never.
        assert veh_in is None and m["post_encroachment_time"] is None
    else:
        # (36.5 - 0.27) m / (3.8..4 m/s) = 9.06-9.53 s; the pedestrian left it (>= 3.9
        # s: 5.47 m at <= 1.4 m/s) well before.
        assert 9.1 - 1e-9 <= m["vehicle_conflict_entry_time"] <= 9.5 + 1e-9
        assert 0.0 < m["post_encroachment_time"] <= 9.5 - 3.9
        assert m["post_encroachment_time"] == pytest.approx(veh_in - ped_out)


def test_a_collision_has_no_post_encroachment_time():
    m = vkc(scenario(15.0, 6.0, -1.0)).metrics
    assert m["collided"] and m["yielded"] == "collision"
    assert m["post_encroachment_time"] is None
    assert m["crossing_duration"] is None and m["final_ped_state"] == "cross"
    # Both were in the area when they collided, and neither had left it.
    assert m["ped_conflict_entry_time"] is not None
    assert m["vehicle_conflict_entry_time"] is not None
    assert m["ped_conflict_exit_time"] is None and m["vehicle_conflict_exit_time"] is None


def test_a_stopped_vehicle_gives_an_infinite_accepted_gap():
    result = vkc(scenario(36.5, 0.0, 1e6))
    m = result.metrics
    assert m["accepted_gap"] == math.inf
    assert next(r for r in result.trajectory if r["ped_state"] == "cross")["gap"] == 1e9
    assert m["first_through"] == "pedestrian" and m["yielded"] == "vehicle"  # stopped
    assert m["post_encroachment_time"] is None


def test_a_vehicle_starting_inside_the_area_entered_it_at_time_zero():
    """d_front = -1 m: the front is at +1 m; the rear (-3.5 m) passes +0.27 m at ~0.38 s."""
    m = vkc(scenario(-1.0, 10.0, 1e6)).metrics
    assert m["vehicle_conflict_entry_time"] == 0.0
    assert m["vehicle_conflict_exit_time"] == pytest.approx(0.4)
    # Through before the pedestrian even reached the kerb: it did not wait for it.
    assert m["first_through"] == "vehicle" and m["yielded"] == "none"
    assert m["post_encroachment_time"] == pytest.approx(m["ped_conflict_entry_time"] - 0.4)


def expected_from_trajectory(rows, params, collided, initial_speed):
    """The documented definitions, evaluated on the recorded rows."""
    moved = rows[:-1] if collided else rows
    before = ["approach"] + [row["ped_state"] for row in rows[:-1]]
    waiting = sum(b == "wait" for b, _ in zip(before, moved, strict=False)) * params.dt
    cross = next((row for row in rows if row["ped_state"] == "cross"), None)
    finish = first_t(rows, lambda row: row["ped_state"] == "finish")
    ped_in, ped_out, veh_in, veh_out = conflict_times(moved, params)
    if collided:
        first, pet = None, None
    elif ped_out is not None and (veh_in is None or ped_out <= veh_in + 1e-9):
        first, pet = "pedestrian", None if veh_in is None else veh_in - ped_out
    elif veh_out is not None and (ped_in is None or veh_out <= ped_in + 1e-9):
        first, pet = "vehicle", None if ped_in is None else ped_in - veh_out
    else:
        first, pet = None, None
    until_exit = [row for row in moved if ped_out is None or row["t"] <= ped_out + 1e-9]
    slowest = min([row["veh"][1] for row in until_exit], default=math.inf)
    if collided:
        yielded = "collision"
    elif first == "vehicle" and waiting > params.dt + 1e-9:
        yielded = "pedestrian"
    elif first == "pedestrian" and slowest < max(0.9 * initial_speed, 0.1):
        yielded = "vehicle"
    else:
        yielded = "none"
    return {
        "waiting_time": waiting,
        "accepted_gap": None if cross is None else cross["gap"],
        "crossing_duration": (None if cross is None or finish is None else finish - cross["t"]),
        "ped_conflict_entry_time": ped_in,
        "ped_conflict_exit_time": ped_out,
        "vehicle_conflict_entry_time": veh_in,
        "vehicle_conflict_exit_time": veh_out,
        "post_encroachment_time": pet,
        "first_through": first,
        "yielded": yielded,
    }


@pytest.mark.parametrize("preset", ["paper", "reference"])
@pytest.mark.parametrize("vehicle", ["vkc", "oac"])
def test_metrics_match_the_definitions_on_sampled_episodes(preset, vehicle):
    params = make_params(preset)
    outcomes, orders = set(), set()
    for seed in range(40):
        result = run_episode(preset, vehicle=vehicle, seed=seed, record=True)
        m = result.metrics
        expected = expected_from_trajectory(
            result.trajectory, params, m["collided"], m["vehicle_speed"]
        )
        outcomes.add(m["yielded"])
        orders.add(m["first_through"])
        for key, value in expected.items():
            got = m[key]
            if key == "accepted_gap" and got is not None:
                got = min(got, 1e9)  # recorded capped
            if isinstance(value, float):
                assert got == pytest.approx(value, abs=1e-9), (seed, key)
            else:
                assert got == value, (seed, key)
    assert {"vehicle", "pedestrian"} <= orders
    # VKC never slows down for the pedestrian, so it never yields; OAC does.
    assert ("vehicle" in outcomes) == (vehicle == "oac")
    assert "pedestrian" in outcomes


def _speeds(result):
    """The vehicle's speed after every moved step of a recorded episode."""
    rows = result.trajectory
    if result.metrics["collided"]:
        rows = rows[:-1]  # the collision step records the state without a move
    return np.array([row["veh"][1] for row in rows])


@pytest.mark.parametrize(
    ("vehicle", "options", "overrides"),
    [
        ("oac", scenario(11.5, 6.0, 1.0), {}),  # brakes hard, then winds up and speeds
        ("oac", scenario(21.5, 10.0, 1.0), {"integral_includes_dt": True}),
        ("vkc", scenario(36.5, 2.0, 1e6), {}),  # keeps its speed
        ("mpc", scenario(16.5, 10.0, 4.27, 1.59), {}),
    ],
)
def test_efficiency_caps_each_steps_speed_at_the_desired_one(vehicle, options, overrides):
    result = run_episode(vehicle=vehicle, options=options, record=True, **overrides)
    speeds, desired = _speeds(result), options["vehicle_speed"]
    m = result.metrics
    assert m["efficiency"] == pytest.approx(np.mean(np.minimum(speeds, desired) / desired))
    over = np.sum(speeds > desired + 0.1) * 0.1
    assert m["time_over_speed"] == pytest.approx(over)
    assert 0.0 < m["efficiency"] <= 1.0


def test_speeding_counts_as_time_over_speed_not_as_efficiency():
    options = scenario(11.5, 6.0, 1.0)
    literal = run_episode(
        vehicle="oac", options=options, integral_includes_dt=False, pi_anti_windup=False
    ).metrics
    held = run_episode(vehicle="oac", options=options).metrics  # the paper preset
    assert literal["time_over_speed"] > 1.0 > held["time_over_speed"] == 0.0
    assert literal["mean_speed"] > 6.0  # the mean speed rewards the overshoot
    assert literal["efficiency"] < 1.0


def test_a_vehicle_told_to_stand_still_has_no_efficiency():
    m = run_episode(vehicle="vkc", options=scenario(21.5, 0.0, 1.0)).metrics
    assert m["efficiency"] is None and m["time_over_speed"] == 0.0
