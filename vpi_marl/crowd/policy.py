"""Policies trained in crowds, as a crowd's layers: ``crowd_policy`` for either role.

``examples/train_crowd_torchrl.py`` writes each trained role's deterministic actor as
the ``crowd_vehicle`` or ``crowd_pedestrian`` policy of a :mod:`vpi_marl.policies`
checkpoint (``final.npz``). The layer ``crowd_policy`` (``{"type": "crowd_policy",
"checkpoint": PATH}``) of either kind drives a crowd's road users of its role with it,
each step from their observations in :mod:`vpi_marl.crowd_crossing_v0` (the card's
layout, :mod:`vpi_marl.crowd.observations`):

- a vehicle's command is the policy's action, for the whole episode, capped behind a
  leader by the car-following layer as any controller's is (a learned vehicle of the
  crowd env is driven by its actions only until it is clear of the crosswalk, and
  uncapped);
- a pedestrian's desired velocity in its own frame is the policy's action, followed as
  a learned pedestrian of the crowd env follows its actions (its phase that of its
  position; once across it walks on at its desired speed).

The policies observe a crowd, so the one-on-one engines refuse the layers.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vpi_marl.batched.state import VehiclePercepts
from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.params import Params
from vpi_marl.percepts import PedestrianPercept, VehiclePercept
from vpi_marl.phases import Phase
from vpi_marl.policies import PolicySettings, load_policy

#: The role of a crowd-trained vehicle policy in a checkpoint.
ROLE = "crowd_vehicle"
#: The role of a crowd-trained pedestrian policy in a checkpoint.
PEDESTRIAN_ROLE = "crowd_pedestrian"


def crowd_only(role: str) -> str:
    """Why the one-on-one engines refuse a crowd layer of ``role`` ("vehicles" ...)."""
    return (
        f"it drives a crowd's {role} only (crowd_crossing_v0, a crowd scenario): its policy "
        "observes the crowd"
    )


CROWD_ONLY = crowd_only("vehicles")
PEDESTRIAN_CROWD_ONLY = crowd_only("pedestrians")


class CrowdPolicyVehicle:
    """``crowd_policy``: a crowd vehicle driven by a policy trained in crowds."""

    #: Read by the one-on-one engines, which refuse the layer (:data:`CROWD_ONLY`).
    crowd_only = CROWD_ONLY

    def __init__(self, params: Params, settings: PolicySettings) -> None:
        self.policy = load_policy(settings.checkpoint, ROLE)

    def reset(self, percept: VehiclePercept) -> None:
        """Nothing to reset: the policy is memoryless."""

    def command(self, percept: VehiclePercept) -> float:
        """Refused: one vehicle's one-on-one percept is not what the policy observes."""
        raise ValueError(f"crowd_policy: {CROWD_ONLY}")

    def batched(self, num_envs: int, n_veh: int = 1) -> BatchedCrowdPolicyVehicle:
        """The crowd engine's form: the policy on every vehicle's crowd observation."""
        return BatchedCrowdPolicyVehicle(self)


class BatchedCrowdPolicyVehicle:
    """:class:`CrowdPolicyVehicle` on every vehicle of B crowds at once."""

    def __init__(self, layer: CrowdPolicyVehicle) -> None:
        self.layer = layer

    def reset(self, rows: np.ndarray, percept: VehiclePercepts) -> None:
        """Nothing to reset: the policy is memoryless."""

    def command(self, percept: VehiclePercepts) -> np.ndarray:
        """Refused: the crowd engine calls :meth:`crowd_command` with the crowd's view."""
        raise ValueError(f"crowd_policy: {CROWD_ONLY}")

    def crowd_command(self, observations: np.ndarray) -> np.ndarray:
        """Each vehicle's command u [m/s^2], ``(B, n_veh)``, from ``(B, n_veh, obs)``."""
        actions: Any = self.layer.policy.act_batch(observations)
        command: np.ndarray = actions[..., 0].astype(float)
        return command


class CrowdPolicyPedestrian:
    """``crowd_policy``: crowd pedestrians driven by a policy trained in crowds."""

    #: Read by the one-on-one engines, which refuse the layer.
    crowd_only = PEDESTRIAN_CROWD_ONLY
    #: The one-on-one phase, never advanced: the one-on-one engines refuse the layer.
    phase = Phase.APPROACH

    def __init__(self, params: Params, settings: PolicySettings) -> None:
        self.policy = load_policy(settings.checkpoint, PEDESTRIAN_ROLE)

    def reset(self, percept: PedestrianPercept) -> None:
        """Nothing to reset: the policy is memoryless."""

    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        """Refused: one pedestrian's one-on-one percept is not what the policy observes."""
        raise ValueError(f"crowd_policy: {PEDESTRIAN_CROWD_ONLY}")

    def batched(self, num_envs: int) -> BatchedCrowdPolicyPedestrian:
        """The crowd engine's form: the policy on every pedestrian's crowd observation."""
        return BatchedCrowdPolicyPedestrian(self)


class BatchedCrowdPolicyPedestrian:
    """:class:`CrowdPolicyPedestrian` on every pedestrian of B crowds at once."""

    def __init__(self, layer: CrowdPolicyPedestrian) -> None:
        self.layer = layer

    def crowd_command(self, observations: np.ndarray) -> np.ndarray:
        """Each pedestrian's desired velocity [m/s], ``(B, n_ped, 2)``, from ``(B, n_ped, obs)``.

        In its own frame: along the road, across it away from its kerb.
        """
        actions: Any = self.layer.policy.act_batch(observations)
        command: np.ndarray = actions.astype(float)
        return command


@hookimpl
def register_pedestrian_models(register: Register) -> None:
    """Register ``crowd_policy``: crowd pedestrians driven by a crowd-trained policy."""
    register("crowd_policy", CrowdPolicyPedestrian, settings=PolicySettings)


@hookimpl
def register_vehicle_controllers(register: Register) -> None:
    """Register ``crowd_policy``: a crowd vehicle driven by a crowd-trained policy."""
    register("crowd_policy", CrowdPolicyVehicle, settings=PolicySettings)
