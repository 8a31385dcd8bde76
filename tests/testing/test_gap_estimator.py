"""vpi_marl.testing.check_gap_estimator: passes the built-ins, catches each broken estimator."""

from __future__ import annotations

import math
from typing import Any

import pytest

from tests.testing.common import built_in_cases
from vpi_marl import testing
from vpi_marl.layers.time_gap import TimeGapEstimator
from vpi_marl.percepts import VehicleEstimate
from vpi_marl.world import World


@pytest.mark.parametrize(("preset", "name"), built_in_cases("gap_estimator"))
def test_every_built_in_gap_estimator_passes(preset: str, name: str) -> None:
    testing.check_gap_estimator(name, preset)


class NaNGap(TimeGapEstimator):
    def estimate(self, world: World) -> VehicleEstimate:
        estimate = super().estimate(world)
        return estimate._replace(gap=math.nan) if world.k == 7 else estimate


class StringGap(TimeGapEstimator):
    def estimate(self, world: World) -> Any:
        estimate = super().estimate(world)
        return estimate._replace(gap=str(estimate.gap))


class FiniteWhenStopped(TimeGapEstimator):
    def estimate(self, world: World) -> VehicleEstimate:
        estimate = super().estimate(world)
        return estimate._replace(gap=min(estimate.gap, 1e6))


class WorldWritingGap(TimeGapEstimator):
    def estimate(self, world: World) -> VehicleEstimate:
        world.gap_threshold = 0.0
        return super().estimate(world)


class DriftingGap(TimeGapEstimator):
    def __init__(self, params: Any) -> None:
        super().__init__(params)
        self.offset = 0.0

    def estimate(self, world: World) -> VehicleEstimate:
        self.offset += 1e-3
        estimate = super().estimate(world)
        return estimate._replace(gap=estimate.gap + self.offset)


class FloatGap(TimeGapEstimator):
    """The old contract: a bare gap."""

    def estimate(self, world: World) -> Any:
        return super().estimate(world).gap


class TupleGap(TimeGapEstimator):
    """The right numbers in a plain tuple."""

    def estimate(self, world: World) -> Any:
        return tuple(super().estimate(world))


class NaNSpeed(TimeGapEstimator):
    def estimate(self, world: World) -> VehicleEstimate:
        estimate = super().estimate(world)
        return estimate._replace(speed=math.nan) if world.k == 3 else estimate


class InfiniteFront(TimeGapEstimator):
    def estimate(self, world: World) -> VehicleEstimate:
        return super().estimate(world)._replace(front=math.inf)


class MinusInfiniteGap(TimeGapEstimator):
    def estimate(self, world: World) -> VehicleEstimate:
        return super().estimate(world)._replace(gap=-math.inf)


class BackToFront(TimeGapEstimator):
    def estimate(self, world: World) -> VehicleEstimate:
        estimate = super().estimate(world)
        return estimate._replace(front=estimate.rear, rear=estimate.front)


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (NaNGap, r"estimate\(\)\.gap returned nan"),
        (StringGap, r"estimate\(\)\.gap returned '.*'; expected a real number"),
        (FiniteWhenStopped, "stopped vehicle.*math.inf"),
        (WorldWritingGap, r"changed the world \(gap_threshold"),
        (DriftingGap, "reset"),
        (FloatGap, r"returned inf; expected a vpi_marl\.percepts\.VehicleEstimate"),
        (TupleGap, r"returned \(.*\); expected a vpi_marl\.percepts\.VehicleEstimate"),
        (NaNSpeed, r"estimate\(\)\.speed returned nan; expected a finite number"),
        (InfiniteFront, r"estimate\(\)\.front returned inf; expected a finite number"),
        (MinusInfiniteGap, r"gap returned -inf; expected a finite number or math.inf"),
        (BackToFront, "expected rear <= front"),
    ],
)
def test_broken_gap_estimators_are_caught(broken: type, message: str) -> None:
    with pytest.raises(AssertionError, match=message) as caught:
        testing.check_gap_estimator(broken)
    assert "gap_estimator" in str(caught.value)
