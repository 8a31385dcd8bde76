"""vpi_marl.testing.check_vehicle_controller: passes the built-ins, catches each broken one."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from tests.testing.common import built_in_cases, calling_simulation
from vpi_marl import testing
from vpi_marl.layers.controllers import ObstacleAvoidanceControl
from vpi_marl.layers.learned import LearnedVehicle
from vpi_marl.percepts import VehiclePercept


@pytest.mark.parametrize(("preset", "name"), built_in_cases("vehicle"))
def test_every_built_in_vehicle_controller_passes(preset: str, name: str) -> None:
    testing.check_vehicle_controller(name, preset)


class NaNCommand(LearnedVehicle):
    def command(self, percept: VehiclePercept) -> float:
        return math.nan if percept.t > 0.5 else 0.0


class NoneCommand(LearnedVehicle):
    def command(self, percept: VehiclePercept) -> Any:
        return None


class Pusher(LearnedVehicle):
    """Speeds itself up by writing its percept (it once wrote the world)."""

    def command(self, percept: VehiclePercept) -> float:
        percept.v += 0.1
        return 0.0


class Unseeded(LearnedVehicle):
    """Ignores its actions and draws its own, unseeded."""

    def command(self, percept: VehiclePercept) -> float:
        return float(np.random.default_rng().uniform(-1.0, 1.0))


class MovesThePedestrian(ObstacleAvoidanceControl):
    def command(self, percept: VehiclePercept) -> float:
        percept.pedestrian.x = 100.0  # type: ignore[misc]
        return super().command(percept)


class WritesTheTrack(ObstacleAvoidanceControl):
    def command(self, percept: VehiclePercept) -> float:
        percept.pedestrian.observed()[-1, 1] = -10.0
        return super().command(percept)


class WritesThePrediction(ObstacleAvoidanceControl):
    def command(self, percept: VehiclePercept) -> float:
        percept.pedestrian.predicted()[:, 1] = -10.0
        return super().command(percept)


class ReplacesTheTrack(ObstacleAvoidanceControl):
    def reset(self, percept: VehiclePercept) -> None:
        super().reset(percept)
        percept.pedestrian = None  # type: ignore[assignment]


class ReadsTheTruePedestrian(ObstacleAvoidanceControl):
    """Reaches the world through the simulation up the call stack, and keeps it."""

    def reset(self, percept: VehiclePercept) -> None:
        super().reset(percept)
        self.sim = calling_simulation()


class HidesTheWorldInTheTrack(ObstacleAvoidanceControl):
    """Keeps nothing itself: leaves the world on the track its percept leads to."""

    def reset(self, percept: VehiclePercept) -> None:
        super().reset(percept)
        sim = calling_simulation()
        assert sim is not None
        percept.pedestrian.world = sim.world  # type: ignore[attr-defined]


class BrakesTheWorld(ObstacleAvoidanceControl):
    """Writes the world through the simulation up the call stack, keeping nothing."""

    def command(self, percept: VehiclePercept) -> float:
        sim = calling_simulation()
        assert sim is not None
        sim.world.ped_y -= 0.01
        return super().command(percept)


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (NaNCommand, r"command\(\) returned nan"),
        (NoneCommand, "returned None; expected a real number"),
        (Pusher, r"command\(\) changed its percept \(v: "),
        (Unseeded, "not deterministic"),
        (MovesThePedestrian, r"changed the observed pedestrian state \(x, y, vx, vy\)"),
        (WritesTheTrack, r"wrote into the observed track"),
        (WritesThePrediction, r"wrote into the prediction"),
        (ReplacesTheTrack, r"reset\(\) changed its percept \(pedestrian: "),
        (ReadsTheTruePedestrian, r"World through layer\.sim\.world"),
        (HidesTheWorldInTheTrack, r"World through percept\.pedestrian\.world"),
        (BrakesTheWorld, r"command\(\) changed the world \(ped_y"),
    ],
)
def test_broken_vehicle_controllers_are_caught(broken: type, message: str) -> None:
    with pytest.raises(AssertionError, match=message) as caught:
        testing.check_vehicle_controller(broken)
    assert "vehicle" in str(caught.value)
