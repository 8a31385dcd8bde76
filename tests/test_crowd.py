"""Crowds: the equations, the lane-by-lane pedestrian, the engine and crowd_crossing_v0."""

from __future__ import annotations

import dataclasses
import math
import re
import warnings

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test

import vpi_marl
from tests.broken_plugins import registered
from tests.helpers import HIDDEN_PEDESTRIAN, NoisyVelocityKeeping
from vpi_marl import crowd_crossing_v0, registry, testing
from vpi_marl.crowd.engine import CrowdSimulation
from vpi_marl.crowd.pedestrians import (
    WAIT,
    CrowdPedestrianSettings,
    pedestrian_repulsion,
    progress,
)
from vpi_marl.crowd.scenario import CrowdCrossing, CrowdScenario, CrowdSettings, Road, is_crowd
from vpi_marl.layers.idm import IdmSettings, idm_acceleration
from vpi_marl.params import make_params
from vpi_marl.rendering import OCCLUDER, VEHICLE
from vpi_marl.runner import run_episode

PAPER = make_params("paper")


def crowd_scenarios() -> list[str]:
    """Every registered crowd scenario."""
    entries = registry.layers()["scenario"]
    return sorted(name for name, entry in entries.items() if is_crowd(entry.build(PAPER)))


def one_on_one(d_front, speed, tau, v0, params, lane=0, ped_y=None, far=False):
    """A hand-made crowd scenario of one pedestrian at x = 0 and one vehicle."""
    return CrowdScenario(
        np.array([0.0]),
        np.array([params.ped_start_y if ped_y is None else ped_y]),
        np.array([far]),
        np.array([0.0]),
        np.array([v0]),
        np.array([tau]),
        np.array([lane]),
        np.array([-d_front - params.front_overhang]),
        np.array([speed]),
    )


def run_to_end(sim):
    while sim.running.any():
        sim.step()


# -- equations -----------------------------------------------------------------------------
def test_pedestrian_repulsion_is_the_exponential_social_force():
    x = np.array([[0.0, 0.8, 50.0]])
    y = np.zeros((1, 3))
    present = np.array([[True, True, False]])
    fx, fy = pedestrian_repulsion(x, y, present, 0.54, 2000.0, 0.08)
    magnitude = 2000.0 * math.exp((0.54 - 0.8) / 0.08)
    assert fx[0, 0] == pytest.approx(-magnitude, rel=1e-5)  # pushed away from j, to -x
    assert fx[0, 1] == pytest.approx(magnitude, rel=1e-5)  # (pairs in float32)
    assert fx[0, 2] == 0.0 and (fy == 0.0).all()  # absent: no force, none from it


def test_idm_equations():
    settings = IdmSettings()
    a, b, s0, headway = 1.0, 1.5, 2.0, 1.0
    # free road: a (1 - (v / v0)^4)
    assert idm_acceleration(5.0, 10.0, math.inf, 0.0, settings) == pytest.approx(a * (1 - 0.5**4))
    # at standstill behind a standing leader at the minimum gap: no acceleration
    assert idm_acceleration(0.0, 10.0, s0, 0.0, settings) == pytest.approx(0.0)
    # closing in: s* = s0 + v T + v dv / (2 sqrt(a b))
    v, dv, gap = 8.0, 3.0, 20.0
    wanted = s0 + v * headway + v * dv / (2 * math.sqrt(a * b))
    expected = a * (1 - (v / 10.0) ** 4 - (wanted / gap) ** 2)
    assert idm_acceleration(v, 10.0, gap, v - dv, settings) == pytest.approx(expected)
    assert idm_acceleration(v, 10.0, 0.0, 0.0, settings) == -math.inf


def test_idm_is_a_vehicle_controller_of_the_one_on_one_crossing():
    metrics = run_episode("paper", seed=3, vehicle="idm").metrics
    assert metrics["vehicle_layer"] == "idm" and not math.isnan(metrics["mean_speed"])


# -- one pedestrian, one vehicle: the single engine ---------------------------------------
@pytest.mark.parametrize("preset", ["paper", "reference"])
@pytest.mark.parametrize("vehicle", ["vkc", "oac", "mpc"])
@pytest.mark.parametrize("predictor", ["constant_velocity", "kalman"])
def test_one_pedestrian_one_lane_is_the_single_engine(preset, vehicle, predictor):
    """On a one-lane road the crowd engine steps the paper's episode, to the bit.

    With either predictor: the crowd's filter of the vehicle and the pedestrian is the
    single engine's (and with OAC and the MPC the filter changes some of the episodes).
    """
    params = make_params(preset, num_lanes=1)
    road = Road(params.lane_width, (1,))
    settings = CrowdPedestrianSettings(
        destination_beyond=params.destination_y - params.lane_width,
        body_clearance=0.0,
        vehicle_contact_strength=0.0,
    )
    changed = 0
    for case in range(8):
        rng = np.random.default_rng(case)
        d_front = float(rng.choice(params.d_front_grid))
        speed = float(rng.choice(params.speed_grid))
        tau, v0 = float(rng.normal(4.0, 2.5)), float(np.clip(rng.normal(1.4, 0.2), 0.5, 2.4))
        options = dict(
            d_front=d_front, vehicle_speed=speed, gap_threshold=tau, ped_desired_speed=v0
        )
        single = run_episode(
            params, seed=0, options=options, record=True, vehicle=vehicle, predictor=predictor
        )
        if predictor != "constant_velocity":
            plain = run_episode(params, seed=0, options=options, record=True, vehicle=vehicle)
            changed += plain.trajectory != single.trajectory
        sim = CrowdSimulation(
            params,
            road,
            np.array([0]),
            1,
            1,
            vehicle=vehicle,
            car_following=None,
            predictor=predictor,
            pedestrian_settings=settings,
            clear_x=1e9,
        )
        sim.reset([0], [one_on_one(d_front, speed, tau, v0, params)])
        for row in single.trajectory:
            assert sim.running[0]
            sim.step()
            w = sim.world
            got = [w.ped_x[0, 0], w.ped_y[0, 0], w.ped_vx[0, 0], w.ped_vy[0, 0], w.veh_s[0, 0]]
            assert [*got, w.veh_v[0, 0]] == list(row["ped"]) + list(row["veh"]), (case, row["t"])
        assert not sim.running[0]  # it ends where the single engine's episode ends
        metrics = sim.metrics(0)
        assert metrics["collided"] == single.metrics["collided"]
        crowd_ped = metrics["pedestrians"][0]
        assert crowd_ped["crossing_start_time"] == single.metrics["crossing_start_time"]
        assert crowd_ped["min_distance"] == pytest.approx(single.metrics["min_distance"], abs=0)
        crowd_veh = metrics["vehicles"][0]
        for name, single_name in (
            ("efficiency", "efficiency"),
            ("time_over_speed", "time_over_speed"),
            ("max_abs_accel", "max_abs_accel"),
            ("min_speed", "min_vehicle_speed"),
        ):
            assert crowd_veh[name] == single.metrics[single_name], (case, name)
        pet = single.metrics["post_encroachment_time"]
        if pet is not None:  # the same events, with the crossing line at the pedestrian's x
            assert crowd_ped["post_encroachment_times"][0] == pytest.approx(pet, abs=1e-9)
    if predictor != "constant_velocity" and vehicle != "vkc":
        assert changed


# -- the lane-by-lane pedestrian ------------------------------------------------------------
def two_lane_sim(vehicle="vkc", n_ped=1, lanes=(1,)):
    road = Road(3.2, (1, -1))
    return CrowdSimulation(PAPER, road, np.array(lanes), n_ped, 1, vehicle=vehicle)


def test_a_pedestrian_waits_on_the_lane_line_for_the_far_lane():
    """The near lane is empty; a vehicle comes in the far lane: cross one, wait, cross on."""
    sim = two_lane_sim()
    # the far lane's vehicle drives toward -x: 25 m away with 8 m/s, a 3 s gap at the line
    scenario = one_on_one(25.0, 8.0, 4.0, 1.4, PAPER, lane=1)
    sim.reset([0], [scenario])
    phases, lanes = [], []
    while sim.running[0]:
        sim.step()
        phases.append(int(sim.pedestrians.phase[0, 0]))
        lanes.append(int(sim.pedestrians.lane[0, 0]))
    metrics = sim.metrics(0)["pedestrians"][0]
    on_line = [ph == WAIT and ln == 1 for ph, ln in zip(phases, lanes, strict=True)]
    assert any(on_line), "never waited on the lane line"
    assert metrics["lane_line_waiting_time"] == pytest.approx(0.1 * sum(on_line))
    assert metrics["accepted_gaps"][0] is None  # nothing came in the near lane
    assert metrics["finish_time"] is not None and not metrics["collided"]
    # it waited while the vehicle was still to come, and went on once it had passed
    assert sim.metrics(0)["vehicles"][0]["clear_time"] < metrics["finish_time"]


def test_pedestrians_from_the_far_kerb_cross_toward_the_near_one():
    sim = two_lane_sim(lanes=(0,))
    scenario = one_on_one(60.0, 5.0, 4.0, 1.4, PAPER, ped_y=6.4 + 2.0, far=True)
    sim.reset([0], [scenario])
    run_to_end(sim)
    assert sim.world.ped_y[0, 0] < -0.27 and sim.metrics(0)["pedestrians"][0]["finish_time"]


def test_crowd_pedestrians_keep_apart():
    sampler = CrowdCrossing(
        PAPER,
        CrowdSettings(
            pedestrians_near=12, pedestrians_far=12, crosswalk_width=4.0, spawn_window=0.0
        ),
    )
    sim = CrowdSimulation(PAPER, sampler.road, sampler.veh_lane, sampler.n_ped, 4)
    sim.reset(np.arange(4), [sampler.sample(np.random.default_rng(n), {}) for n in range(4)])
    closest = np.inf
    while sim.running.any():
        sim.step()
        w = sim.world
        d = np.hypot(w.ped_x[:, :, None] - w.ped_x[:, None], w.ped_y[:, :, None] - w.ped_y[:, None])
        d[:, np.arange(24), np.arange(24)] = np.inf
        closest = min(closest, float(d.min()))
    assert closest > 0.3  # the discs (0.54 m across) overlap at most a little in a crush


def test_a_pedestrian_behind_parked_cars_is_not_perceived_until_in_sight():
    sampler = CrowdCrossing(PAPER, HIDDEN_PEDESTRIAN)
    sim = CrowdSimulation(PAPER, sampler.road, sampler.veh_lane, 1, 1)
    scenario = sampler.sample(np.random.default_rng(0), {})
    sim.reset([0], [scenario])
    assert not sim.perceived[0, 0, 0]  # behind the cars at the start
    seen_at = None
    while sim.running[0] and seen_at is None:
        if sim.perceived[0, 0, 0]:
            seen_at = float(sim.world.ped_y[0, 0])
        sim.step()
    assert seen_at is not None and seen_at > scenario.ped_y[0]  # it had to walk into view


def test_episode_i_is_the_same_whatever_b():
    sampler = CrowdCrossing(PAPER, CrowdSettings())
    scenarios = [sampler.sample(np.random.default_rng(n), {}) for n in range(5)]
    alone = CrowdSimulation(PAPER, sampler.road, sampler.veh_lane, sampler.n_ped, 1)
    alone.reset([0], [scenarios[3]])
    run_to_end(alone)
    batch = CrowdSimulation(PAPER, sampler.road, sampler.veh_lane, sampler.n_ped, 5)
    batch.reset(np.arange(5), scenarios)
    run_to_end(batch)
    assert batch.metrics(3) == alone.metrics(0)


def test_a_random_vehicle_layer_draws_from_each_episodes_generator_whatever_b():
    with registered("noisy-vehicle", ("vehicle", "noisy", NoisyVelocityKeeping)):
        plain = crowd_crossing_v0.batched_env(2, vehicle="vkc", learned="pedestrians")
        runs = {
            b: crowd_crossing_v0.batched_env(b, vehicle="noisy", learned="pedestrians")
            for b in (2, 5)
        }
        for env in (plain, *runs.values()):
            env.reset(seed=4)
            for _ in range(30):
                env.step({a: np.zeros((env.num_envs, 2)) for a in env.possible_agents})
    speeds = {b: env.sim.world.veh_v[:2] for b, env in runs.items()}
    np.testing.assert_array_equal(speeds[2], speeds[5])  # row i's noise is row i's
    assert not np.array_equal(speeds[2], plain.sim.world.veh_v)  # and it is applied


def test_a_random_vehicle_layer_needs_the_episodes_generators():
    sampler = CrowdCrossing(PAPER, CrowdSettings())
    scenario = sampler.sample(np.random.default_rng(0), {})
    with registered("noisy-vehicle", ("vehicle", "noisy", NoisyVelocityKeeping)):
        sim = CrowdSimulation.of_scenario(PAPER, sampler, 1, vehicle=["vkc", "noisy"])
    sim.reset([0], [scenario], [np.random.default_rng(0)])
    for _ in range(5):
        sim.step()
    before = sim.metrics(0)
    with pytest.raises(ValueError, match=r"vehicle layer\(s\) 'noisy' draw random numbers"):
        sim.reset([0], [sampler.sample(np.random.default_rng(1), {})])
    with pytest.raises(ValueError, match=r"reset: 1 rows and 2 generators \(rngs\)"):
        sim.reset([0], [scenario], [np.random.default_rng(0)] * 2)
    assert sim.metrics(0) == before  # nothing was reset


def test_no_car_following_is_none_or_none_in_words():
    sampler = CrowdCrossing(PAPER, CrowdSettings(vehicles_per_lane=2))
    for none in (None, "none"):
        sim = CrowdSimulation.of_scenario(PAPER, sampler, 1, car_following=none)
        assert sim.following is None and sim.following_spec is None


def test_a_vehicle_layer_that_changes_its_command_but_not_its_batched_form_is_refused():
    from vpi_marl.layers.controllers import ObstacleAvoidanceControl

    class AlwaysBrake(ObstacleAvoidanceControl):
        def command(self, percept):
            return -3.0

    sampler = CrowdCrossing(PAPER, CrowdSettings())
    with (
        registered("always-brake", ("vehicle", "always-brake", AlwaysBrake)),
        pytest.raises(
            ValueError,
            match=r"vehicle = 'always-brake' overrides command but inherits its batched form",
        ),
    ):
        CrowdSimulation.of_scenario(PAPER, sampler, 1, vehicle="always-brake")


def test_each_kerb_may_have_its_own_speeds_and_gap_thresholds():
    settings = CrowdSettings(
        pedestrians_near=15,
        pedestrians_far=15,
        desired_speeds=(1.0, 0.05, 2.0, 0.05),
        gap_thresholds=(6.0, 0.0),
    )
    scenario = CrowdCrossing(PAPER, settings).sample(np.random.default_rng(0), {})
    far = scenario.from_far_side
    assert abs(scenario.ped_desired_speed[~far].mean() - 1.0) < 0.05
    assert abs(scenario.ped_desired_speed[far].mean() - 2.0) < 0.05
    assert (scenario.gap_threshold == 6.0).all()
    default = CrowdCrossing(PAPER, CrowdSettings()).sample(np.random.default_rng(0), {})
    given = CrowdSettings(
        desired_speeds=(PAPER.ped_speed_mean, PAPER.ped_speed_std),
        gap_thresholds=(PAPER.gap_mean, PAPER.gap_std),
    )
    same = CrowdCrossing(PAPER, given).sample(np.random.default_rng(0), {})
    np.testing.assert_array_equal(same.ped_desired_speed, default.ped_desired_speed)
    np.testing.assert_array_equal(same.gap_threshold, default.gap_threshold)


def test_the_papers_grid_variables_can_be_fixed_and_leave_the_other_draws():
    sampler = CrowdCrossing(PAPER, CrowdSettings(vehicles_per_lane=2))
    free = sampler.sample(np.random.default_rng(5), {})
    fixed = sampler.sample(np.random.default_rng(5), {"d_front": 16.5, "vehicle_speed": 10.0})
    first = [0, 2]  # each lane's first vehicle
    np.testing.assert_array_equal(fixed.veh_s[first], -16.5 - PAPER.front_overhang)
    assert (fixed.vehicle_speed == 10.0).all()
    np.testing.assert_array_equal(fixed.ped_x, free.ped_x)  # the pedestrians as drawn
    np.testing.assert_array_equal(fixed.gap_threshold, free.gap_threshold)
    env = crowd_crossing_v0.parallel_env(learned=["vehicle_0"], strict_options=True)
    observations, _ = env.reset(seed=0, options={"vehicle_speed": 4.0})
    assert observations["vehicle_0"][1] == pytest.approx(4.0)  # its speed
    with pytest.raises(ValueError, match=r"options\['vehicle_speed'\] = 30.0: must lie in"):
        sampler.sample(np.random.default_rng(0), {"vehicle_speed": 30.0})


# -- bad input ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"lanes": 0}, "lanes = 0"),
        ({"lanes": 5}, "lanes = 5"),
        ({"lane_width": 2.0}, "lane_width = 2.0"),
        ({"pedestrians_near": 16}, "pedestrians_near = 16: at most 15"),
        ({"pedestrians_near": 0, "pedestrians_far": 0}, "expected 1 to 50"),
        ({"lanes": 4, "vehicles_per_lane": 5}, "at most 16 vehicles"),
        ({"speed_min": 12.0}, "speed_min = 12.0 exceeds speed_max"),
        ({"parked_cars": 5}, "parked_cars = 5"),
        ({"gap_thresholds": (1.0, 2.0, 3.0)}, "gap_thresholds = [1.0, 2.0, 3.0]: expected"),
        ({"desired_speeds": (1.4, -0.2)}, "desired_speeds = (1.4, -0.2): element"),
    ],
)
def test_crowd_settings_refuse_bad_values(settings, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        CrowdSettings(**settings)


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"desired_speeds": (5.0, 0.0)}, "desired_speeds = [5.0, 0.0]: the mean 5.0 must lie in"),
        ({"desired_speeds": (0.0, 0.0)}, "the mean 0.0 must lie in (0, ped_max_speed] = (0, 2.5]"),
        ({"desired_speeds": (1.4, 0.2, 3.0, 0.05)}, "the mean 3.0 must lie in (0, ped_max_speed]"),
        ({"desired_speeds": (1.4, 500.0)}, "the std 500.0 is too wide"),
        ({"speed_min": 40.0, "speed_max": 50.0}, "speed_min = 40.0, speed_max = 50.0: vehicle"),
        ({"speed_max": 22.6}, "must lie in the preset's [v_min, v_max] = [0.0, 22.5] m/s"),
    ],
)
def test_crowd_crossing_refuses_settings_the_preset_cannot_draw_or_drive(settings, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        crowd_crossing_v0.parallel_env(scenario={"type": "crowd_crossing", **settings})


@pytest.mark.parametrize("name", ["lane_width", "num_lanes"])
def test_the_crowd_envs_refuse_the_road_parameters_their_scenario_sets(name):
    value = {"lane_width": 4.0, "num_lanes": 3}[name]
    message = f"{name} = {value}: a crowd's road is its scenario's"
    with pytest.raises(ValueError, match=re.escape(message)):
        crowd_crossing_v0.parallel_env(**{name: value})
    with pytest.raises(ValueError, match="set the scenario's lanes and lane_width"):
        crowd_crossing_v0.batched_env(2, **{name: value})


def test_a_preset_desired_speed_spread_too_wide_to_draw_is_refused():
    # by Params, for the one-on-one crossing's redraw too
    with pytest.raises(
        ValueError, match=r"ped_speed_std = 500\.0 is too wide: .* chance of 0\.002"
    ):
        make_params("paper", ped_speed_std=500.0)
    make_params("paper", ped_speed_std=99.0)  # a chance of 0.0101
    kept = CrowdCrossing(PAPER, CrowdSettings(desired_speeds=(2.5, 0.0, 0.3, 0.3)))
    v0 = kept.sample(np.random.default_rng(0), {}).ped_desired_speed
    assert (v0[:3] == 2.5).all() and (v0 > 0.0).all() and (v0 <= 2.5).all()


def test_overlapping_spawns_and_spawns_inside_vehicles_are_refused():
    road = Road(3.2, (1, -1))
    sim = CrowdSimulation(PAPER, road, np.array([0]), 2, 1)
    good = one_on_one(20.0, 5.0, 4.0, 1.4, PAPER)

    def two_pedestrians_at(x, y):
        return CrowdScenario(
            np.array(x),
            np.array(y),
            np.zeros(2, bool),
            np.zeros(2),
            np.full(2, 1.4),
            np.full(2, 4.0),
            good.veh_lane,
            good.veh_s,
            good.vehicle_speed,
        )

    with pytest.raises(ValueError, match=r"pedestrian_0 and pedestrian_1 start 0\.300 m apart"):
        sim.reset([0], [two_pedestrians_at([0.0, 0.3], [-2.0, -2.0])])
    with pytest.raises(ValueError, match=r"pedestrian_0 starts at .* inside vehicle_0"):
        sim.reset([0], [two_pedestrians_at([-20.0, 5.0], [1.6, -2.0])])


class MalformedCrowd(CrowdCrossing):
    """A plugin's crowd scenario whose draws have one field of one road user changed."""

    def __init__(self, params, field, index, value):
        super().__init__(params)
        self.field, self.index, self.value = field, index, value

    def sample(self, rng, options):
        drawn = super().sample(rng, options)
        if self.field == "occluders":
            return dataclasses.replace(drawn, occluders=(self.value,))
        values = getattr(drawn, self.field).copy()
        values[self.index] = self.value
        return dataclasses.replace(drawn, **{self.field: values})


@pytest.mark.parametrize(
    ("field", "index", "value", "message"),
    [
        ("ped_x", 1, math.nan, "ped_x[1] = nan (pedestrian_1): must be finite [m]"),
        ("ped_y", 0, math.inf, "ped_y[0] = inf (pedestrian_0): must be finite [m]"),
        ("spawn_time", 2, -1.0, "spawn_time[2] = -1.0 (pedestrian_2): must be >= 0 [s]"),
        (
            "ped_desired_speed",
            2,
            3.0,
            "ped_desired_speed[2] = 3.0 (pedestrian_2): must be in (0, ped_max_speed] = "
            "(0, 2.5] m/s",
        ),
        ("gap_threshold", 5, math.nan, "gap_threshold[5] = nan (pedestrian_5): must be finite"),
        ("veh_s", 0, math.nan, "veh_s[0] = nan (vehicle_0): must be finite [m]"),
        (
            "vehicle_speed",
            1,
            -3.0,
            "vehicle_speed[1] = -3.0 (vehicle_1): must be in [v_min, v_max] = [0.0, 22.5] m/s",
        ),
        ("occluders", 0, (-9.0, math.nan, -2.0, -0.2), "occluders[0] = (-9.0, nan, -2.0, -0.2)"),
        (
            "occluders",
            0,
            (-5.0, -9.0, -2.0, -0.2),
            "occluders[0] = (-5.0, -9.0, -2.0, -0.2): expected",
        ),
    ],
)
def test_a_plugins_malformed_crowd_draw_is_refused_at_reset(field, index, value, message):
    def build(params):
        return MalformedCrowd(params, field, index, value)

    with registered("malformed-crowd", ("scenario", "malformed_crowd", build)):
        env = crowd_crossing_v0.parallel_env(scenario="malformed_crowd")
        with pytest.raises(ValueError, match="reset of row 0: " + re.escape(message)):
            env.reset(seed=0)
        with pytest.raises(AssertionError, match=re.escape(message)):
            testing.check_scenario("malformed_crowd")


def test_vehicles_overlapping_in_a_lane_are_refused_naming_how_far_apart_they_start():
    road = Road(3.2, (1, -1))
    sim = CrowdSimulation(PAPER, road, np.array([0, 0]), 1, 1)
    good = one_on_one(20.0, 5.0, 4.0, 1.4, PAPER)
    s = float(good.veh_s[0])
    length = PAPER.front_overhang + PAPER.rear_overhang
    scenario = dataclasses.replace(
        good,
        veh_lane=np.array([0, 0]),
        veh_s=np.array([s - 1.0, s]),
        vehicle_speed=np.array([5.0, 5.0]),
    )
    message = (
        f"vehicle_1 starts 1.000 m ahead of vehicle_0 in lane 0, so they overlap by "
        f"{length - 1.0:.3f} m: vehicles of a lane must start with a gap > 0 between bumpers"
    )
    with pytest.raises(ValueError, match=re.escape(message)):
        sim.reset([0], [scenario])


def one_behind_the_other(second_spawn):
    """Two pedestrians at x = 0: one in the last spawn row at t = 0, one in the first later."""
    return CrowdScenario(
        np.zeros(2),
        np.array([PAPER.ped_start_y - 1.4, PAPER.ped_start_y]),
        np.zeros(2, bool),
        np.array([0.0, second_spawn]),
        np.full(2, 1.4),
        np.full(2, -1.0),  # accepts any gap: walks straight through the first row's slot
        np.zeros(0, np.int64),
        np.zeros(0),
        np.zeros(0),
    )


def test_a_pedestrian_appears_only_once_its_slot_is_clear():
    r = PAPER.ped_radius
    scenarios = [one_behind_the_other(0.8), one_behind_the_other(0.3)]  # blocked, clear
    road = Road(3.2, (1,))
    batch = CrowdSimulation(PAPER, road, np.zeros(0, np.int64), 2, 2)
    batch.reset([0, 1], scenarios)
    at_appearance = [None, None]
    while batch.running.any():
        w, before = batch.world, batch.present.copy()
        apart = np.hypot(w.ped_x[:, 0] - w.ped_x[:, 1], w.ped_y[:, 0] - w.ped_y[:, 1])
        batch.step()
        for row in np.flatnonzero(batch.present[:, 1] & ~before[:, 1]):
            at_appearance[row] = float(apart[row])
    blocked, clear = (batch.metrics(row)["pedestrians"][1] for row in (0, 1))
    assert blocked["spawn_time"] == 0.8 and blocked["appearance_time"] > 1.0
    assert clear["appearance_time"] == pytest.approx(0.3)  # the first step from its time
    assert min(at_appearance) >= 2 * r  # without the wait: 0.3 m in row 0
    for row, scenario in enumerate(scenarios):  # each row is its episode alone
        alone = CrowdSimulation(PAPER, road, np.zeros(0, np.int64), 2, 1)
        alone.reset([0], [scenario])
        run_to_end(alone)
        assert alone.metrics(0) == batch.metrics(row)


def test_a_pedestrian_still_waiting_for_its_slot_at_the_end_never_appears():
    params = make_params("paper", time_limit=1.0)
    sim = CrowdSimulation(params, Road(3.2, (1,)), np.zeros(0, np.int64), 2, 1)
    sim.reset([0], [one_behind_the_other(0.8)])
    run_to_end(sim)
    assert not sim.present[0, 1]
    waiting = sim.metrics(0)["pedestrians"][1]
    assert waiting["appearance_time"] is None and waiting["waiting_time"] == 0.0
    assert waiting["min_distance"] is None and waiting["finish_time"] is None


def test_the_one_on_one_engines_and_the_crowd_env_refuse_each_others_scenarios():
    with pytest.raises(
        ValueError,
        match=r"'crowd_crossing' places a crowd: run it in vpi_marl\.crowd_crossing_v0 or with "
        "vpi-marl crowd",
    ):
        run_episode("paper", seed=0, scenario="crowd_crossing")
    with pytest.raises(ValueError, match="one-on-one scenario"):
        crowd_crossing_v0.parallel_env(scenario="paper_crossing")


# -- crowd_crossing_v0 ----------------------------------------------------------------------
@pytest.mark.parametrize("name", crowd_scenarios())
def test_crowd_env_passes_the_pettingzoo_tests(name, real_time_off):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(crowd_crossing_v0.parallel_env(scenario=name), num_cycles=250)
    parallel_seed_test(lambda: crowd_crossing_v0.parallel_env(scenario=name))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        api_test(crowd_crossing_v0.env(scenario=name), num_cycles=100)
    pytest.importorskip("pygame", reason="render_test tries render_mode='human'")
    render_test(lambda render_mode: crowd_crossing_v0.env(scenario=name, render_mode=render_mode))


def test_the_view_holds_every_vehicle_and_parked_car_of_the_episode():
    spec = {"type": "crowd_crossing", "lanes": 3, "parked_cars": 2, "vehicles_per_lane": 3}
    env = crowd_crossing_v0.parallel_env(scenario=spec, render_mode="rgb_array")
    widths = set()
    for seed in (0, 1):  # vehicles out to 70 m and to 92 m
        env.reset(seed=seed)
        frame, renderer, sim = env.render(), env._renderer, env.sim
        x_min, x_max, y_min, y_max = (side[0] for side in sim.frames.boxes(sim.world.veh_s))
        boxes = [*zip(x_min, x_max, y_min, y_max, strict=True), *sim.scenarios[0].occluders]
        for x_low, x_high, y_low, y_high in boxes:  # inside the view, and drawn
            assert renderer.view_x[0] < x_low and x_high < renderer.view_x[1]
            row, column = renderer.pixel(0.5 * (x_low + x_high), 0.5 * (y_low + y_high))
            assert tuple(frame[row, column]) in (VEHICLE, OCCLUDER)
        for _ in range(5):  # the view is the episode's
            env.step({a: env.action_space(a).sample() * 0 for a in env.agents})
            assert env.render().shape == frame.shape
        widths.add(frame.shape[1])
    assert len(widths) == 2


def test_crowd_env_with_several_lanes_parked_cars_and_a_subset_learned():
    spec = {"type": "crowd_crossing", "lanes": 3, "parked_cars": 2, "vehicles_per_lane": 2}
    env = crowd_crossing_v0.parallel_env(scenario=spec, learned=["vehicle_0", "pedestrian_4"])
    assert env.possible_agents == ["pedestrian_4", "vehicle_0"]
    observations, _ = env.reset(seed=4)
    assert observations["pedestrian_4"].shape == (crowd_crossing_v0.PEDESTRIAN_OBS,)
    assert observations["vehicle_0"].shape == (crowd_crossing_v0.VEHICLE_OBS,)
    ended = False
    while env.agents:
        _, _, terms, truncs, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
        for agent in terms:
            if (terms[agent] or truncs[agent]) and "episode" in infos[agent]:
                ended = True
                assert len(infos[agent]["episode"]["pedestrians"]) == 6
    assert ended


@pytest.mark.parametrize(
    ("scenario", "vehicle"),
    [
        ({"type": "crowd_crossing", "vehicles_per_lane": 0}, "oac"),
        ({"type": "crowd_crossing", "pedestrians_near": 1, "pedestrians_far": 0}, "mpc"),
        ({"type": "crowd_crossing", "lanes": 4, "vehicles_per_lane": 4}, "ppo"),
    ],
)
def test_crowd_env_runs_without_vehicles_alone_and_full(scenario, vehicle):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(
            crowd_crossing_v0.parallel_env(scenario=scenario, vehicle=vehicle), num_cycles=120
        )


def test_crowd_env_refuses_bad_actions_and_agent_lists():
    env = crowd_crossing_v0.parallel_env()
    env.reset(seed=0)
    actions = {a: env.action_space(a).sample() for a in env.agents}
    actions["pedestrian_0"] = np.array([np.nan, 0.0])
    with pytest.raises(ValueError, match="pedestrian_0"):
        env.step(actions)
    del actions["pedestrian_0"]
    with pytest.raises(ValueError, match=r"no action for agent\(s\) \['pedestrian_0'\]"):
        env.step(actions)
    with pytest.raises(ValueError, match="vehicle = 'learned' takes RL actions"):
        crowd_crossing_v0.parallel_env(vehicle="learned")
    with pytest.raises(ValueError, match="unknown agent"):
        crowd_crossing_v0.parallel_env(learned=["vehicle_9"])
    with pytest.raises(ValueError, match="leaves no agent"):
        crowd_crossing_v0.parallel_env(learned=[])


def test_an_action_for_an_agent_not_learned_is_refused_naming_the_learned_ones():
    message = (
        "actions for agent(s) ['vehicle_0'], which are not learned (their layers drive "
        "them); the learned agents: ['pedestrian_0']"
    )
    env = crowd_crossing_v0.parallel_env(learned=["pedestrian_0"])
    env.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape(message)):
        env.step({"pedestrian_0": np.zeros(2), "vehicle_0": np.zeros(1)})
    batched = crowd_crossing_v0.batched_env(2, learned=["pedestrian_0"])
    batched.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape(message)):
        batched.step({"pedestrian_0": np.zeros((2, 2)), "vehicle_0": np.zeros(2)})
    with pytest.raises(ValueError, match=r"unknown agent\(s\) \['vehicle_9'\]"):
        env.step({"pedestrian_0": np.zeros(2), "vehicle_9": np.zeros(1)})


# -- the batched env ----------------------------------------------------------------------
def test_the_batched_env_rows_are_the_parallel_envs_episodes_whatever_b():
    learned = ["vehicle_0", "pedestrian_2"]
    alone = crowd_crossing_v0.parallel_env(learned=learned)
    observations, _ = alone.reset(seed=3)
    for num_envs in (1, 3):
        batched = crowd_crossing_v0.batched_env(num_envs, learned=learned)
        rows, _ = batched.reset(seed=3)
        for agent in learned:
            np.testing.assert_array_equal(rows[agent][0], observations[agent])
    still = {a: np.zeros(alone.action_space(a).shape) for a in learned}
    zeros = {a: np.zeros((3, *batched.action_space(a).shape)) for a in learned}
    for _ in range(40):
        if not alone.agents:
            break
        obs, rewards, _, _, _ = alone.step({a: still[a] for a in alone.agents})
        rows, row_rewards, _, _, _ = batched.step(zeros)
        for agent in obs:
            np.testing.assert_array_equal(rows[agent][0], obs[agent])
            assert row_rewards[agent][0] == rewards[agent]


def test_a_vehicles_reward_charges_its_lost_speed_and_its_command():
    env = crowd_crossing_v0.batched_env(3, learned="vehicles", autoreset=None)
    env.reset(seed=2)
    commands = np.array([[0.0], [-3.0], [1.5]])  # one per row, every vehicle
    for _ in range(5):
        _, rewards, _, _, _ = env.step({a: commands for a in env.possible_agents})
        w = env.sim.world
        for agent in env.possible_agents:
            j = env.index[agent][1]
            v, v0, u = w.veh_v[:, j], w.veh_desired_speed[:, j], w.veh_u[:, j]
            expected = -0.1 * ((v0 - v) / np.maximum(v0, 1.0)) ** 2 - 0.01 * u**2
            np.testing.assert_allclose(rewards[agent], expected, rtol=0, atol=1e-12)
    assert (rewards["vehicle_0"][1] < rewards["vehicle_0"][0] <= 0.0).all()  # braking costs


def test_a_straight_crossing_earns_a_pedestrian_1_whatever_its_spawn_row():
    spec = {"type": "crowd_crossing", "vehicles_per_lane": 0, "spawn_window": 0.0}
    env = crowd_crossing_v0.parallel_env(scenario=spec, learned="pedestrians")
    env.reset(seed=0)
    starts = env.sim.scenarios[0].ped_y
    assert len(set(starts[:3].tolist())) > 1 and len(set(starts[3:].tolist())) > 1  # rows
    straight = {a: np.array([0.0, 1.4]) for a in env.agents}
    _, rewards, _, _, _ = env.step(straight)
    assert set(rewards.values()) == {0.0}  # on the pavement
    totals = dict(rewards)
    while env.agents:
        _, rewards, _, _, _ = env.step({a: straight[a] for a in env.agents})
        for agent, reward in rewards.items():
            totals[agent] += reward
    assert totals == pytest.approx(dict.fromkeys(totals, 1.0), abs=1e-12)


def test_the_batched_env_ends_agents_and_resets_rows():
    env = crowd_crossing_v0.batched_env(4, learned="pedestrians")
    env.reset(seed=0)
    actions = {a: np.tile([0.0, 1.4], (4, 1)) for a in env.possible_agents}  # walk across
    finished, episodes = 0, {}
    for _ in range(260):
        _, rewards, terminated, truncated, infos = env.step(actions)
        for agent in env.possible_agents:
            ended = terminated[agent] | truncated[agent]
            finished += int(ended.sum())
            assert not (ended & ~np.isfinite(rewards[agent])).any()
        episodes.update(infos["episodes"])
    assert finished > 0 and episodes
    assert all(len(m["pedestrians"]) == 6 for m in episodes.values())


def test_the_batched_env_names_the_bad_row_and_agent():
    env = crowd_crossing_v0.batched_env(3, learned=["vehicle_1"])
    env.reset(seed=0)
    bad = np.zeros((3, 1))
    bad[2, 0] = np.nan
    with pytest.raises(ValueError, match=r"action for 'vehicle_1' is not finite in row 2"):
        env.step({"vehicle_1": bad})
    with pytest.raises(ValueError, match=r"has shape \(2, 1\); expected \(3, 1\)"):
        env.step({"vehicle_1": np.zeros((2, 1))})
    with pytest.raises(ValueError, match="num_envs = 0"):
        crowd_crossing_v0.batched_env(0)


# -- Gymnasium ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "env_id", [vpi_marl.CROWD_VEHICLE_ENV_ID, vpi_marl.CROWD_PEDESTRIAN_ENV_ID]
)
def test_one_agent_of_a_crowd_is_a_gymnasium_env_and_a_native_vector_env(env_id):
    from gymnasium.utils.env_checker import check_env

    from vpi_marl.crowd.gym import CrowdAgentEnv, CrowdAgentVectorEnv

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checker's advice on asymmetric boxes
        check_env(gymnasium.make(env_id, render_mode="rgb_array").unwrapped)
    vector = gymnasium.make_vec(env_id, num_envs=4, vectorization_mode="vector_entry_point")
    assert isinstance(vector, CrowdAgentVectorEnv)
    assert vector.metadata["autoreset_mode"].value == "NextStep"
    single = gymnasium.make(env_id).unwrapped
    first, _ = single.reset(seed=2)
    rows, _ = vector.reset(seed=2)
    np.testing.assert_array_equal(rows[0], first)
    ended = np.zeros(4, dtype=bool)
    for _ in range(250):
        before = ended.copy()
        rows, rewards, terminated, truncated, _ = vector.step(vector.action_space.sample())
        assert (rewards[before] == 0).all() and not (terminated | truncated)[before].any()
        ended = terminated | truncated
    with pytest.raises(ValueError, match="render_mode = 'human'"):
        CrowdAgentEnv(render_mode="human")
    with pytest.raises(ValueError, match="unknown agent"):
        gymnasium.make(env_id, agent="vehicle_7")


# -- agents that have ended, learned pedestrians ------------------------------------------
def ended_twins(learned, seed, drive, until_ended):
    """Two batched envs stepped alike by ``drive`` until ``until_ended`` has ended."""
    twins = [crowd_crossing_v0.batched_env(1, learned=learned, autoreset=None) for _ in range(2)]
    for env in twins:
        env.reset(seed=seed)
    while twins[0].active[until_ended][0] and twins[0].sim.running[0]:
        for env in twins:
            env.step(drive)
    assert twins[0].sim.running[0], "the crowd ended with the agent: pick another seed"
    return twins


def same_world(a, b):
    return all(
        np.array_equal(getattr(a.sim.world, name), getattr(b.sim.world, name))
        for name in ("ped_x", "ped_y", "ped_vx", "ped_vy", "veh_s", "veh_v", "veh_u")
    )


def test_an_ended_pedestrians_actions_are_ignored():
    across = {"pedestrian_0": np.array([[0.0, 1.5]])}
    calm, wild = ended_twins(["pedestrian_0"], 1, across, "pedestrian_0")
    for _ in range(10):  # opposite commands: the same steps, walking on away from the road
        calm.step(across)
        wild.step({"pedestrian_0": np.array([[2.0, -2.0]])})
    assert same_world(calm, wild) and calm.sim.pedestrian_done()[0, 0]


def test_a_learned_vehicle_clear_of_the_crosswalk_drives_on_by_its_controller():
    go = {"vehicle_0": np.full((1, 1), 3.0)}
    calm, wild = ended_twins(["vehicle_0"], 2, go, "vehicle_0")
    for _ in range(5):  # opposite commands: the controller's in both
        calm.step(go)
        wild.step({"vehicle_0": np.full((1, 1), -7.0)})
    assert same_world(calm, wild)


def test_the_first_example_of_the_docs_always_ends_with_the_episode_info():
    for seed in range(6):
        env = crowd_crossing_v0.parallel_env(learned=["vehicle_0"])
        env.reset(seed=seed)
        while env.agents:
            actions = {a: env.action_space(a).sample() for a in env.agents}
            *_, infos = env.step(actions)
        assert "episode" in infos["vehicle_0"], seed


def test_a_far_kerb_pedestrians_action_is_in_its_own_frame_as_its_observation():
    everyone_at_once = {"type": "crowd_crossing", "spawn_window": 0.0}
    env = crowd_crossing_v0.batched_env(
        1, learned="pedestrians", autoreset=None, scenario=everyone_at_once
    )
    observations, _ = env.reset(seed=0)
    command = {a: np.array([[1.0, 1.0]]) for a in env.possible_agents}
    for _ in range(8):
        observations, *_ = env.step(command)
    near, far = observations["pedestrian_0"][0], observations["pedestrian_5"][0]
    assert env.sim.from_far_side[0, 5] and not env.sim.from_far_side[0, 0]
    np.testing.assert_allclose(near[2:4], [1.0, 1.0], atol=0.05)  # (vx, vq) own frame
    np.testing.assert_allclose(far[2:4], [1.0, 1.0], atol=0.05)


def test_a_learned_pedestrians_metrics_follow_its_position():
    env = crowd_crossing_v0.batched_env(1, learned=["pedestrian_0"], autoreset=None)
    env.reset(seed=3)
    sim = env.sim
    walk = {"pedestrian_0": np.array([[0.0, 1.3]])}
    entered = None
    while sim.running[0]:
        env.step(walk)
        if entered is None and progress(sim.world.ped_y, sim.from_far_side, 6.4)[0, 0] >= 0:
            entered = float(sim.world.t[0])
    metrics = sim.metrics(0)["pedestrians"][0]
    assert metrics["waiting_time"] == 0.0  # walking steadily: never waiting
    assert metrics["accepted_gaps"] == [None, None]  # a learned pedestrian judges no gap
    # the phase of the position at a step's start, applied from the next step
    assert metrics["crossing_start_time"] == pytest.approx(entered + sim.params.dt)


# -- mixed traffic: one interaction layer per vehicle --------------------------------------
def four_vehicle_crowds(vehicle, num_envs=16):
    params = make_params("paper", time_limit=20.0)
    sampler = CrowdCrossing(params, CrowdSettings(vehicles_per_lane=2))
    sim = CrowdSimulation.of_scenario(params, sampler, num_envs, vehicle=vehicle)
    rngs = [np.random.default_rng(n) for n in range(num_envs)]
    sim.reset(np.arange(num_envs), [sampler.sample(rng, {}) for rng in rngs])
    return sim


def test_each_vehicle_runs_its_own_layer_as_it_would_among_its_like():
    """From the same state, each vehicle's command is the one its layer gives alone."""
    mixed = four_vehicle_crowds(["mpc", "idm", "oac", "idm"])
    alike = {name: four_vehicle_crowds(name) for name in ("mpc", "idm", "oac")}
    mixed_commands = mixed._commands

    def commands_checked(observed):
        """The mixed commands, each vehicle's checked against its alike sim's, from here."""
        u = mixed_commands(observed)
        for name, sim in alike.items():  # each alike sim commands once a step
            for field in ("ped_x", "ped_y", "ped_vx", "ped_vy", "veh_s", "veh_v", "veh_u", "t"):
                setattr(sim.world, field, getattr(mixed.world, field).copy())
            sim.perceived, sim.running = mixed.perceived.copy(), mixed.running.copy()
            expected = sim._commands(observed)
            for j, layer in enumerate(["mpc", "idm", "oac", "idm"]):
                if layer == name:
                    np.testing.assert_array_equal(u[:, j], expected[:, j], name)
        checked.append((u, mixed.running.copy()))
        return u

    checked = []
    mixed._commands = commands_checked
    for _ in range(40):
        mixed.step()
    assert len(checked) == 40
    # the MPC solved for vehicle_0's running rows only, at the last step
    mpc = next(group for group in mixed.vehicle_groups if group.spec.label == "mpc")
    running = np.repeat(checked[-1][1], 4)
    assert running.any()
    mine = np.tile([True, False, False, False], 16) & running
    assert mpc.layer.active.tolist() == mine.tolist()
    assert len(mixed.vehicle_groups) == 3
    metrics = mixed.metrics(0)
    assert [v["layer"] for v in metrics["vehicles"]] == ["mpc", "idm", "oac", "idm"]
    assert metrics["vehicle_layer"] == "[mpc, idm, oac, idm]"
    assert four_vehicle_crowds("oac").metrics(0)["vehicle_layer"] == "oac"


def test_a_list_of_one_layer_is_that_layer_for_every_vehicle():
    listed, one = four_vehicle_crowds(["oac"] * 4), four_vehicle_crowds("oac")
    for _ in range(40):
        listed.step()
        one.step()
    np.testing.assert_array_equal(listed.world.veh_s, one.world.veh_s)
    assert listed.vehicle_label == "oac" and len(listed.vehicle_groups) == 1


@pytest.mark.parametrize(
    ("vehicle", "message"),
    [
        (["oac", "idm"], r"vehicle = \['oac', 'idm'\]: 2 specs for 4 vehicles"),
        (["oac", "idm", "nope", "oac"], r"vehicle\[2\]: .*'nope'"),
        (["oac", "learned", "oac", "oac"], r"vehicle\[1\] = 'learned' takes RL actions"),
    ],
)
def test_a_bad_list_of_vehicle_layers_is_refused(vehicle, message):
    with pytest.raises(ValueError, match=message):
        four_vehicle_crowds(vehicle)


def test_the_env_takes_one_vehicle_layer_per_vehicle():
    env = crowd_crossing_v0.parallel_env(
        vehicle=["mpc", "idm"], learned=["pedestrian_0"], time_limit=5.0
    )
    env.reset(seed=0)
    infos = {}
    while env.agents:
        _, _, _, _, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
    episode = infos["pedestrian_0"]["episode"]
    assert [v["layer"] for v in episode["vehicles"]] == ["mpc", "idm"]


def test_take_vehicle_picks_each_pedestrians_vehicle():
    from vpi_marl.crowd.pedestrians import take_vehicle

    rng = np.random.default_rng(3)
    pairs = rng.normal(size=(4, 5, 6))  # (n_veh, n_ped, B)
    own = rng.normal(size=(4, 1, 6))  # each vehicle's value
    vehicle = rng.integers(0, 4, (5, 6))
    i, b = np.indices(vehicle.shape)
    assert np.array_equal(take_vehicle(pairs, vehicle), pairs[vehicle, i, b])
    assert np.array_equal(take_vehicle(own, vehicle), own[vehicle, 0, b])
