"""The Euro NCAP pedestrian tests: geometry against the protocol's encoding, timing, the
target, both engines, the grid and its colours."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test, render_test

from tests.helpers import run_both_engines
from vpi_marl import crossing_v0, hookimpl, ncap, plugins, run_episode, testing
from vpi_marl.layers.controllers import ObstacleAvoidanceControl
from vpi_marl.ncap.protocol import KMH, impact_y, start_y, time_to_impact
from vpi_marl.params import make_params
from vpi_marl.scenario import Scenario
from vpi_marl.simulation import build_layers

PAPER = make_params("paper")
CROSSING = ("CPNA-25", "CPNA-75", "CPFA-50")


# -- the geometry, against the OpenSCENARIO encoding's numbers ---------------------------
def test_start_offsets_and_impact_locations():
    centre, half = PAPER.lane_centre_y, 0.5 * PAPER.vehicle_width
    tests = ncap.TESTS
    assert start_y(tests["CPNA-25"], PAPER) == centre - 4.0  # 4 m right (nearside)
    assert start_y(tests["CPFA-50"], PAPER) == centre + 6.0  # 6 m left (farside)
    # 25 % of the width from the side the target comes from: right for the nearside
    assert impact_y(tests["CPNA-25"], PAPER, 25.0) == pytest.approx(centre - half / 2)
    assert impact_y(tests["CPNA-75"], PAPER, 75.0) == pytest.approx(centre + half / 2)
    assert impact_y(tests["CPFA-50"], PAPER, 50.0) == pytest.approx(centre)
    assert impact_y(tests["CPFA-50"], PAPER, 25.0) == pytest.approx(centre + half / 2)
    with pytest.raises(ValueError, match=re.escape("impact = 101.0 %: must lie in [0, 100]")):
        impact_y(tests["CPNA-25"], PAPER, 101.0)


@pytest.mark.parametrize(("kmh", "gap"), [(20, 37.0), (30, 61.0), (50, 109.0), (60, 133.0)])
def test_cpla_starts_at_the_encodings_trigger_gap(kmh, gap):
    """The encoding starts the target when the gap is 12 (v / 5 km/h) - 11 m."""
    scenario = ncap.scenario_of(ncap.TESTS["CPLA-50"], PAPER, kmh * KMH, 50.0)
    assert scenario.d_front == pytest.approx(gap)
    assert scenario.ped_start == (PAPER.ped_radius, PAPER.lane_centre_y)  # its back at x = 0
    assert time_to_impact(ncap.TESTS["CPLA-50"], PAPER, 50.0) == pytest.approx(12.0 / (5 * KMH))


def test_the_grids_of_both_protocols():
    names = ["CPNA-25", "CPNA-75", "CPFA-50", "CPNCO-50", "CPLA-50"]
    assert [t.name for t in ncap.tests_of("v4.5.1")] == names
    assert [t.name for t in ncap.tests_of("2026")] == [*names[:1], "CPNA-50", *names[1:]]
    assert ncap.TESTS["CPNA-25"].speeds("v4.5.1") == tuple(range(10, 61, 5))
    assert ncap.TESTS["CPLA-50"].speeds("v4.5.1") == tuple(range(20, 61, 5))
    assert ncap.TESTS["CPLA-50"].speeds("2026") == tuple(range(10, 61, 10))
    assert [t.name for t in ncap.tests_of("v4.5.1", "cpfa-50, CPNA-25")] == ["CPFA-50", "CPNA-25"]


@pytest.mark.parametrize(
    ("protocol", "names", "message"),
    [
        ("v4.5.1", "CPNA-50", "'CPNA-50' is not a test of protocol v4.5.1"),
        ("v4.5.1", "CPNA-25,CPLA-25", "'CPLA-25' is not a test of protocol v4.5.1"),
        ("v4.5.1", "CPNA-25,cpna-25", "tests = 'CPNA-25,cpna-25': 'CPNA-25' is named twice"),
        ("v4.5.1", " , ", "expected test names"),
        ("2025", None, "protocol = '2025': expected one of ['v4.5.1', '2026']"),
    ],
)
def test_bad_tests_and_protocols_are_named(protocol, names, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        ncap.tests_of(protocol, names)


# -- the timing: a vehicle that keeps its speed meets the target where the test says -----
def _constant_speed_run(name, kmh):
    """The test's run with a vehicle that holds its speed exactly (no drag, no command)."""
    kwargs = ncap.env_kwargs(name)
    env = crossing_v0.parallel_env(**kwargs, vehicle="learned", drag=0.0)
    env.reset(seed=0, options={"vehicle_speed": kmh * KMH})
    while env.agents:
        env.step({"vehicle": [0.0]})
    return env


@pytest.mark.parametrize("kmh", [10, 35, 42, 60])  # 42: off the grid, allowed (docs/ncap.md)
@pytest.mark.parametrize("name", CROSSING)
def test_a_crossing_target_meets_a_steady_vehicle_at_the_impact_location(name, kmh):
    env = _constant_speed_run(name, kmh)
    w, p, test = env.sim.world, env.params, ncap.TESTS[name]
    assert env.sim.collided
    # the first step at which the disc touches the front: within one step of the plan
    planned = time_to_impact(test, p, test.impact)
    assert planned - 1e-9 <= w.t <= planned + p.dt + 1e-9
    assert abs(w.ped_y - impact_y(test, p, test.impact)) <= test.target_speed * p.dt + 1e-9
    front = w.veh_s + p.front_overhang
    assert -p.ped_radius - 1e-9 <= front <= -p.ped_radius + kmh * KMH * p.dt + 1e-9


@pytest.mark.parametrize("kmh", [20, 60])
def test_the_cpla_target_is_reached_after_its_steady_walk(kmh):
    env = _constant_speed_run("CPLA-50", kmh)
    w, p = env.sim.world, env.params
    assert env.sim.collided
    walked = w.ped_x - p.ped_radius  # its back, from x = 0
    assert walked == pytest.approx(11.0, abs=1.4 * p.dt)  # 1 m accelerating, then 10 m
    assert abs(w.ped_y - p.lane_centre_y) < 1e-12 and w.ped_vy == 0.0


# -- the target ------------------------------------------------------------------------
def test_the_target_keeps_the_pedestrian_contract():
    testing.check_pedestrian_model("ncap_target")
    testing.check_pedestrian_model({"type": "ncap_target", "path": "along"})
    testing.check_batched_form("pedestrian", "ncap_target")


def test_the_target_accelerates_over_its_distance_then_holds_its_speed():
    env = crossing_v0.parallel_env(**ncap.env_kwargs("CPFA-50"), vehicle="learned", drag=0.0)
    env.reset(seed=0, options={"vehicle_speed": 30 * KMH})
    w, start = env.sim.world, env.sim.world.ped_y
    speeds = []
    while env.agents and w.t < 2.5:
        env.step({"vehicle": [-6.0]})  # the vehicle stops well before the crossing
        speeds.append(-w.ped_vy)
    target = 8 * KMH
    reached = next(n for n, v in enumerate(speeds) if v >= target - 1e-12)
    assert speeds[reached:] == pytest.approx([target] * (len(speeds) - reached), abs=1e-12)
    assert max(speeds) <= target + 1e-12 and w.ped_vx == 0.0
    distance = start - w.ped_y  # 1.5 m accelerating, then at 8 km/h
    accelerating = 2 * 1.5 / target
    assert distance == pytest.approx(1.5 + target * (w.t - accelerating), abs=target * 0.1)


def test_both_engines_run_the_grid_alike():
    for name in ("CPNA-25", "CPFA-50", "CPNCO-50", "CPLA-50"):
        kwargs = ncap.env_kwargs(name)
        params = make_params("paper", time_limit=kwargs["time_limit"])
        layers = build_layers(
            params, scenario=kwargs["scenario"], pedestrian=kwargs["pedestrian"], vehicle="oac"
        )
        speeds = ncap.TESTS[name].speeds("v4.5.1")
        scenarios = [
            layers.scenario.sample(np.random.default_rng(0), {"vehicle_speed": v * KMH})
            for v in speeds
        ]
        batched, singles = run_both_engines(params, layers, scenarios)
        for n, (metrics, world) in enumerate(singles):
            assert batched.metrics(n) == metrics, (name, speeds[n])
            assert batched.world.veh_v[n, 0] == world.veh_v


def test_a_farside_target_enters_the_conflict_area_at_the_far_edge():
    """From the far side the lane is crossed the other way: in at W + R_p, out at -R_p."""
    kwargs = ncap.env_kwargs("CPFA-50")
    result = run_episode(**kwargs, vehicle="oac", options={"vehicle_speed": 30 * KMH}, record=True)
    m, r = result.metrics, PAPER.ped_radius
    rows = {round(row["t"], 6): row["ped"][1] for row in result.trajectory}
    entry, leave = m["ped_conflict_entry_time"], m["ped_conflict_exit_time"]
    assert 0.0 < entry < leave
    assert rows[round(entry, 6)] < PAPER.lane_width + r < rows[round(entry - PAPER.dt, 6)]
    assert rows[round(leave, 6)] < -r < rows[round(leave - PAPER.dt, 6)]
    assert m["post_encroachment_time"] == pytest.approx(m["vehicle_conflict_entry_time"] - leave)


# -- the grid --------------------------------------------------------------------------
def test_colour_bands():
    assert ncap.colour(False, 0.0) == ("green", 1.0)
    assert ncap.colour(True, 1.0) == ("green", 1.0)  # touched at standstill
    assert ncap.colour(True, 0.8) == ("yellow", 0.75)
    assert ncap.colour(True, 0.75) == ("yellow", 0.75)
    assert ncap.colour(True, 0.6) == ("orange", 0.5)
    assert ncap.colour(True, 0.25) == ("brown", 0.25)
    assert ncap.colour(True, 0.1) == ("red", 0.0)


def test_a_vehicle_that_does_not_brake_hits_every_target():
    points = ncap.run_tests(ncap.tests_of("2026"), "2026", layers={"vehicle": "vkc"})
    assert len(points) == 36 and all(p.collided for p in points)
    for p in points:
        assert p.colour == "red" and p.score == 0.0 and p.error is None
        assert 0.9 * p.speed_kmh < p.impact_speed_kmh <= p.speed_kmh
        assert p.speed_reduction_kmh == pytest.approx(p.speed_kmh - p.impact_speed_kmh)


def test_an_avoided_point_is_green_with_the_full_reduction():
    (point,) = [
        p
        for p in ncap.run_tests([ncap.TESTS["CPNA-25"]], layers={"vehicle": "oac"})
        if p.speed_kmh == 20.0
    ]
    assert not point.collided and point.colour == "green" and point.score == 1.0
    assert point.impact_speed_kmh == 0.0 and point.speed_reduction_kmh == 20.0
    assert point.min_distance > 0.0


class FailsFast(ObstacleAvoidanceControl):
    """A vehicle controller that raises above 40 km/h."""

    def command(self, percept):
        if percept.desired_speed > 40 * KMH:
            raise RuntimeError("too fast for me")
        return super().command(percept)


class FailsFastPlugin:
    @hookimpl
    def register_vehicle_controllers(self, register):
        register("fails_fast", FailsFast)


def test_a_failing_point_is_recorded_and_the_grid_goes_on():
    name = plugins.register_plugin(FailsFastPlugin(), name="fails_fast_plugin")
    try:
        points = ncap.run_tests([ncap.TESTS["CPNA-75"]], layers={"vehicle": "fails_fast"})
    finally:
        plugins.unregister_plugin(name)
    failed = [p for p in points if p.error is not None]
    assert [p.speed_kmh for p in failed] == [45.0, 50.0, 55.0, 60.0]
    assert all("too fast for me" in p.error and p.colour == "failed" for p in failed)
    assert all(math.isnan(p.score) for p in failed)
    assert len(points) == 11 and all(p.error is None for p in points[:7])


def test_a_bad_grid_is_refused_before_any_test_runs():
    calls = []

    class Counting(ObstacleAvoidanceControl):
        def command(self, percept):
            calls.append(1)
            return super().command(percept)

    with pytest.raises(ValueError, match=re.escape("CPNA-50 is not a test of protocol v4.5.1")):
        ncap.run_tests([ncap.TESTS["CPNA-25"], ncap.TESTS["CPNA-50"]], "v4.5.1")
    with pytest.raises(ValueError, match=re.escape("time_limit = 5.0: each NCAP test sets")):
        ncap.run_tests([ncap.TESTS["CPNA-25"]], overrides={"time_limit": 5.0})
    with pytest.raises(ValueError, match=re.escape("protocol = '2025': expected one of")):
        ncap.env_kwargs("CPNA-25", protocol="2025")
    assert calls == []


def test_a_crossing_target_on_an_along_the_lane_start_is_refused():
    kwargs = {"scenario": "ncap_cpla_50", "pedestrian": "ncap_target", "vehicle": "learned"}
    message = "path = 'across' but the target starts inside the vehicle's lane (y = 1.6 m"
    with pytest.raises(ValueError, match=re.escape(message)):
        crossing_v0.parallel_env(**kwargs).reset(seed=0)
    with pytest.raises(ValueError, match=re.escape(message)):
        crossing_v0.batched_env(2, **kwargs).reset(seed=0)


def test_malformed_occluders_are_named():
    for box in [(1.0,), ("a", 1.0, 0.0, 1.0), 3.0]:
        with pytest.raises(ValueError, match=re.escape("occluders[0] = ")):
            Scenario(20.0, 8.0, 3.0, 1.4, occluders=(box,)).check_layout(PAPER)


def test_speeds_out_of_range_and_learned_vehicles_are_refused():
    env = crossing_v0.parallel_env(**ncap.env_kwargs("CPNA-25"), strict_options=True)
    with pytest.raises(ValueError, match=r"vehicle_speed = 30\.0 m/s: must lie in \(0, v_max\]"):
        env.reset(seed=0, options={"vehicle_speed": 30.0})
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['d_front'\]"):
        env.reset(seed=0, options={"d_front": 30.0})
    slow = ncap.TESTS["CPLA-50"]
    with pytest.raises(ValueError, match="too slow to reach the target"):
        ncap.scenario_of(slow, PAPER, 1.0, 50.0)
    with pytest.raises(ValueError, match="takes RL actions"):
        ncap.run_tests([slow], layers={"vehicle": "learned"})
    with pytest.raises(ValueError, match=re.escape("CPNA-50 is not a test of protocol v4.5.1")):
        ncap.run_tests([ncap.TESTS["CPNA-50"]], "v4.5.1")


# -- the env on every test -------------------------------------------------------------
@pytest.mark.parametrize("name", list(ncap.TESTS))
def test_every_test_is_a_pettingzoo_env(name):
    kwargs = ncap.env_kwargs(name)
    parallel_api_test(crossing_v0.parallel_env(**kwargs, vehicle="learned"), 200)
    parallel_seed_test(lambda: crossing_v0.parallel_env(**kwargs, vehicle="learned"))
    render_test(
        lambda render_mode: crossing_v0.env(render_mode=render_mode, **kwargs, vehicle="learned")
    )
