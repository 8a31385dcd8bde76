"""Information flows only through perception: what a role knows is what its layers report.

The interaction layers decide on their role's percept: the pedestrian on its gap
estimator's view of the vehicle, the vehicle on the observed pedestrian track and its
predictor's output. Swapping a perception layer changes everything the role knows.
"""

import math
import types
from typing import ClassVar

import numpy as np
import pytest

from vpi_marl import crossing_v0, hookimpl, plugins, run_episode
from vpi_marl.params import make_params
from vpi_marl.percepts import PedestrianPercept, VehicleEstimate, VehiclePercept
from vpi_marl.scenario import Scenario
from vpi_marl.simulation import Simulation, build_layers
from vpi_marl.world import World


class SeesNoVehicle:
    """A gap estimator that always reports an empty road: no vehicle near, infinite gap."""

    def __init__(self, params):
        self.far = -1e6  # [m]

    def reset(self):
        pass

    def estimate(self, world):
        return VehicleEstimate(self.far, self.far - 4.5, 0.6, 2.6, 0.0, 0.0, math.inf)


class SeesPedestrianInLane:
    """A predictor that always predicts the pedestrian standing in the middle of the lane."""

    def __init__(self, params):
        self.y = 0.5 * params.lane_width

    def reset(self):
        pass

    def predict(self, history, horizon, dt):
        out = np.zeros((horizon, 4))
        out[:, 0] = history[-1, 0]
        out[:, 1] = self.y
        return out


class Spy:
    """Wraps an interaction layer and records the type of everything it is given."""

    seen: ClassVar[list[type]] = []

    def __init__(self, inner):
        self.inner = inner

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def _record(self, *args):
        Spy.seen.extend(type(a) for a in args)

    def reset(self, percept):
        self._record(percept)
        self.inner.reset(percept)

    def force(self, percept):
        self._record(percept)
        return self.inner.force(percept)

    def command(self, percept):
        self._record(percept)
        return self.inner.command(percept)


@hookimpl
def register_gap_estimators(register):
    register("test_sees_no_vehicle", SeesNoVehicle)


@hookimpl
def register_predictors(register):
    register("test_sees_pedestrian_in_lane", SeesPedestrianInLane)


@pytest.fixture(scope="module")
def perception_layers():
    name = plugins.register_plugin(
        types.SimpleNamespace(
            register_gap_estimators=register_gap_estimators,
            register_predictors=register_predictors,
        ),
        name="test_perception_layers",
    )
    try:
        yield
    finally:
        plugins.unregister_plugin(name)


@pytest.mark.parametrize("preset", ["paper", "reference"])
@pytest.mark.parametrize(
    ("d_front", "speed"), [(11.5, 10.0), (16.5, 2.0), (5.0, 2.0), (36.5, 10.0)]
)
def test_a_pedestrian_that_sees_no_vehicle_crosses_at_once(
    perception_layers, preset, d_front, speed
):
    # tau_gap = 50 s: with true perception it would never accept a gap
    options = {"d_front": d_front, "vehicle_speed": speed, "gap_threshold": 50.0}
    seeing = run_episode(preset, vehicle="vkc", options=options, record=True)
    blind = run_episode(
        preset,
        vehicle="vkc",
        gap_estimator="test_sees_no_vehicle",
        options=options,
        record=True,
    )
    states = [row["ped_state"] for row in blind.trajectory]
    first_wait = states.index("wait")
    assert states[first_wait + 1] == "cross"  # one step in the waiting area, then it goes
    assert blind.metrics["waiting_time"] == pytest.approx(0.1)
    assert blind.metrics["accepted_gap"] == math.inf
    # seeing the vehicle, it waits for it to pass (or to the end of the episode)
    assert seeing.metrics["waiting_time"] > 0.1 + 1e-9
    assert seeing.metrics["first_through"] in ("vehicle", None)


@pytest.mark.parametrize("preset", ["paper", "reference"])
def test_oac_stops_for_a_predictor_that_sees_the_pedestrian_in_the_lane(perception_layers, preset):
    # the real pedestrian waits at the kerb (tau_gap huge) until the vehicle has stopped
    options = {"d_front": 36.5, "vehicle_speed": 10.0, "gap_threshold": 1e6}
    result = run_episode(
        preset,
        vehicle="oac",
        predictor="test_sees_pedestrian_in_lane",
        options=options,
        record=True,
    )
    rows = result.trajectory
    assert not result.metrics["collided"]
    assert result.metrics["min_vehicle_speed"] < 0.05
    assert max(row["veh"][0] for row in rows) + 3.5 < 0.0  # stopped before the line
    stop = next(k for k, row in enumerate(rows) if row["veh"][1] < 0.05)
    assert all(row["ped"][1] < 0.0 for row in rows[: stop + 1])  # for the prediction alone


def test_interaction_layers_receive_percepts_never_the_world():
    params = make_params()
    layers = build_layers(params, vehicle="mpc")
    layers = layers.replaced({}, pedestrian=Spy(layers.pedestrian), vehicle=Spy(layers.vehicle))
    Spy.seen = []
    sim = Simulation(params, layers)
    sim.reset(Scenario(16.5, 10.0, 4.27, 1.59))
    sim.run()
    assert set(Spy.seen) == {PedestrianPercept, VehiclePercept}
    assert World not in Spy.seen
    percept = sim.vehicle_percept
    assert not any(isinstance(getattr(percept, name), World) for name in percept.__slots__)


def test_the_learned_pedestrian_observes_what_its_gap_estimator_reports(perception_layers):
    env = crossing_v0.parallel_env(vehicle="vkc", gap_estimator="test_sees_no_vehicle")
    obs, infos = env.reset(seed=0, options={"d_front": 11.5, "vehicle_speed": 10.0})
    x = obs["pedestrian"][0]
    assert obs["pedestrian"][5] == pytest.approx(-1e6 - x)  # front bumper minus own x
    assert obs["pedestrian"][7] == 0.0 and obs["pedestrian"][9] == 100.0  # stopped, inf gap
    assert infos["pedestrian"]["gap"] == math.inf
    assert env.state()[6] == pytest.approx(11.5)  # the critic's global state is the truth
