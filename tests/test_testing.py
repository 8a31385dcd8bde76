"""vpi_marl.testing: passes every built-in layer, catches each deliberately broken one."""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
import pytest

from vpi_marl import registry, testing
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.layers.learned import LearnedVehicle
from vpi_marl.layers.pedestrian_motion import PointMassPedestrian
from vpi_marl.layers.social_force import SocialForcePedestrian
from vpi_marl.layers.time_gap import TimeGapEstimator
from vpi_marl.layers.vehicle_motion import LongitudinalVehicle
from vpi_marl.params import make_params
from vpi_marl.world import World

BUILT_INS = [(kind, name) for kind in testing.CHECKS for name in registry.names(kind)]


@pytest.mark.parametrize(("kind", "name"), BUILT_INS)
def test_every_built_in_layer_passes(kind: str, name: str) -> None:
    testing.check_layer(kind, name)


@pytest.mark.parametrize("preset", ["paper", "reference"])
def test_built_in_predictors_pass_in_both_presets(preset: str) -> None:
    for name in registry.names("predictor"):
        testing.check_predictor(name, preset, episodes=2, seed=3)


def test_accepts_a_class_a_partial_and_an_object() -> None:
    testing.check_predictor(ConstantVelocityPredictor)
    testing.check_predictor(functools.partial(ConstantVelocityPredictor))
    testing.check_predictor(ConstantVelocityPredictor(), make_params("reference"))


def test_bad_arguments_are_value_and_type_errors() -> None:
    with pytest.raises(ValueError, match="episodes = 0"):
        testing.check_predictor("constant_velocity", episodes=0)
    with pytest.raises(ValueError, match="not registered"):
        testing.check_predictor("no_such_predictor")
    with pytest.raises(ValueError, match="kind = 'wheel'"):
        testing.check_layer("wheel", "x")
    with pytest.raises(TypeError, match="expected a registered predictor name"):
        testing.check_predictor(42)
    with pytest.raises(ValueError, match="preset"):
        testing.check_predictor("constant_velocity", "no_such_preset")


# -- broken predictors --------------------------------------------------------------------------
class ShortPredictor(ConstantVelocityPredictor):
    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        return super().predict(history, horizon, dt)[:-1]


class FixedHorizonPredictor(ConstantVelocityPredictor):
    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        return super().predict(history, 30, dt)


class IntegerPredictor(ConstantVelocityPredictor):
    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        return super().predict(history, horizon, dt).astype(int)


class ListPredictor(ConstantVelocityPredictor):
    def predict(self, history: np.ndarray, horizon: int, dt: float) -> Any:
        return super().predict(history, horizon, dt).tolist()


class NaNOutputPredictor(ConstantVelocityPredictor):
    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        out = super().predict(history, horizon, dt)
        if len(history) > 3:
            out[-1, 1] = math.nan
        return out


class NoisyPredictor(ConstantVelocityPredictor):
    """Unseeded randomness: not deterministic."""

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        noise = np.random.default_rng().normal(0.0, 0.01, (horizon, 4))
        return super().predict(history, horizon, dt) + noise


class CallCountingPredictor(ConstantVelocityPredictor):
    """State that reset() does not clear."""

    def __init__(self, params: Any = None) -> None:
        super().__init__(params)
        self.calls = 0

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        self.calls += 1
        return super().predict(history, horizon, dt) + 1e-3 * self.calls


class SecondCallPredictor(ConstantVelocityPredictor):
    """Same input, different output on a repeated call; reset() does clear it."""

    def reset(self) -> None:
        self.last_length = 0

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        repeated = len(history) == getattr(self, "last_length", 0)
        self.last_length = len(history)
        return super().predict(history, horizon, dt) + (0.5 if repeated else 0.0)


class ModifyingPredictor(ConstantVelocityPredictor):
    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        history[-1, 2] = 0.0
        return super().predict(history, horizon, dt)


class ViewPredictor(ConstantVelocityPredictor):
    """Returns a view of the host's history when it is long enough."""

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        if len(history) >= horizon:
            return history[-horizon:]
        return super().predict(history, horizon, dt)


class TypeErrorOnNaNPredictor(ConstantVelocityPredictor):
    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        if np.isnan(history).any():
            raise TypeError("cannot handle NaN")
        return super().predict(history, horizon, dt)


class PoisonedByNaNPredictor(ConstantVelocityPredictor):
    """Keeps a running mean velocity that NaN poisons, and reset() does not clear it."""

    def __init__(self, params: Any = None) -> None:
        super().__init__(params)
        self.bias = 0.0

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        if np.isnan(history).any():
            self.bias = math.nan
        out = super().predict(history, horizon, dt)
        out[:, 1] += 0.0 if self.bias == 0.0 else 1.0
        return out


class WrongShapeOnNaNPredictor(ConstantVelocityPredictor):
    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        if np.isnan(history).any():
            return np.zeros((horizon, 3))
        return super().predict(history, horizon, dt)


class CrashingPredictor(ConstantVelocityPredictor):
    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        if len(history) > 10:
            raise IndexError("ran off the end")
        return super().predict(history, horizon, dt)


class NoPredict:
    def __init__(self, params: Any = None) -> None: ...

    def reset(self) -> None: ...


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (ShortPredictor, r"shape \(29, 4\).*expected a finite float array of shape \(30, 4\)"),
        (FixedHorizonPredictor, r"shape \(30, 4\).*shape \(1, 4\).*horizon 1"),
        (IntegerPredictor, "returned a int64 array"),
        (ListPredictor, "returned list"),
        (NaNOutputPredictor, "non-finite values"),
        (NoisyPredictor, "different predictions|different prediction"),
        (CallCountingPredictor, "twice in a row gave different predictions"),
        (SecondCallPredictor, "twice in a row"),
        (ModifyingPredictor, "modified the history"),
        (ViewPredictor, "sharing memory with the history"),
        (TypeErrorOnNaNPredictor, "raised TypeError: cannot handle NaN; reject NaN input"),
        (PoisonedByNaNPredictor, "NaN input must not outlive reset"),
        (WrongShapeOnNaNPredictor, r"NaN at .*shape \(30, 3\)|shape \(30, 3\).*NaN"),
        (CrashingPredictor, "raised IndexError: ran off the end"),
        (NoPredict, r"has no predict\(\)"),
    ],
)
def test_broken_predictors_are_caught(broken: type, message: str) -> None:
    with pytest.raises(AssertionError, match=message) as caught:
        testing.check_predictor(broken)
    assert "predictor" in str(caught.value)


def test_reset_that_does_not_reset_is_caught_across_episodes() -> None:
    class Remembers(ConstantVelocityPredictor):
        """Deterministic per call, but carries the previous track's start into the next."""

        def __init__(self, params: Any = None) -> None:
            super().__init__(params)
            self.start = self.carried = 0.0

        def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
            if len(history) == 1:
                self.carried, self.start = self.start, float(history[0, 3])
            out = super().predict(history, horizon, dt)
            out[:, 0] += 1e-6 * self.carried
            return out

    with pytest.raises(AssertionError, match="reset"):
        testing.check_predictor(Remembers)


def test_a_built_object_skips_only_the_fresh_object_checks() -> None:
    with pytest.raises(AssertionError, match="twice in a row"):
        testing.check_predictor(CallCountingPredictor())


# -- broken gap estimators ----------------------------------------------------------------------
class NaNGap(TimeGapEstimator):
    def estimate(self, world: World) -> float:
        gap = super().estimate(world)
        return math.nan if world.k == 7 else gap


class StringGap(TimeGapEstimator):
    def estimate(self, world: World) -> Any:
        return str(super().estimate(world))


class FiniteWhenStopped(TimeGapEstimator):
    def estimate(self, world: World) -> float:
        return min(super().estimate(world), 1e6)


class WorldWritingGap(TimeGapEstimator):
    def estimate(self, world: World) -> float:
        world.gap_threshold = 0.0
        return super().estimate(world)


class DriftingGap(TimeGapEstimator):
    def __init__(self, params: Any) -> None:
        super().__init__(params)
        self.offset = 0.0

    def estimate(self, world: World) -> float:
        self.offset += 1e-3
        return super().estimate(world) + self.offset


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (NaNGap, r"estimate\(\) returned nan"),
        (StringGap, "expected a real number"),
        (FiniteWhenStopped, "stopped vehicle.*math.inf"),
        (WorldWritingGap, r"changed the world \(gap_threshold"),
        (DriftingGap, "reset"),
    ],
)
def test_broken_gap_estimators_are_caught(broken: type, message: str) -> None:
    with pytest.raises(AssertionError, match=message):
        testing.check_gap_estimator(broken)


# -- broken pedestrian models -------------------------------------------------------------------
class NaNForce(SocialForcePedestrian):
    def force(self, world: World, gap: float) -> tuple[float, float]:
        fx, fy = super().force(world, gap)
        return (math.nan, fy) if self.state == "cross" else (fx, fy)


class ThreeForces(SocialForcePedestrian):
    def force(self, world: World, gap: float) -> Any:
        return (*super().force(world, gap), 0.0)


class BadState(SocialForcePedestrian):
    def force(self, world: World, gap: float) -> tuple[float, float]:
        out = super().force(world, gap)
        if self.state == "cross":
            self.state = "crossing"
        return out


class Teleports(SocialForcePedestrian):
    def force(self, world: World, gap: float) -> tuple[float, float]:
        world.ped_y += 0.01
        return super().force(world, gap)


class Impatient(SocialForcePedestrian):
    """Its patience is not restored by reset()."""

    def __init__(self, params: Any) -> None:
        super().__init__(params)
        self.patience = 3.0

    def force(self, world: World, gap: float) -> tuple[float, float]:
        self.patience -= 0.01
        return super().force(world, gap + 4.0 - self.patience)


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (NaNForce, r"force\(\) returned nan"),
        (ThreeForces, r"expected \(fx, fy\)"),
        (BadState, "state = 'crossing'"),
        (Teleports, r"changed the world \(ped_y"),
        (Impatient, "reset"),
    ],
)
def test_broken_pedestrian_models_are_caught(broken: type, message: str) -> None:
    with pytest.raises(AssertionError, match=message):
        testing.check_pedestrian_model(broken)


# -- broken vehicle controllers -----------------------------------------------------------------
class NaNCommand(LearnedVehicle):
    def command(self, world: Any, perception: Any) -> float:
        return math.nan if world.k > 5 else 0.0


class NoneCommand(LearnedVehicle):
    def command(self, world: Any, perception: Any) -> Any:
        return None


class Pusher(LearnedVehicle):
    def command(self, world: Any, perception: Any) -> float:
        world.veh_v += 0.1
        return 0.0


class Unseeded(LearnedVehicle):
    """Ignores its actions and draws its own, unseeded."""

    def command(self, world: Any, perception: Any) -> float:
        return float(np.random.default_rng().uniform(-1.0, 1.0))


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (NaNCommand, r"command\(\) returned nan"),
        (NoneCommand, "returned None; expected a real number"),
        (Pusher, r"changed the world \(veh_v"),
        (Unseeded, "not deterministic"),
    ],
)
def test_broken_vehicle_controllers_are_caught(broken: type, message: str) -> None:
    with pytest.raises(AssertionError, match=message):
        testing.check_vehicle_controller(broken)


# -- broken motion layers -----------------------------------------------------------------------
class NoSpeedLimit(PointMassPedestrian):
    def __init__(self, params: Any) -> None:
        super().__init__(params)
        self.max_speed = math.inf


class NoAccelLimit(PointMassPedestrian):
    def __init__(self, params: Any) -> None:
        super().__init__(params)
        self.max_accel = math.inf


class MovesTheCar(PointMassPedestrian):
    def advance(self, world: World, fx: float, fy: float) -> None:
        super().advance(world, fx, fy)
        world.veh_s -= 0.01


class NaNPedestrian(PointMassPedestrian):
    def advance(self, world: World, fx: float, fy: float) -> None:
        super().advance(world, fx, fy)
        if world.k == 20:
            world.ped_vx = math.nan


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (NoSpeedLimit, "the limit is ped_max_speed"),
        (NoAccelLimit, "the limit is ped_max_accel"),
        (MovesTheCar, r"changed the world \(veh_s.*only ped_x"),
        (NaNPedestrian, r"non-finite state \(ped_vx = nan"),
    ],
)
def test_broken_pedestrian_dynamics_are_caught(broken: type, message: str) -> None:
    with pytest.raises(AssertionError, match=message):
        testing.check_pedestrian_dynamics(broken)


class NoRateLimit(LongitudinalVehicle):
    def __init__(self, params: Any) -> None:
        super().__init__(params)
        self.du_min_step, self.du_max_step = -math.inf, math.inf


class NoCommandBounds(LongitudinalVehicle):
    def limit(self, world: World, u: float) -> float:
        return u if u < -7.0 else super().limit(world, u)


class Overspeeds(LongitudinalVehicle):
    def __init__(self, params: Any) -> None:
        super().__init__(params)
        self.v_min = -math.inf


class ForgetsTheCommand(LongitudinalVehicle):
    def advance(self, world: World, u: float) -> None:
        super().advance(world, u)
        world.veh_u = 0.0


class LimitWrites(LongitudinalVehicle):
    def limit(self, world: World, u: float) -> float:
        world.veh_u = u
        return super().limit(world, u)


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (NoRateLimit, "the rate limit allows"),
        (NoCommandBounds, "let through u"),
        (Overspeeds, r"expected \[v_min, v_max\]"),
        (ForgetsTheCommand, "recorded veh_u = 0.0"),
        (LimitWrites, r"limit\(\) changed the world \(veh_u"),
    ],
)
def test_broken_vehicle_dynamics_are_caught(broken: type, message: str) -> None:
    with pytest.raises(AssertionError, match=message):
        testing.check_vehicle_dynamics(broken)
