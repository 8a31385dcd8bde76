"""A vehicle policy trained in crowds, as a crowd's vehicle controller: ``crowd_policy``.

``examples/train_crowd_torchrl.py`` writes its vehicles' deterministic actor as the
``crowd_vehicle`` policy of a :mod:`vpi_marl.policies` checkpoint (``final.npz``). The
layer ``crowd_policy`` (``{"type": "crowd_policy", "checkpoint": PATH}``) drives a
crowd's vehicles with it: each step its command is the policy's action for the
vehicle's observation in :mod:`vpi_marl.crowd_crossing_v0` (the card's layout,
:func:`vpi_marl.crowd.observations.vehicle_observations`), for the whole episode, and
capped behind a leader by the car-following layer as any controller's is. (A learned
vehicle of the crowd env is driven by its actions only until it is clear of the
crosswalk, and uncapped.) The policy observes a crowd, so the one-on-one engines refuse
the layer.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vpi_marl.batched.state import VehiclePercepts
from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.params import Params
from vpi_marl.percepts import VehiclePercept
from vpi_marl.policies import PolicySettings, load_policy

#: The role of a crowd-trained vehicle policy in a checkpoint.
ROLE = "crowd_vehicle"
#: Why the one-on-one engines refuse the layer.
CROWD_ONLY = (
    "it drives a crowd's vehicles only (crowd_crossing_v0, a crowd scenario): its policy "
    "observes the crowd"
)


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


@hookimpl
def register_vehicle_controllers(register: Register) -> None:
    """Register ``crowd_policy``: a crowd vehicle driven by a crowd-trained policy."""
    register("crowd_policy", CrowdPolicyVehicle, settings=PolicySettings)
