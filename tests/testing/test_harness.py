"""vpi_marl.testing: the table of checks, the ways to give a layer, the rules all kinds share."""

from __future__ import annotations

import functools
import math
import random
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
import pytest

from tests.testing.common import built_ins, registered
from vpi_marl import protocols, registry, testing
from vpi_marl.kinds import KIND_NAMES, KINDS
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.layers.controllers import ObstacleAvoidanceControl
from vpi_marl.layers.kalman import KalmanPredictor, KalmanSettings
from vpi_marl.layers.learned import (
    LearnedGapEstimator,
    LearnedPedestrian,
    LearnedPedestrianMotion,
    LearnedPredictor,
    LearnedVehicle,
    LearnedVehicleMotion,
)
from vpi_marl.layers.pedestrian_motion import PointMassPedestrian
from vpi_marl.layers.time_gap import TimeGapEstimator
from vpi_marl.params import Params, make_params
from vpi_marl.percepts import PedestrianPercept, VehiclePercept
from vpi_marl.phases import Phase
from vpi_marl.settings import Settings, setting
from vpi_marl.specs import LayerSpec
from vpi_marl.testing import harness
from vpi_marl.world import World


# -- the table of checks ------------------------------------------------------------------
def test_every_kind_has_its_check() -> None:
    assert list(testing.CHECKS) == list(KIND_NAMES)
    for kind in KINDS:
        assert testing.CHECKS[kind.name] is getattr(testing, kind.check), kind.name
        assert kind.check in testing.__all__


def test_every_built_in_layer_is_checked_but_the_trained_policy() -> None:
    # The trained policies need a checkpoint (a required setting): they are left out
    # (crowd_policy of either role, which drives crowds only, is checked in
    # tests/test_crowd_policy.py).
    left_out = [
        (kind, name)
        for kind in KIND_NAMES
        for name in registry.names(kind)
        if name not in built_ins(kind)
    ]
    assert left_out == [
        ("pedestrian", "crowd_policy"),
        ("pedestrian", "policy"),
        ("vehicle", "crowd_policy"),
        ("vehicle", "policy"),
    ]
    assert all(built_ins(kind) for kind in KIND_NAMES)


def test_required_members_come_from_the_protocols() -> None:
    assert testing.REQUIRED_METHODS["predictor"] == ("reset", "predict")
    assert testing.REQUIRED_METHODS["vehicle_dynamics"] == ("reset", "limit", "advance")
    assert testing.REQUIRED_METHODS["pedestrian"] == ("reset", "force")
    assert testing.REQUIRED_ATTRIBUTES["pedestrian"] == ("phase",)
    assert set(testing.REQUIRED_METHODS) == set(KIND_NAMES)
    assert {kind for kind, yes in harness.RECEIVES_WORLD.items() if not yes} == {
        "predictor",
        "pedestrian",
        "vehicle",
        "scenario",
    }


def test_check_layer_runs_the_check_of_the_kind(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[Any, ...]] = []
    monkeypatch.setitem(
        testing.CHECKS, "predictor", lambda *args, **kwargs: calls.append((args, kwargs))
    )
    testing.check_layer("predictor", "kalman", "reference", episodes=2, seed=4)
    assert calls == [(("kalman", "reference"), {"episodes": 2, "seed": 4, "settings": None})]
    with pytest.raises(ValueError, match=r"kind = 'wheel': expected one of \['gap_estimator'"):
        testing.check_layer("wheel", "x")


# -- the ways to give a layer ---------------------------------------------------------------
def test_accepts_a_class_a_partial_an_object_a_name_and_specs() -> None:
    testing.check_predictor(ConstantVelocityPredictor)
    testing.check_predictor(functools.partial(ConstantVelocityPredictor))
    testing.check_predictor(ConstantVelocityPredictor(), make_params("reference"))
    testing.check_predictor("constant_velocity", episodes=1)
    testing.check_predictor({"type": "kalman", "sigma_a": 0.5}, episodes=1)
    testing.check_layer("predictor", LayerSpec.of("predictor", "kalman"), episodes=1)


def test_bad_arguments_are_value_and_type_errors() -> None:
    with pytest.raises(ValueError, match="episodes = 0"):
        testing.check_predictor("constant_velocity", episodes=0)
    with pytest.raises(ValueError, match="episodes = True"):
        testing.check_predictor("constant_velocity", episodes=True)
    with pytest.raises(ValueError, match="not registered"):
        testing.check_predictor("no_such_predictor")
    with pytest.raises(TypeError, match="expected a registered predictor name, a spec"):
        testing.check_predictor(42)
    with pytest.raises(ValueError, match="preset"):
        testing.check_predictor("constant_velocity", "no_such_preset")
    with pytest.raises(ValueError, match=r"unknown setting\(s\) \['sigma'\]"):
        testing.check_predictor({"type": "kalman", "sigma": 0.5})
    with pytest.raises(ValueError, match=r"sigma_a = -1\.0: must be > 0"):
        testing.check_predictor({"type": "kalman", "sigma_a": -1.0})
    with pytest.raises(ValueError, match="takes no settings"):
        testing.check_predictor({"type": "constant_velocity", "noise": 1.0})


def test_a_layer_with_required_settings_needs_them() -> None:
    with pytest.raises(ValueError, match="checkpoint is required"):
        testing.check_layer("vehicle", "policy")
    with pytest.raises(ValueError, match="checkpoint is required"):
        testing.check_pedestrian_model("policy")


def test_settings_go_in_the_spec_for_names_and_nowhere_for_objects() -> None:
    with pytest.raises(ValueError, match="takes its settings in the spec"):
        testing.check_predictor("kalman", settings=KalmanSettings())
    with pytest.raises(ValueError, match="already built"):
        testing.check_predictor(KalmanPredictor(), settings=KalmanSettings())
    with pytest.raises(TypeError, match=r"expected a vpi_marl\.settings\.Settings class"):
        testing.check_predictor(KalmanPredictor, settings={"sigma_a": 0.5})


@dataclass(frozen=True)
class ShiftSettings(Settings):
    """A predictor's offset (only for these tests)."""

    shift: float = setting(0.0, "m", "added to the predicted x", ge=0.0)


class ShiftedPredictor(ConstantVelocityPredictor):
    """A layer whose factory signature is (params, settings), as the host calls it."""

    def __init__(self, params: Params, settings: ShiftSettings) -> None:
        super().__init__(params)
        self.shift = settings.shift

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        out = super().predict(history, horizon, dt)
        out[:, 0] += self.shift
        return out


def test_a_factory_with_settings_is_called_with_them() -> None:
    testing.check_predictor(ShiftedPredictor, settings=ShiftSettings(shift=0.5), episodes=1)
    testing.check_predictor(ShiftedPredictor, settings=ShiftSettings, episodes=1)
    testing.check_predictor(KalmanPredictor, settings=KalmanSettings(sigma_a=0.5), episodes=1)
    with pytest.raises(AssertionError, match=r"factory\(params\) raised TypeError.*pass settings="):
        testing.check_predictor(ShiftedPredictor)


def test_a_factory_registered_with_settings_gets_their_defaults() -> None:
    with registered("predictor", "shifted", ShiftedPredictor, ShiftSettings):
        testing.check_predictor(ShiftedPredictor, episodes=1)
        testing.check_predictor({"type": "shifted", "shift": 0.25}, episodes=1)
        testing.check_layer("predictor", "shifted", episodes=1)


def test_a_factory_that_raises_or_builds_no_layer_fails() -> None:
    def broken(params: Params) -> Any:
        raise RuntimeError("no weights file")

    with pytest.raises(AssertionError, match=r"factory\(params\) raised RuntimeError: no weights"):
        testing.check_predictor(broken)
    with pytest.raises(AssertionError, match=r"has no reset\(\), predict\(\)"):
        testing.check_predictor(lambda params: object())


# -- layers that take actions, of any kind --------------------------------------------------
def _counting(base: type) -> type:
    """``base`` (a learned layer) counting the actions it is given and checking them."""

    class Counting(base):  # type: ignore[misc, valid-type]
        actions = 0

        def set_action(self, action: list[Any]) -> None:
            array = np.asarray(action, dtype=float)
            assert isinstance(action, list)
            assert array.shape == self.action_space.shape
            assert (array >= self.action_space.low).all()
            assert (array <= self.action_space.high).all()
            type(self).actions += 1
            super().set_action(action)

    Counting.__qualname__ = f"Counting{base.__name__}"
    return Counting


LEARNED = {
    "gap_estimator": LearnedGapEstimator,
    "pedestrian": LearnedPedestrian,
    "pedestrian_dynamics": LearnedPedestrianMotion,
    "predictor": LearnedPredictor,
    "vehicle": LearnedVehicle,
    "vehicle_dynamics": LearnedVehicleMotion,
}


@pytest.mark.parametrize("kind", LEARNED)
def test_a_layer_of_any_kind_that_takes_actions_is_driven(kind: str) -> None:
    layer = _counting(LEARNED[kind])
    testing.check_layer(kind, layer, episodes=2)
    assert layer.actions > 100  # every step of every episode


class SetterOnly(ConstantVelocityPredictor):
    def set_action(self, action: list[float]) -> None: ...


class SpaceOnly(ConstantVelocityPredictor):
    action_space = gymnasium.spaces.Box(-1.0, 1.0, (1,))


class DiscreteSpace(SetterOnly):
    action_space = gymnasium.spaces.Discrete(3)  # type: ignore[assignment]


class UnboundedSpace(SetterOnly):
    action_space = gymnasium.spaces.Box(-np.inf, np.inf, (1,))


class IntegerSpace(SetterOnly):
    action_space = gymnasium.spaces.Box(-3, 3, (1,), dtype=np.int64)


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (SetterOnly, r"has set_action\(\) but no action_space"),
        (SpaceOnly, r"has action_space but no set_action\(\)"),
        (DiscreteSpace, "Discrete.*expected a gymnasium.spaces.Box"),
        (UnboundedSpace, "non-finite bounds"),
        (IntegerSpace, "dtype int64; expected floats"),
    ],
)
def test_a_bad_action_interface_is_caught(broken: type, message: str) -> None:
    with pytest.raises(AssertionError, match=message):
        testing.check_predictor(broken)


# -- layers that draw random numbers -------------------------------------------------------
class SeededNoisyPredictor(ConstantVelocityPredictor):
    """A correct stochastic layer: noise from the generator the host hands it."""

    def __init__(self, params: Any = None) -> None:
        super().__init__(params)
        self.rng = np.random.default_rng(12345)

    def reseed(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        return super().predict(history, horizon, dt) + self.rng.normal(0.0, 0.01, (horizon, 4))


class GlobalNoisePredictor(SeededNoisyPredictor):
    """Has reseed(), but draws from numpy's global state."""

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        noise = np.random.normal(0.0, 0.01, (horizon, 4))  # noqa: NPY002
        return ConstantVelocityPredictor.predict(self, history, horizon, dt) + noise


class IgnoresReseedPredictor(SeededNoisyPredictor):
    """Keeps drawing from its own generator, whatever reseed() hands it."""

    def reseed(self, rng: np.random.Generator) -> None:
        pass


class SeededNoisyGap(TimeGapEstimator):
    def reseed(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def estimate(self, world: World) -> Any:
        estimate = super().estimate(world)
        return estimate._replace(gap=estimate.gap + self.rng.normal(0.0, 0.1))


class PythonRandomGap(SeededNoisyGap):
    def estimate(self, world: World) -> Any:
        estimate = TimeGapEstimator.estimate(self, world)
        return estimate._replace(gap=estimate.gap + random.gauss(0.0, 0.1))


class SeededNoisyVehicle(ObstacleAvoidanceControl):
    def reseed(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def command(self, percept: VehiclePercept) -> float:
        return super().command(percept) + float(self.rng.normal(0.0, 0.1))


class GlobalNoiseVehicle(SeededNoisyVehicle):
    def command(self, percept: VehiclePercept) -> float:
        return ObstacleAvoidanceControl.command(self, percept) + float(np.random.normal())  # noqa: NPY002


def test_a_layer_drawing_from_its_generator_passes() -> None:
    testing.check_predictor(SeededNoisyPredictor)
    testing.check_gap_estimator(SeededNoisyGap)
    testing.check_vehicle_controller(SeededNoisyVehicle)
    testing.check_predictor(SeededNoisyPredictor(), "reference", episodes=2)


@pytest.mark.parametrize(
    ("kind", "broken", "message"),
    [
        ("predictor", GlobalNoisePredictor, r"numpy's global random state \(np.random"),
        ("vehicle", GlobalNoiseVehicle, r"numpy's global random state"),
        ("gap_estimator", PythonRandomGap, r"Python's global random state \(random"),
        ("predictor", IgnoresReseedPredictor, "different prediction"),
    ],
)
def test_a_layer_drawing_from_elsewhere_is_caught(kind: str, broken: type, message: str) -> None:
    with pytest.raises(AssertionError, match=message):
        testing.check_layer(kind, broken)


def test_global_random_state_notices_numpy_and_python_draws() -> None:
    state = harness.GlobalRandomState()
    state.expect_unchanged("x", "nothing")
    np.random.random()  # noqa: NPY002
    with pytest.raises(AssertionError, match="x: this used numpy's global"):
        state.expect_unchanged("x", "this")
    state = harness.GlobalRandomState()
    random.random()
    with pytest.raises(AssertionError, match="x: that used Python's global"):
        state.expect_unchanged("x", "that")


# -- layers that report episode metrics ----------------------------------------------------
def _reporting(base: type, metrics: Any) -> type:
    class Reporting(base):  # type: ignore[misc, valid-type]
        def episode_metrics(self) -> Any:
            if isinstance(metrics, Exception):
                raise metrics
            return metrics

    Reporting.__qualname__ = f"Reporting{base.__name__}"
    return Reporting


def test_a_layer_of_any_kind_may_report_metrics() -> None:
    good = {"my_count": 3, "my_rate": 0.5, "my_flag": True, "my_mode": "fast", "my_none": None}
    testing.check_predictor(_reporting(ConstantVelocityPredictor, good), episodes=1)
    testing.check_pedestrian_dynamics(_reporting(PointMassPedestrian, good), episodes=1)
    testing.check_vehicle_controller(_reporting(ObstacleAvoidanceControl, good), episodes=1)


@pytest.mark.parametrize(
    ("metrics", "message"),
    [
        ({"collided": 0}, "reports 'collided', a name the core reports"),
        ({"vehicle_layer": "x"}, "reports 'vehicle_layer', a name the core reports"),
        ({"gap": 1.0}, "reports 'gap', a name the core reports"),
        ({"nested": {"a": 1}}, r"\['nested'\] = \{'a': 1\} \(dict\); expected a number"),
        ({"listed": [1, 2]}, r"\['listed'\] = \[1, 2\] \(list\)"),
        ({"count": np.int64(3)}, r"\(int64\).*convert numpy numbers"),
        ({3: 1.0}, "has the name 3; expected non-empty text"),
        ([("a", 1)], r"returned \[\('a', 1\)\]; expected a dict"),
        (KeyError("gone"), "episode_metrics\\(\\) raised KeyError"),
    ],
)
def test_bad_episode_metrics_are_caught(metrics: Any, message: str) -> None:
    with pytest.raises(AssertionError, match=message):
        testing.check_vehicle_controller(_reporting(ObstacleAvoidanceControl, metrics))
    with pytest.raises(AssertionError, match=message):
        testing.check_predictor(_reporting(ConstantVelocityPredictor, metrics))


def test_episode_metrics_that_are_not_deterministic_are_caught() -> None:
    class Counter(ObstacleAvoidanceControl):
        calls = 0

        def episode_metrics(self) -> dict[str, Any]:
            type(self).calls += 1
            return {"calls": type(self).calls}

    with pytest.raises(AssertionError, match="the metric 'calls'"):
        testing.check_vehicle_controller(Counter)


# -- what a layer can reach -------------------------------------------------------------------
def test_path_to_follows_what_a_layer_can_hold() -> None:
    world = World(make_params("paper"))

    class Holder:
        pass

    holder = Holder()
    holder.items = [1, {"key": (2, world)}]  # type: ignore[attr-defined]
    assert harness.path_to(world, {"layer": holder}) == "layer.items[1]['key'][1]"
    assert harness.path_to(world, {"m": world.vehicle_box}) == "m.__self__"
    assert harness.path_to(world, {"f": lambda: world}) == "f.<closure world>"
    assert harness.path_to(world, {"p": functools.partial(print, world)}) == "p.args[0]"
    assert harness.path_to(world, {"h": Holder()}) is None
    # A checking wrapper is followed only into the layer it wraps, not into its world.
    wrapper = harness.Checked(ConstantVelocityPredictor(), "predictor", "predictor 'x'")
    wrapper.world = world
    assert harness.path_to(world, {"w": wrapper}) is None
    wrapper.inner.world = world  # type: ignore[attr-defined]
    assert harness.path_to(world, {"w": wrapper}) == "w.inner.world"


def test_the_protocols_the_harness_relies_on_are_runtime_checkable() -> None:
    # The wrappers offer a layer's optional protocols as instance attributes.
    wrapper = harness.Checked(LearnedVehicle(make_params("paper")), "vehicle", "vehicle 'x'")
    assert isinstance(wrapper, protocols.ActionDriven)
    assert not isinstance(wrapper, protocols.Stochastic | protocols.EpisodeReporter)


def test_the_stress_layers_ask_for_more_than_the_limits() -> None:
    params = make_params("paper")
    pedestrian = testing.FullForcePedestrian(params)
    percept = PedestrianPercept()
    pedestrian.reset(percept)
    assert pedestrian.phase is Phase.CROSS
    assert math.hypot(*pedestrian.force(percept)) == pytest.approx(
        3.0 * params.ped_mass * params.ped_max_accel
    )
    vehicle = testing.BangBangVehicle(params)
    own = VehiclePercept(pedestrian=None)  # type: ignore[arg-type]
    assert vehicle.command(own) == 3.0 * params.u_max
    own.t = 3.0  # step 30
    assert vehicle.command(own) == 3.0 * params.u_min
