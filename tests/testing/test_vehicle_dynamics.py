"""vpi_marl.testing.check_vehicle_dynamics: passes the built-ins, catches each broken one."""

from __future__ import annotations

import math
from typing import Any

import pytest

from tests.testing.common import built_in_cases
from vpi_marl import testing
from vpi_marl.layers.learned import LearnedVehicleMotion
from vpi_marl.layers.vehicle_motion import LongitudinalVehicle
from vpi_marl.world import World


@pytest.mark.parametrize(("preset", "name"), built_in_cases("vehicle_dynamics"))
def test_every_built_in_vehicle_dynamics_passes(preset: str, name: str) -> None:
    testing.check_vehicle_dynamics(name, preset)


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


class RawAction(LearnedVehicleMotion):
    """Applies the action as it is, skipping the actuator limits: wrong only once driven."""

    def limit(self, world: World, u: float) -> float:
        return self.u_cmd


def test_an_action_driven_motion_layer_is_driven_and_caught() -> None:
    with pytest.raises(AssertionError, match="the rate limit allows"):
        testing.check_vehicle_dynamics(RawAction)
