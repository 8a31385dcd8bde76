"""run_episode: metrics, options, seeding, bad input; the paper's qualitative findings."""

import math

import pytest

from vpi_marl import run_episode
from vpi_marl.params import make_params
from vpi_marl.scenario import QUALITATIVE_SCENARIO

METRIC_KEYS = {
    "collided",
    "min_distance",
    "mean_speed",
    "max_abs_accel",
    "crossing_start_time",
    "steps",
}


def test_metrics_are_a_flat_dict_with_the_documented_keys():
    result = run_episode(seed=3)
    assert METRIC_KEYS <= set(result.metrics)
    assert all(not isinstance(v, dict | list) for v in result.metrics.values())
    assert result.trajectory is None


def test_mean_speed_is_distance_over_time_and_max_accel_bounds_u():
    result = run_episode(vehicle="oac", options=QUALITATIVE_SCENARIO, record=True)
    rows = result.trajectory
    s0 = -(QUALITATIVE_SCENARIO["d_front"] + 3.5)
    assert result.metrics["mean_speed"] == pytest.approx((rows[-1]["veh"][0] - s0) / 10.0)
    assert result.metrics["max_abs_accel"] == pytest.approx(max(abs(r["u"]) for r in rows))


@pytest.mark.parametrize("preset", ["paper", "reference"])
def test_vkc_keeps_its_speed(preset):
    m = run_episode(preset, vehicle="vkc", options=QUALITATIVE_SCENARIO).metrics
    assert m["min_vehicle_speed"] > 9.0
    assert m["max_abs_accel"] < 1.0


def test_paper_oac_yields_in_the_qualitative_scenario():
    """OAC brakes to a stop before the line; the pedestrian crosses in front of it."""
    p = make_params("paper")
    result = run_episode("paper", vehicle="oac", options=QUALITATIVE_SCENARIO, record=True)
    m = result.metrics
    assert not m["collided"] and m["final_ped_state"] == "finish"
    assert m["min_vehicle_speed"] == pytest.approx(0.0, abs=1e-9)
    in_lane = [r for r in result.trajectory if 0.0 < r["ped"][1] < p.lane_width]
    assert in_lane and all(r["veh"][0] + p.front_overhang < 0.0 for r in in_lane)


def test_zero_pedestrian_radius_still_collides():
    options = {"d_front": 15.0, "vehicle_speed": 6.0, "gap_threshold": -1.0}
    options["ped_desired_speed"] = 1.4
    m = run_episode(vehicle="vkc", ped_radius=0.0, options=options).metrics
    assert m["collided"] and m["min_distance"] == 0.0


def test_sampled_walking_speeds_stay_within_the_limit():
    for seed in range(200):
        v0 = run_episode(vehicle="vkc", seed=seed, ped_speed_std=1.0, time_limit=0.1).metrics
        assert 0.0 < v0["ped_desired_speed"] <= 2.5


def test_vkc_collides_at_high_speed_when_the_pedestrian_accepts_a_short_gap():
    """Paper Sec. VI-B: VKC collides in some episodes at the higher speeds."""
    options = {"d_front": 21.5, "vehicle_speed": 8.0, "gap_threshold": 1.0}
    options["ped_desired_speed"] = 1.3
    assert run_episode("reference", vehicle="vkc", options=options).metrics["collided"]
    assert not run_episode("reference", vehicle="oac", options=options).metrics["collided"]


def test_yielding_pedestrian_keeps_the_kerb_distance():
    """When the pedestrian yields, min distance ~ waiting point to the vehicle's side.

    Every scenario draw is fixed: a much slower walker is still short of the waiting point
    when the vehicle passes, so its minimum distance is larger.
    """
    options = {
        "d_front": 21.5,
        "vehicle_speed": 10.0,
        "gap_threshold": 8.0,
        "ped_desired_speed": 1.3,
    }
    for vehicle in ("vkc", "oac"):
        m = run_episode("reference", vehicle=vehicle, options=options, seed=0).metrics
        assert m["min_distance"] == pytest.approx(1.1, abs=0.1)


def test_same_seed_same_episode_different_seed_different_draws():
    a = run_episode(seed=11, record=True)
    b = run_episode(seed=11, record=True)
    c = run_episode(seed=12)
    assert a.trajectory == b.trajectory and a.metrics == b.metrics
    assert (a.metrics["gap_threshold"], a.metrics["ped_desired_speed"]) != (
        c.metrics["gap_threshold"],
        c.metrics["ped_desired_speed"],
    )


def test_fixing_one_option_leaves_the_other_draws_unchanged():
    free = run_episode(seed=5).metrics
    fixed = run_episode(seed=5, options={"gap_threshold": 3.0}).metrics
    assert fixed["gap_threshold"] == 3.0
    for key in ("d_front", "vehicle_speed", "ped_desired_speed"):
        assert fixed[key] == free[key]


def test_unseeded_vehicle_start_comes_from_the_paper_grid():
    for seed in range(20):
        m = run_episode(seed=seed).metrics
        assert m["d_front"] in (11.5, 16.5, 21.5, 26.5, 31.5, 36.5)
        assert m["vehicle_speed"] in (2.0, 4.0, 6.0, 8.0, 10.0)


def test_crossing_start_time_is_none_when_the_pedestrian_never_crosses():
    options = {"d_front": 36.5, "vehicle_speed": 2.0, "gap_threshold": 1e6}
    m = run_episode(vehicle="vkc", options=options).metrics
    assert m["crossing_start_time"] is None and m["final_ped_state"] == "wait"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"options": {"speed": 3.0}}, "unknown option"),
        ({"options": {"d_front": math.nan}}, "d_front"),
        ({"options": {"vehicle_speed": 50.0}}, "vehicle_speed"),
        ({"options": {"ped_desired_speed": 0.0}}, "ped_desired_speed"),
        ({"vehicle": "mpcx"}, "registered: "),
        ({"pedestrian": "learned"}, "takes RL actions"),
        ({"d_safe": -1.0}, "d_safe = -1.0"),
        ({"dt": 0.0}, "dt = 0.0"),
        ({"lane_widht": 3.0}, "did you mean 'lane_width'"),
        ({"ped_speed_mean": 3.0}, "ped_speed_mean = 3.0 exceeds ped_max_speed"),
        ({"d_front_grid": 11.5}, "d_front_grid = 11.5: expected a list"),
        ({"preset": "papers"}, "preset = 'papers'"),
    ],
)
def test_bad_input_is_rejected_with_the_name_and_value(kwargs, message):
    with pytest.raises(ValueError, match=message):
        run_episode(**kwargs)


def test_write_trajectory_without_recording_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="record=False"):
        run_episode(seed=0).write_trajectory(tmp_path / "x.json")
