"""The batched engine against the single-episode engine: the same episodes, bit for bit."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from vpi_marl.batched.adapter import PerEpisodeAdapterWarning
from vpi_marl.batched.engine import BatchedSimulation
from vpi_marl.batched.state import PEDESTRIAN_FIELDS, VEHICLE_FIELDS, BatchedWorld, set_rows
from vpi_marl.params import make_params
from vpi_marl.scenario import sample_scenario
from vpi_marl.simulation import Simulation, build_layers

STATE = ("ped_x", "ped_y", "ped_vx", "ped_vy", "veh_s", "veh_v", "veh_u")


def single_episode(params, specs, seed):
    """The single engine's states after each step and its metrics, for episode ``seed``."""
    sim = Simulation(params, build_layers(params, **specs))
    rng = np.random.default_rng(seed)
    sim.reset(sample_scenario(params, rng), rng)
    states = []
    while sim.world.k < params.n_steps:
        collided = sim.step()
        states.append([getattr(sim.world, name) for name in STATE])
        if collided:
            break
    return np.array(states), sim.metrics()


def batched_episodes(params, specs, seeds, num_envs):
    """Run ``seeds`` through a batched engine of ``num_envs`` rows, starting each
    episode in the first free row; the states after each step and the metrics."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PerEpisodeAdapterWarning)
        sim = BatchedSimulation(params, build_layers(params, **specs), num_envs)
    queue = list(enumerate(seeds))
    owner = [None] * num_envs
    states = {n: [] for n in range(len(seeds))}
    metrics = {}

    def start(rows):
        started = []
        for row in rows:
            if queue:
                n, seed = queue.pop(0)
                owner[row] = n
                started.append((row, n, seed))
        if started:
            rngs = [np.random.default_rng(seed) for _, _, seed in started]
            scenarios = [sample_scenario(params, rng) for rng in rngs]
            sim.reset([row for row, _, _ in started], scenarios, rngs)

    start(range(num_envs))
    while sim.running.any():
        was = np.flatnonzero(sim.running)
        sim.step()
        for row in was:
            states[owner[row]].append([float(getattr(sim.world, f)[row, 0]) for f in STATE])
        ended = [row for row in was if not sim.running[row]]
        for row in ended:
            metrics[owner[row]] = sim.metrics(row)
        start(ended)
    return {n: np.array(s) for n, s in states.items()}, metrics


#: Every combination of the built-in simulated layers, in both presets.
CASES = [
    (preset, {"vehicle": vehicle, "predictor": predictor})
    for preset in ("paper", "reference")
    for vehicle in ("vkc", "oac", "mpc")
    for predictor in ("constant_velocity", "kalman")
]


@pytest.mark.parametrize(("preset", "specs"), CASES)
def test_every_episode_equals_the_single_engines(preset, specs):
    params = make_params(preset)
    seeds = [[11, n] for n in range(12 if specs["vehicle"] == "mpc" else 40)]
    states, metrics = batched_episodes(params, specs, seeds, num_envs=5)
    for n, seed in enumerate(seeds):
        expected_states, expected_metrics = single_episode(params, specs, seed)
        assert states[n].shape == expected_states.shape
        np.testing.assert_allclose(states[n], expected_states, rtol=0, atol=1e-9)
        assert metrics[n] == expected_metrics


def test_a_batch_mixes_episodes_that_end_at_different_steps():
    params = make_params("paper")
    seeds = [[11, n] for n in range(40)]
    states, metrics = batched_episodes(params, {"vehicle": "vkc"}, seeds, num_envs=16)
    assert {len(s) for s in states.values()} != {params.n_steps}
    assert {m["collided"] for m in metrics.values()} == {True, False}
    for n in (0, 39):
        assert metrics[n] == single_episode(params, {"vehicle": "vkc"}, seeds[n])[1]


def test_an_episode_does_not_depend_on_the_batch_size():
    params = make_params("paper")
    seeds = [[5, n] for n in range(9)]
    one = batched_episodes(params, {}, seeds, num_envs=1)
    four = batched_episodes(params, {}, seeds, num_envs=4)
    for n in range(len(seeds)):
        np.testing.assert_array_equal(one[0][n], four[0][n])
        assert one[1][n] == four[1][n]


def test_the_per_episode_adapter_runs_a_layer_without_a_batched_form():
    from vpi_marl.layers.time_gap import TimeGapEstimator

    class PlainEstimator(TimeGapEstimator):
        batched = None  # only the per-episode protocol

    params = make_params("paper")
    layers = build_layers(params)
    layers = layers.replaced({"gap_estimator": "plain"}, gap_estimator=PlainEstimator(params))
    with pytest.warns(PerEpisodeAdapterWarning, match="gap_estimator = 'plain'"):
        sim = BatchedSimulation(params, layers, 3)
    rngs = [np.random.default_rng([3, n]) for n in range(3)]
    sim.reset(range(3), [sample_scenario(params, rng) for rng in rngs], rngs)
    while sim.running.any():
        sim.step()
    for n in range(3):
        expected = single_episode(params, {}, [3, n])[1]
        assert sim.metrics(n) == {**expected, "gap_estimator_layer": "plain"}


@pytest.mark.parametrize("num_envs", [0, -1, 1.5, True, "4"])
def test_a_batch_size_below_one_is_refused(num_envs):
    params = make_params("paper")
    with pytest.raises(ValueError, match="num_envs"):
        BatchedSimulation(params, build_layers(params), num_envs)


def test_reset_refuses_rows_out_of_range_and_mismatched_lists():
    params = make_params("paper")
    sim = BatchedSimulation(params, build_layers(params), 2)
    rng = np.random.default_rng(0)
    scenario = sample_scenario(params, rng)
    with pytest.raises(ValueError, match=r"outside 0\.\.1"):
        sim.reset([2], [scenario], [rng])
    with pytest.raises(ValueError, match="one of each per row"):
        sim.reset([0, 1], [scenario], [rng])
    with pytest.raises(ValueError, match="repeat"):
        sim.reset([1, 1], [scenario, scenario], [rng, rng])


def test_a_world_of_rows_is_a_copy_of_those_rows():
    world = BatchedWorld.zeros(make_params("paper"), 4)
    rng = np.random.default_rng(0)
    fields = ("t", "k", *PEDESTRIAN_FIELDS, *VEHICLE_FIELDS)
    for name in fields:
        setattr(world, name, rng.normal(size=getattr(world, name).shape))
    rows = np.array([3, 0])
    taken = world.take(rows)
    for name in fields:
        np.testing.assert_array_equal(getattr(taken, name), getattr(world, name)[rows])
    taken.ped_x[:] = 7.0
    assert (world.ped_x != 7.0).all()


def test_set_rows_writes_the_rows_of_a_column():
    table = np.zeros((4, 3))
    expected = table.copy()
    rows = np.array([2, 0])
    set_rows(table[:, 1:2], rows, np.array([[5.0], [6.0]]))  # a view that is not contiguous
    expected[rows, 1:2] = [[5.0], [6.0]]
    np.testing.assert_array_equal(table, expected)
    set_rows(table[:, 2:], rows, 1.5)
    expected[rows, 2:] = 1.5
    np.testing.assert_array_equal(table, expected)
    set_rows(table[:, :2], rows, np.array([[1.0, 2.0], [3.0, 4.0]]))  # not (B, 1)
    expected[rows, :2] = [[1.0, 2.0], [3.0, 4.0]]
    np.testing.assert_array_equal(table, expected)


@pytest.mark.parametrize("preset", ["paper", "reference"])
def test_an_ended_episode_stays_as_it_ended_while_the_others_run(preset):
    params = make_params(preset)
    sim = BatchedSimulation(params, build_layers(params, vehicle="oac"), 2)
    rngs = [np.random.default_rng([17, n]) for n in range(2)]
    sim.reset([0], [sample_scenario(params, rngs[0])], [rngs[0]])
    for _ in range(50):
        sim.step()
    sim.reset([1], [sample_scenario(params, rngs[1])], [rngs[1]])
    while sim.running[0]:
        sim.step()
    ended = sim.metrics(0), [value[0] for value in sim.status()], sim.pedestrian.phase[0, 0]
    while sim.running.any():
        sim.step()
    assert sim.metrics(0) == ended[0]
    assert [value[0] for value in sim.status()] == ended[1]
    assert sim.pedestrian.phase[0, 0] == ended[2]
    assert sim.metrics(0) == single_episode(params, {"vehicle": "oac"}, [17, 0])[1]


class InPlaceMotion:
    """A built-in motion layer's batched form, writing into the world's arrays instead."""

    def __init__(self, layer, fields):
        self.layer, self.fields = layer, fields
        self.reset = layer.reset
        self.limit = getattr(layer, "limit", None)

    def advance(self, world, *inputs):
        arrays = [getattr(world, name) for name in self.fields]
        self.layer.advance(world, *inputs)
        for name, array in zip(self.fields, arrays, strict=True):
            array[...] = getattr(world, name)
            setattr(world, name, array)


def test_ended_episodes_stay_as_they_ended_under_a_motion_layer_that_writes_in_place():
    # a plugin's motion layer may change the world's arrays in place rather than assign
    # new ones (the built-ins): the same episodes, ended rows untouched
    params = make_params("paper")
    sims = [BatchedSimulation(params, build_layers(params, vehicle="oac"), 3) for _ in range(2)]
    batched = sims[1].batched
    batched["pedestrian_dynamics"] = InPlaceMotion(batched["pedestrian_dynamics"], STATE[:4])
    batched["vehicle_dynamics"] = InPlaceMotion(batched["vehicle_dynamics"], STATE[4:])
    for sim in sims:
        rngs = [np.random.default_rng([23, n]) for n in range(3)]
        sim.reset(range(3), [sample_scenario(params, rng) for rng in rngs], rngs)
        sim.running[1] = False  # ended before it moves
    while sims[0].running.any():
        for sim in sims:
            sim.step()
        states = [np.hstack([getattr(sim.world, name) for name in STATE]) for sim in sims]
        np.testing.assert_array_equal(states[0], states[1])
        assert (sims[0].running == sims[1].running).all()
    rng = np.random.default_rng([23, 1])
    start = BatchedSimulation(params, build_layers(params, vehicle="oac"), 1)
    start.reset([0], [sample_scenario(params, rng)], [rng])
    for name in STATE:
        assert getattr(sims[1].world, name)[1, 0] == getattr(start.world, name)[0, 0]
