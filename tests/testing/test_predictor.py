"""vpi_marl.testing.check_predictor: passes the built-ins, catches each broken predictor."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from tests.testing.common import built_in_cases, calling_simulation
from vpi_marl import testing
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.layers.learned import LearnedPredictor


@pytest.mark.parametrize(("preset", "name"), built_in_cases("predictor"))
def test_every_built_in_predictor_passes(preset: str, name: str) -> None:
    testing.check_predictor(name, preset)


def test_a_preset_seed_and_episode_count_can_be_chosen() -> None:
    testing.check_predictor("kalman", "reference", episodes=2, seed=3)


# -- broken predictors --------------------------------------------------------------------------
class ShortPredictor(ConstantVelocityPredictor):
    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        return super().predict(history, horizon, dt)[:-1]


class FixedHorizonPredictor(ConstantVelocityPredictor):
    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        return super().predict(history, 15, dt)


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
        (ShortPredictor, r"shape \(14, 4\).*expected a finite float array of shape \(15, 4\)"),
        (FixedHorizonPredictor, r"shape \(15, 4\).*shape \(1, 4\).*horizon 1"),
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
        (WrongShapeOnNaNPredictor, r"NaN at .*shape \(15, 3\)|shape \(15, 3\).*NaN"),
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


# -- the rules of the new core ------------------------------------------------------------------
class NaNAfterActions(LearnedPredictor):
    """Breaks only once it is given actions: caught only if the check drives it."""

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        out = super().predict(history, horizon, dt)
        if self.offsets[0, 0] > 0.0:
            out[0, 0] = math.nan
        return out


class HoldsTheSimulation(ConstantVelocityPredictor):
    """Finds the simulation up the call stack at reset and keeps it."""

    def reset(self) -> None:
        self.sim = calling_simulation()


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (NaNAfterActions, r"'NaNAfterActions' returned a float64 array .* non-finite values"),
        (HoldsTheSimulation, r"can reach the simulation's World through layer\.sim\.world"),
    ],
)
def test_broken_predictors_of_the_new_core_are_caught(broken: type, message: str) -> None:
    with pytest.raises(AssertionError, match=message):
        testing.check_predictor(broken)
