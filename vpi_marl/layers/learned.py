"""Interaction layers driven by an RL action: their roles become PettingZoo agents.

* ``learned`` pedestrian: the action is a desired velocity ``[vx, vy]`` [m/s] in
  ``[-v_p,max, v_p,max]^2``; the layer turns it into the relaxation force
  ``k_des (v_cmd - v_p)``, and the motion layer enforces the speed and acceleration
  limits. Its :attr:`state` is the phase read off the position (:class:`PhaseOfPosition`).
* ``learned`` vehicle: the action is an acceleration command ``[u]`` [m/s^2] in
  ``[u_min, u_max]``; the vehicle motion layer applies the same rate and speed limits as
  to VKC and OAC.
"""

from __future__ import annotations

import gymnasium
import numpy as np

from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.layers.social_force import APPROACH, CROSS, FINISH, WAIT
from vpi_marl.params import Params
from vpi_marl.protocols import PredictionFeed
from vpi_marl.world import World


class PhaseOfPosition:
    """The crossing phase of a pedestrian at ``y`` without a state machine.

    ``approach`` before the waiting area, ``wait`` from it to the road edge, ``cross`` on
    the road, ``finish`` once the crossing is over by ``finish_rule`` (past W_lane + R_p,
    or within ``finish_tolerance`` of the far road edge).
    """

    def __init__(self, params: Params) -> None:
        if params.finish_rule == "vehicle_lane":
            self.finish_from = params.lane_width + params.ped_radius
        else:
            self.finish_from = params.road_width - params.finish_tolerance
        self.wait_from = params.wait_y - params.wait_tolerance

    def __call__(self, y: float) -> str:
        """The phase at lateral position ``y`` [m]."""
        if y >= self.finish_from:
            return FINISH
        if y >= 0.0:
            return CROSS
        if y > self.wait_from:
            return WAIT
        return APPROACH


class LearnedPedestrian:
    """The pedestrian follows the desired velocity given by the action."""

    def __init__(self, params: Params) -> None:
        limit = params.ped_max_speed
        self.action_space = gymnasium.spaces.Box(-limit, limit, shape=(2,), dtype=np.float32)
        self.k_des = params.k_des
        self.world = World(params)
        self.phase_of = PhaseOfPosition(params)
        self.vx_cmd = 0.0
        self.vy_cmd = 0.0

    @property
    def state(self) -> str:
        """The phase of the current position (:class:`PhaseOfPosition`)."""
        return self.phase_of(self.world.ped_y)

    def set_action(self, action: list[float]) -> None:
        """Store the desired velocity for the next step."""
        self.vx_cmd = float(action[0])
        self.vy_cmd = float(action[1])

    def reset(self, world: World) -> None:
        """Start by keeping the initial velocity."""
        self.world = world
        self.vx_cmd, self.vy_cmd = world.ped_vx, world.ped_vy

    def force(self, world: World, gap: float) -> tuple[float, float]:
        """k_des (v_cmd - v_p)."""
        return self.k_des * (self.vx_cmd - world.ped_vx), self.k_des * (self.vy_cmd - world.ped_vy)


class LearnedVehicle:
    """The vehicle's command is the action."""

    def __init__(self, params: Params) -> None:
        self.action_space = gymnasium.spaces.Box(
            params.u_min, params.u_max, shape=(1,), dtype=np.float32
        )
        self.u_cmd = 0.0

    def set_action(self, action: list[float]) -> None:
        """Store the command for the next step."""
        self.u_cmd = float(action[0])

    def reset(self, world: World) -> None:
        """Start with no command."""
        self.u_cmd = 0.0

    def command(self, world: World, perception: PredictionFeed) -> float:
        """The stored action."""
        return self.u_cmd


@hookimpl
def register_pedestrian_models(register: Register) -> None:
    """Register the ``learned`` pedestrian."""
    register("learned", LearnedPedestrian)


@hookimpl
def register_vehicle_controllers(register: Register) -> None:
    """Register the ``learned`` vehicle."""
    register("learned", LearnedVehicle)
