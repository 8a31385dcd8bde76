"""The crowd metrics aggregated over road users (vpi_marl.crowd.summary), by hand."""

import pytest

from vpi_marl.crowd.summary import summarise, summarise_agents


def pedestrian(waiting, line, gaps, finish, pets, distance):
    return {
        "waiting_time": waiting,
        "lane_line_waiting_time": line,
        "accepted_gaps": gaps,
        "finish_time": finish,
        "post_encroachment_times": pets,
        "min_distance": distance,
    }


PEDESTRIANS = [
    pedestrian(1.0, 0.0, [4.0, None], 9.0, [0.5, None], 2.0),
    pedestrian(2.0, 0.5, [6.0, 3.0], None, [2.5, 1.5], 1.0),
    pedestrian(0.0, 0.0, [None, 5.0], 8.0, [None, None], 4.0),
    pedestrian(3.0, 1.0, [8.0, None], 7.0, [0.8, 3.0], None),
]
VEHICLES = [
    {"mean_speed": 4.0, "efficiency": 0.5, "max_abs_accel": 2.0},
    {"mean_speed": 6.0, "efficiency": None, "max_abs_accel": 7.0},
]


def test_each_metric_is_taken_over_every_road_user_that_has_it():
    summary = summarise_agents(PEDESTRIANS, VEHICLES)
    assert summary == {
        "pedestrians": 4,
        "pedestrians across [%]": 75.0,
        "waiting time, mean [s]": 1.5,
        "waited on a lane line [%]": 50.0,
        "accepted gap, lane 1 from the kerb, median [s]": 6.0,
        "accepted gap, lane 2 from the kerb, median [s]": 4.0,
        "PET, median [s]": pytest.approx(1.5),  # 0.5, 0.8, 1.5, 2.5, 3.0
        "PET under 1 s [%]": 40.0,
        "pedestrian min distance, median [m]": 2.0,
        "vehicles": 2,
        "vehicle mean speed, mean [m/s]": 5.0,
        "vehicle efficiency, mean": 0.5,
        "vehicle max |a|, max [m/s^2]": 7.0,
    }


def test_no_road_users_give_no_numbers():
    summary = summarise_agents([], [])
    assert summary["pedestrians"] == 0 and summary["vehicles"] == 0
    assert summary["pedestrians across [%]"] is None and summary["PET, median [s]"] is None
    assert summary["vehicle max |a|, max [m/s^2]"] is None


def test_the_episodes_summary_counts_them_and_their_collisions():
    episodes = [
        {"collided": True, "pedestrians": PEDESTRIANS[:2], "vehicles": VEHICLES[:1]},
        {"collided": False, "pedestrians": PEDESTRIANS[2:], "vehicles": VEHICLES[1:]},
    ]
    summary = summarise(episodes)
    assert summary["episodes"] == 2 and summary["episodes with a collision"] == 1
    counts = ("episodes", "episodes with a collision")
    rest = {key: value for key, value in summary.items() if key not in counts}
    assert rest == summarise_agents(PEDESTRIANS, VEHICLES)
