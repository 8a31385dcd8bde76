"""vpi_marl.testing.check_pedestrian_model: passes the built-ins, catches each broken model."""

from __future__ import annotations

import math
from typing import Any

import pytest

from tests.testing.common import built_in_cases, calling_simulation
from vpi_marl import testing
from vpi_marl.layers.social_force import SocialForcePedestrian
from vpi_marl.percepts import PedestrianPercept
from vpi_marl.phases import Phase


@pytest.mark.parametrize(("preset", "name"), built_in_cases("pedestrian"))
def test_every_built_in_pedestrian_model_passes(preset: str, name: str) -> None:
    testing.check_pedestrian_model(name, preset)


class NaNForce(SocialForcePedestrian):
    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        fx, fy = super().force(percept)
        return (math.nan, fy) if self.phase is Phase.CROSS else (fx, fy)


class ThreeForces(SocialForcePedestrian):
    def force(self, percept: PedestrianPercept) -> Any:
        return (*super().force(percept), 0.0)


class TextPhase(SocialForcePedestrian):
    """The old contract: the phase as text."""

    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        out = super().force(percept)
        if self.phase is Phase.CROSS:
            self.phase = "cross"  # type: ignore[assignment]
        return out


class IntegerPhase(SocialForcePedestrian):
    def reset(self, percept: PedestrianPercept) -> None:
        super().reset(percept)
        self.phase = 0  # type: ignore[assignment]


class UnknownPhase(SocialForcePedestrian):
    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        out = super().force(percept)
        if self.phase is Phase.CROSS:
            self.phase = "crossing"  # type: ignore[assignment]
        return out


class NoPhase:
    def __init__(self, params: Any) -> None: ...

    def reset(self, percept: PedestrianPercept) -> None: ...

    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        return 0.0, 0.0


class WritesItsPercept(SocialForcePedestrian):
    """Moves itself by writing its percept (it once wrote the world)."""

    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        percept.y += 0.01
        return super().force(percept)


class WritesTheEstimate(SocialForcePedestrian):
    def reset(self, percept: PedestrianPercept) -> None:
        super().reset(percept)
        percept.vehicle = percept.vehicle._replace(gap=math.inf)


class Impatient(SocialForcePedestrian):
    """Its patience is not restored by reset()."""

    def __init__(self, params: Any) -> None:
        super().__init__(params)
        self.patience = 3.0

    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        self.patience -= 0.01
        fx, fy = super().force(percept)
        return fx, fy + (3.0 - self.patience)


class ReadsTheTrueVehicle(SocialForcePedestrian):
    """Reaches the world through the simulation up the call stack, and keeps it."""

    def reset(self, percept: PedestrianPercept) -> None:
        super().reset(percept)
        sim = calling_simulation()
        assert sim is not None
        self.world = sim.world


class PushesTheWorld(SocialForcePedestrian):
    """Writes the world through the simulation up the call stack, keeping nothing."""

    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        sim = calling_simulation()
        assert sim is not None
        sim.world.veh_v *= 0.99
        return super().force(percept)


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (NaNForce, r"force\(\) returned nan"),
        (ThreeForces, r"expected \(fx, fy\)"),
        (TextPhase, r"phase = 'cross' \(str\); expected a vpi_marl.phases.Phase, one of Phase"),
        (IntegerPhase, r"phase = 0 \(int\); expected a vpi_marl.phases.Phase"),
        (UnknownPhase, "phase = 'crossing'"),
        (NoPhase, "has no phase"),
        (WritesItsPercept, r"force\(\) changed its percept \(y: "),
        (WritesTheEstimate, r"reset\(\) changed its percept \(vehicle: "),
        (Impatient, "reset"),
        (ReadsTheTrueVehicle, r"can reach the simulation's World through layer\.world"),
        (PushesTheWorld, r"force\(\) changed the world \(veh_v.*the world is read-only"),
    ],
)
def test_broken_pedestrian_models_are_caught(broken: type, message: str) -> None:
    with pytest.raises(AssertionError, match=message) as caught:
        testing.check_pedestrian_model(broken)
    assert "pedestrian" in str(caught.value)
