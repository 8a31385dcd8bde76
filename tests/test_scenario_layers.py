"""The scenario kind: the paper's crossing as the default layer, third-party scenarios."""

from __future__ import annotations

import re

import numpy as np
import pytest

from vpi_marl import crossing_v0, hookimpl, plugins, registry, run_episode, testing
from vpi_marl.batched.engine import BatchedSimulation
from vpi_marl.layers.scenarios import PaperCrossing
from vpi_marl.params import make_params
from vpi_marl.scenario import OPTION_KEYS, Scenario, sample_scenario
from vpi_marl.simulation import Simulation, build_layers


@pytest.mark.parametrize("name", sorted(registry.layers()["scenario"]))
def test_every_registered_scenario_keeps_the_contract(name):
    testing.check_scenario(name, episodes=2)


def test_the_default_scenario_is_the_paper_draw_itself():
    params = make_params("paper")
    layer = build_layers(params).scenario
    assert isinstance(layer, PaperCrossing) and layer.option_keys == OPTION_KEYS
    for seed in range(5):
        assert layer.sample(np.random.default_rng(seed), {}) == sample_scenario(
            params, np.random.default_rng(seed)
        )
    fixed = {"d_front": 11.5, "vehicle_speed": 4.0}
    assert layer.sample(np.random.default_rng(0), fixed) == sample_scenario(
        params, np.random.default_rng(0), fixed
    )


def test_naming_the_default_scenario_changes_nothing():
    a = run_episode(seed=4, record=True)
    b = run_episode(seed=4, scenario="paper_crossing", record=True)
    assert a.trajectory == b.trajectory
    assert a.metrics == b.metrics and b.metrics["scenario_layer"] == "paper_crossing"


def test_a_start_elsewhere_reaches_both_engines():
    params = make_params("paper")
    scenario = Scenario(20.0, 8.0, 3.0, 1.3, ped_start=(1.5, -3.0), ped_velocity=(0.2, 0.9))
    layers = build_layers(params)
    single = Simulation(params, layers)
    single.reset(scenario)
    w = single.world
    assert (w.ped_x, w.ped_y, w.ped_vx, w.ped_vy) == (1.5, -3.0, 0.2, 0.9)
    batched = BatchedSimulation(params, layers, 2)
    batched.reset(np.arange(2), [Scenario(20.0, 8.0, 3.0, 1.3), scenario], [None, None])
    b = batched.world
    assert (b.ped_x[1, 0], b.ped_y[1, 0], b.ped_vx[1, 0], b.ped_vy[1, 0]) == (1.5, -3.0, 0.2, 0.9)
    assert (b.ped_x[0, 0], b.ped_y[0, 0], b.ped_vx[0, 0], b.ped_vy[0, 0]) == (
        0.0,
        params.ped_start_y,
        0.0,
        1.3,
    )


class FixedStart:
    """A third-party scenario: always the same start, a speed option."""

    option_keys = ("vehicle_speed",)

    def __init__(self, params):
        self.params = params

    def sample(self, rng, options):
        unknown = set(options) - set(self.option_keys)
        if unknown:
            raise ValueError(f"unknown option(s) {sorted(unknown)}")
        speed = options.get("vehicle_speed", 6.0)
        return Scenario(15.0, speed, float(rng.normal(3.0, 0.5)), 1.4)


class FixedStartPlugin:
    @hookimpl
    def register_scenarios(self, register):
        register("fixed_start", FixedStart)


@pytest.fixture
def fixed_start():
    name = plugins.register_plugin(FixedStartPlugin(), name="fixed_start_plugin")
    yield "fixed_start"
    plugins.unregister_plugin(name)


def test_a_plugin_scenario_drives_the_env_and_its_options(fixed_start):
    testing.check_scenario(FixedStart)
    env = crossing_v0.parallel_env(scenario=fixed_start, strict_options=True)
    env.reset(seed=0, options={"vehicle_speed": 4.0})
    assert env.sim.scenario.vehicle_speed == 4.0 and env.sim.scenario.d_front == 15.0
    with pytest.raises(ValueError, match="unknown option"):
        env.reset(seed=0, options={"d_front": 4.0})
    loose = crossing_v0.parallel_env(scenario=fixed_start)
    with pytest.warns(UserWarning, match=r"ignoring unknown option\(s\) \['d_front'\]; valid "):
        loose.reset(seed=0, options={"d_front": 4.0})
    batched = crossing_v0.batched_env(3, scenario=fixed_start)
    batched.reset(seed=0, options={"vehicle_speed": 5.0})
    assert np.all(batched.infos()["vehicle_speed"] == 5.0)


class Broken:
    """Scenarios that break the contract, one way each."""

    option_keys = ("vehicle_speed",)

    def __init__(self, params, fault):
        self.params, self.fault = params, fault

    def sample(self, rng, options):
        if self.fault == "global":
            np.random.random()  # noqa: NPY002
        if self.fault == "lenient":
            return Scenario(15.0, 6.0, 3.0, 1.4)
        if set(options) - set(self.option_keys):
            raise ValueError("unknown option")
        if self.fault == "speed":
            return Scenario(15.0, 99.0, 3.0, 1.4)
        if self.fault == "nan":
            return Scenario(15.0, 6.0, float("nan"), 1.4)
        if self.fault == "ignores":
            return Scenario(15.0, 6.0, 3.0, 1.4)
        return "no scenario"


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        ("global", "numpy's global random state"),
        ("lenient", "did not raise ValueError"),
        ("speed", "vehicle_speed = 99.0; expected within [v_min, v_max]"),
        ("nan", "gap_threshold"),
        ("ignores", "sample(options={'vehicle_speed': 6.0}) gave vehicle_speed"),
        ("type", "expected a vpi_marl.scenario.Scenario"),
    ],
)
def test_the_scenario_check_names_what_is_wrong(fault, message):
    layer = Broken(make_params("paper"), fault)
    if fault == "ignores":  # fixing the speed to a value it does not draw
        layer.sample = lambda rng, options, inner=layer.sample: (
            inner(rng, options)
            if not options
            else Scenario(15.0, options["vehicle_speed"] + 1.0, 3.0, 1.4)
        )
    with pytest.raises(AssertionError, match=re.escape(message)):
        testing.check_scenario(layer)
