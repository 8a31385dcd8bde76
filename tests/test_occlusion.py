"""Occluders: the line of sight, the vehicle's track behind parked cars, in both engines."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from tests.helpers import run_both_engines
from vpi_marl import crossing_v0, ncap
from vpi_marl.batched.adapter import PerEpisodeAdapterWarning
from vpi_marl.batched.engine import BatchedSimulation
from vpi_marl.geometry import sight_blocked
from vpi_marl.ncap.protocol import KMH, parked_cars
from vpi_marl.observations import UNSEEN_PEDESTRIAN, Observer
from vpi_marl.obstruction import ObstructionTest
from vpi_marl.params import make_params
from vpi_marl.rendering import OCCLUDER, Renderer
from vpi_marl.scenario import Scenario
from vpi_marl.simulation import Simulation, build_layers

PAPER = make_params("paper")
BOX = np.array([[[-2.0, 2.0, -1.0, 1.0]]])  # a 4 x 2 m box around the origin


def _blocked(x0, y0, x1, y1, boxes=BOX):
    return bool(sight_blocked(*(np.array([v], dtype=float) for v in (x0, y0, x1, y1)), boxes)[0])


@pytest.mark.parametrize(
    ("segment", "blocked"),
    [
        ((-5.0, 0.0, 5.0, 0.0), True),  # straight through
        ((-5.0, 3.0, 5.0, 3.0), False),  # passes above
        ((-5.0, 1.0, 5.0, 1.0), False),  # along the top edge: touching is not blocking
        ((-5.0, -3.0, 5.0, 3.0), True),  # diagonally through the centre
        ((-5.0, 0.0, -3.0, 0.0), False),  # stops short of it
        ((0.0, 5.0, 0.0, -5.0), True),  # vertical, through it
        ((3.0, 5.0, 3.0, -5.0), False),  # vertical, beside it
        ((0.0, 0.0, 5.0, 5.0), True),  # starts inside it
    ],
)
def test_the_line_of_sight_is_clipped_against_each_box(segment, blocked):
    assert _blocked(*segment) is blocked
    assert _blocked(*segment, boxes=np.full((1, 1, 4), np.nan)) is False  # no box
    two = np.concatenate((np.full((1, 1, 4), np.nan), BOX), axis=1)
    assert _blocked(*segment, boxes=two) is blocked


def test_cpnco_parks_the_cars_as_the_encoding_does():
    small, large = parked_cars(PAPER)
    side = PAPER.lane_centre_y - 0.5 * PAPER.vehicle_width  # the vehicle's right side
    assert side - large[3] == pytest.approx(1.0)  # 1 m between the sides
    assert small[1] == pytest.approx(-0.149 - 1.0)  # 1 m before the child's face
    assert small[0] - large[1] == pytest.approx(1.0)  # 1 m between the bumpers
    assert (small[1] - small[0], large[1] - large[0]) == pytest.approx((4.316, 4.418))
    assert (small[3] - small[2], large[3] - large[2]) == pytest.approx((1.79, 1.82))


def _cpnco(kmh):
    kwargs = ncap.env_kwargs("CPNCO-50")
    env = crossing_v0.parallel_env(**kwargs, vehicle="learned", drag=0.0)
    env.reset(seed=0, options={"vehicle_speed": kmh * KMH})
    return env


def test_the_child_is_not_perceived_until_it_leaves_the_cars_behind():
    env = _cpnco(40)
    track, world = env.sim.track, env.sim.world
    assert not track.all_seen and track.length == 0 and math.isnan(track.x)
    hidden = 0
    while not track.all_seen:
        observation = env.step({"vehicle": [0.0]})[0]["vehicle"]
        hidden += 1
        if not track.all_seen:  # the vehicle observes a far pedestrian off the road
            assert tuple(observation[4:8]) == UNSEEN_PEDESTRIAN and observation[8] == 0.0
    assert 10 < hidden < 30  # walking for 1-3 s behind the cars
    assert track.length == 1 and track.x == world.ped_x and track.y == world.ped_y
    assert world.ped_y > -0.5  # at the small car's inner side
    env.step({"vehicle": [0.0]})
    assert track.length == 2  # from then on, every step


def _cpnco_layers(vehicle):
    kwargs = ncap.env_kwargs("CPNCO-50")
    params = make_params("paper", time_limit=kwargs["time_limit"])
    specs = {kind: kwargs[kind] for kind in ("scenario", "pedestrian")}
    return params, build_layers(params, **specs, vehicle=vehicle)


def test_a_controller_brakes_for_the_child_only_once_it_is_seen():
    params, layers = _cpnco_layers("oac")
    sim = Simulation(params, layers)
    sim.reset(layers.scenario.sample(np.random.default_rng(0), {"vehicle_speed": 50 * KMH}))
    while not sim.track.all_seen:
        sim.step()
        if not sim.track.all_seen:
            assert sim.world.veh_u >= 0.0  # cruising: nothing perceived ahead
    sim.run()
    assert sim.metrics()["max_abs_accel"] > 5.0  # then it brakes hard


def test_both_engines_hide_and_find_the_child_alike():
    params, layers = _cpnco_layers("oac")
    scenarios = [
        layers.scenario.sample(np.random.default_rng(0), {"vehicle_speed": v * KMH})
        for v in (20, 40, 60)
    ]
    # a row of the paper's crossing between them: its pedestrian is seen at once
    scenarios.insert(1, Scenario(16.5, 10.0, 4.27, 1.59))
    batched = BatchedSimulation(params, layers, len(scenarios))
    batched.reset(np.arange(len(scenarios)), scenarios, [None] * len(scenarios))
    singles = []
    for scenario in scenarios:  # each with layers of its own: they step in turn
        sim = Simulation(params, _cpnco_layers("oac")[1])
        sim.reset(scenario)
        singles.append(sim)
    assert batched.track.waiting.tolist() == [True, False, True, True]
    while batched.running.any():
        batched.step()
        for n, sim in enumerate(singles):
            if not sim.collided and sim.world.k < params.n_steps:
                sim.step()
            assert batched.track.length[n] == sim.track.length, (n, sim.world.k)
            x = batched.track.x[n, 0]
            assert x == sim.track.x or (math.isnan(x) and math.isnan(sim.track.x))
    for n, sim in enumerate(singles):
        assert batched.metrics(n) == sim.metrics()


def test_a_start_inside_an_occluder_or_the_vehicle_is_refused():
    with pytest.raises(ValueError, match=re.escape("starts inside occluders[0]")):
        Scenario(20.0, 8.0, 3.0, 1.4, occluders=((-1.0, 1.0, -3.0, -1.5),)).check_layout(PAPER)
    with pytest.raises(ValueError, match=re.escape("starts inside the vehicle")):
        Scenario(20.0, 8.0, 3.0, 1.4, ped_start=(-21.0, 1.6)).check_layout(PAPER)
    with pytest.raises(ValueError, match=re.escape("occluders[0] = (1.0, 0.0, 0.0, 1.0)")):
        Scenario(20.0, 8.0, 3.0, 1.4, occluders=((1.0, 0.0, 0.0, 1.0),)).check_layout(PAPER)
    with pytest.raises(ValueError, match="expected finite"):
        Scenario(20.0, 8.0, 3.0, 1.4, occluders=((0.0, math.inf, 0.0, 1.0),)).check_layout(PAPER)


class SeesOnlyWhatIsPerceived:
    """A per-episode controller (no batched form): brakes for what the feed shows."""

    def __init__(self, params):
        self.obstruction = ObstructionTest(params)
        self.observer = Observer(params)

    def reset(self, percept):
        """Nothing to forget."""

    def command(self, percept):
        feed = percept.pedestrian
        values = self.observer.vehicle(percept)
        assert all(math.isfinite(v) for v in values)  # no NaN reaches an observation
        if not feed.all_seen:
            assert math.isnan(feed.x) and np.isnan(feed.current()).all()
        return -2.0 if self.obstruction.first(feed) is not None else 0.5


def test_a_per_episode_vehicle_layer_sees_the_same_hidden_child_in_both_engines():
    params, layers = _cpnco_layers("oac")
    layers = layers.replaced({"vehicle": "sees_only"}, vehicle=SeesOnlyWhatIsPerceived(params))
    scenarios = [
        layers.scenario.sample(np.random.default_rng(0), {"vehicle_speed": v * KMH})
        for v in (20, 40)
    ]
    factories = {"vehicle": lambda: SeesOnlyWhatIsPerceived(params)}
    with pytest.warns(PerEpisodeAdapterWarning):
        batched, singles = run_both_engines(params, layers, scenarios, factories)
    for n, (metrics, _) in enumerate(singles):
        assert batched.metrics(n) == metrics


def test_both_engines_refuse_a_start_inside_an_occluder_before_anything_changes():
    params, layers = _cpnco_layers("oac")
    inside = Scenario(20.0, 8.0, 3.0, 1.4, occluders=((-1.0, 1.0, -3.0, -1.5),))
    with pytest.raises(ValueError, match=re.escape("starts inside occluders[0]")):
        Simulation(params, layers).reset(inside)
    batched = BatchedSimulation(params, layers, 2)
    fine = Scenario(16.5, 10.0, 4.27, 1.59)
    batched.reset(np.arange(2), [fine, fine], [None, None])
    before = batched.world.veh_s.copy()
    with pytest.raises(ValueError, match=re.escape("reset of row 1: ped_start = (0.0, -2.0)")):
        batched.reset(np.arange(2), [fine, inside], [None, None])
    assert np.array_equal(batched.world.veh_s, before)


def test_the_frames_draw_the_parked_cars():
    env = crossing_v0.parallel_env(
        **ncap.env_kwargs("CPNCO-50"), vehicle="learned", render_mode="rgb_array"
    )
    env.reset(seed=0, options={"vehicle_speed": 30 * KMH})
    frame = env.render()
    renderer = Renderer(env.params)
    small = parked_cars(env.params)[0]
    row, col = renderer.pixel(0.5 * (small[0] + small[1]), 0.5 * (small[2] + small[3]))
    assert tuple(frame[row, col]) == OCCLUDER
    plain = crossing_v0.parallel_env(render_mode="rgb_array")
    plain.reset(seed=0)
    assert not (plain.render() == np.array(OCCLUDER, dtype=np.uint8)).all(axis=-1).any()
