"""vpi_marl.testing.check_pedestrian_dynamics: passes the built-ins, catches each broken one."""

from __future__ import annotations

import math
from typing import Any

import pytest

from tests.testing.common import built_in_cases
from vpi_marl import testing
from vpi_marl.layers.learned import LearnedPedestrianMotion
from vpi_marl.layers.pedestrian_motion import PointMassPedestrian
from vpi_marl.world import World


@pytest.mark.parametrize(("preset", "name"), built_in_cases("pedestrian_dynamics"))
def test_every_built_in_pedestrian_dynamics_passes(preset: str, name: str) -> None:
    testing.check_pedestrian_dynamics(name, preset)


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


class OverAcceleratesOnAction(LearnedPedestrianMotion):
    """Twice the commanded acceleration, past the limit: wrong only once driven."""

    def advance(self, world: World, fx: float, fy: float) -> None:
        world.ped_x += world.ped_vx * self.dt
        world.ped_y += world.ped_vy * self.dt
        world.ped_vx += 2.0 * self.ax * self.dt
        world.ped_vy += 2.0 * self.ay * self.dt


def test_an_action_driven_motion_layer_is_driven_and_caught() -> None:
    with pytest.raises(AssertionError, match="the limit is ped_max_accel"):
        testing.check_pedestrian_dynamics(OverAcceleratesOnAction)
