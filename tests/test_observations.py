"""What each role observes: the rows of crossing_v0's observation tables, from its percept."""

import math

import numpy as np
import pytest

from tests.helpers import FakeFeed, close, make_world, pedestrian_percept, vehicle_percept
from vpi_marl import crossing_v0
from vpi_marl.observations import GAP_OBS_CAP, PEDESTRIAN_SIZE, VEHICLE_SIZE, Observer
from vpi_marl.params import make_params

PARAMS = make_params()  # front overhang 3.5 m, R_p = 0.27 m, 15 predicted steps of 0.1 s


def _world(**attrs):
    state = {"ped_x": 0.5, "ped_y": -1.2, "ped_vx": 0.1, "ped_vy": 1.3}
    state |= {"ped_desired_speed": 1.6, "veh_s": -25.0, "veh_v": 8.0, "veh_u": -1.5}
    return make_world(PARAMS, **(state | attrs))


def _walking_feed(x, y0, vy, steps=15, dt=0.1):
    """A feed whose prediction walks straight across the road from (x, y0)."""
    n = np.arange(1, steps + 1)
    predicted = np.column_stack(
        [np.full(steps, x), y0 + vy * n * dt, np.zeros(steps), np.full(steps, vy)]
    )
    return FakeFeed([x, y0, 0.0, vy], predicted)


def _spaces():
    env = crossing_v0.parallel_env()
    return env.observation_space("pedestrian"), env.observation_space("vehicle")


def test_the_sizes_are_the_tables_and_the_envs_spaces():
    assert (PEDESTRIAN_SIZE, VEHICLE_SIZE) == (10, 11)
    observer = Observer(PARAMS)
    world = _world()
    assert len(observer.pedestrian(pedestrian_percept(world))) == PEDESTRIAN_SIZE
    assert len(observer.vehicle(vehicle_percept(world))) == VEHICLE_SIZE
    pedestrian, vehicle = _spaces()
    assert pedestrian.shape == (PEDESTRIAN_SIZE,) and vehicle.shape == (VEHICLE_SIZE,)


def test_the_pedestrian_observes_itself_and_the_vehicle_relative_to_its_own_x():
    world = _world()
    obs = Observer(PARAMS).pedestrian(pedestrian_percept(world))
    # front = s + 3.5 = -21.5, rear = s - 1.0 = -26; t_gap = 21.5 / 8 (eq. 1)
    expected = (0.5, -1.2, 0.1, 1.3, 1.6, -22.0, -26.5, 8.0, -1.5, 21.5 / 8.0)
    assert obs == close(expected)


@pytest.mark.parametrize(
    ("gap", "observed"),
    [(3.25, 3.25), (math.inf, GAP_OBS_CAP), (250.0, 100.0), (-1e6, -100.0), (-2.0, -2.0)],
)
def test_the_gap_is_clipped_to_plus_minus_100_s_a_stopped_vehicle_reading_100(gap, observed):
    assert GAP_OBS_CAP == 100.0
    obs = Observer(PARAMS).pedestrian(pedestrian_percept(_world(), gap=gap))
    assert obs[9] == observed


def test_a_desired_speed_above_the_limit_is_observed_as_the_limit():
    obs = Observer(PARAMS).pedestrian(pedestrian_percept(_world(ped_desired_speed=3.1)))
    assert obs[4] == PARAMS.ped_max_speed == 2.5


def test_the_vehicle_observes_the_first_predicted_state_that_obstructs_its_lane():
    world = _world()  # front bumper at -21.5: 21.5 m to the crossing line
    # y_n = -1.0 + 0.14 n; the body enters the lane once y_n > -R_p = -0.27: n = 6
    feed = _walking_feed(0.3, -1.0, 1.4)
    obs = Observer(PARAMS).vehicle(vehicle_percept(world, feed))
    expected = (21.5, 8.0, 0.0, -1.5, 0.3 + 21.5, -1.0, 0.0, 1.4, 1.0, 0.6, 0.3 - 0.27 + 21.5)
    assert obs == close(expected)


def test_without_an_obstruction_the_vehicle_reads_the_whole_horizon_and_no_target():
    world = _world(veh_desired_speed=9.0)
    feed = _walking_feed(0.0, -2.0, -0.1)  # walking away from the road
    obs = Observer(PARAMS).vehicle(vehicle_percept(world, feed))
    assert obs[2] == 9.0
    assert obs[8:] == close((0.0, 15 * 0.1, 0.0))
    horizon = Observer(make_params(prediction_steps=12, dt=0.05)).vehicle(
        vehicle_percept(world, feed)
    )
    assert horizon[9] == close(12 * 0.05)


def test_the_reference_preset_also_tests_the_current_state_with_the_velocity_x_radius():
    params = make_params("reference")
    world = _world()
    # now at y = -0.2 with vx = 0.5: y + vx > 0, obstructing at step 0, target x - vx
    feed = FakeFeed([0.3, -0.2, 0.5, 1.4], [[0.3, -5.0, 0.0, 0.0]] * 15)
    obs = Observer(params).vehicle(vehicle_percept(world, feed))
    assert obs[8:] == close((1.0, 0.0, 0.3 - 0.5 + 21.5))


def test_observations_of_extreme_but_valid_worlds_lie_inside_the_declared_spaces():
    pedestrian_space, vehicle_space = _spaces()
    observer = Observer(PARAMS)
    worlds = [
        _world(veh_v=0.0, veh_u=PARAMS.u_min, ped_vx=-2.5, ped_vy=2.5),  # stopped: gap inf
        _world(veh_v=PARAMS.v_max, veh_u=PARAMS.u_max, veh_desired_speed=PARAMS.v_max),
        _world(veh_s=30.0, veh_v=0.01, ped_desired_speed=2.5),  # passed: gap -2650 s
    ]
    feeds = [None, _walking_feed(0.0, -1.0, 2.5), _walking_feed(0.0, 12.0, 0.0)]
    for world, feed in zip(worlds, feeds, strict=True):
        ped = np.array(observer.pedestrian(pedestrian_percept(world)), dtype=np.float32)
        veh = np.array(observer.vehicle(vehicle_percept(world, feed)), dtype=np.float32)
        assert pedestrian_space.contains(ped), ped
        assert vehicle_space.contains(veh), veh
