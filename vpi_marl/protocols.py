"""The public contracts of the six layer kinds.

Each agent is a stack of perception, interaction and motion layers (paper Fig. 2). A
layer is a plain object built once per environment by the factory registered under its
name (see :mod:`vpi_marl.hookspecs`); nothing on the per-step path goes through the
plugin manager. Factories are called as ``factory(params)`` with the resolved
:class:`~vpi_marl.params.Params`.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import gymnasium
import numpy as np

from vpi_marl.world import World


class Predictor(Protocol):
    """Vehicle perception: predicts the pedestrian's future states."""

    def reset(self) -> None:
        """Forget everything about the previous episode."""

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        """Predict the pedestrian's states.

        Args:
            history: ``(k, 4)`` observed pedestrian states ``[x, y, vx, vy]``, oldest
                first, last row = now (``k >= 1``).
            horizon: number of steps to predict.
            dt: step length [s].

        Returns:
            ``(horizon, 4)``: the predicted states 1..horizon steps ahead.
        """
        ...


class GapEstimator(Protocol):
    """Pedestrian perception: the time gap the pedestrian sees (paper eq. 1)."""

    def reset(self) -> None:
        """Forget everything about the previous episode."""

    def estimate(self, world: World) -> float:
        """The gap t_gap [s]; ``math.inf`` when the vehicle is stopped."""
        ...


class PedestrianModel(Protocol):
    """Pedestrian interaction: decides the force on the pedestrian each step."""

    @property
    def state(self) -> str:
        """Current phase: "approach", "wait", "cross" or "finish"."""
        ...

    def reset(self, world: World) -> None:
        """Start a new episode from ``world``."""

    def force(self, world: World, gap: float) -> tuple[float, float]:
        """The force ``(fx, fy)`` [N] for this step; may set :attr:`state` for the next."""
        ...


class VehicleController(Protocol):
    """Vehicle interaction: decides the acceleration command each step."""

    def reset(self, world: World) -> None:
        """Start a new episode from ``world``."""

    def command(self, world: World, perception: PredictionFeed) -> float:
        """The acceleration command u [m/s^2], before the actuator limits."""
        ...


class PedestrianDynamics(Protocol):
    """Pedestrian motion: integrates a force under the speed and acceleration limits."""

    def reset(self) -> None:
        """Start a new episode."""

    def advance(self, world: World, fx: float, fy: float) -> None:
        """Advance the pedestrian state in ``world`` by one step under ``(fx, fy)`` [N]."""


class VehicleDynamics(Protocol):
    """Vehicle motion: actuator limits and the longitudinal dynamics."""

    def reset(self) -> None:
        """Start a new episode."""

    def limit(self, world: World, u: float) -> float:
        """The command actually applied for a requested ``u`` [m/s^2]."""
        ...

    def advance(self, world: World, u: float) -> None:
        """Advance the vehicle state in ``world`` by one step under the applied ``u``."""


class PredictionFeed(Protocol):
    """What the simulation offers a controller: the observed track and its prediction."""

    def current(self) -> np.ndarray:
        """The pedestrian state observed now, ``[x, y, vx, vy]``."""
        ...

    def predicted(self) -> np.ndarray:
        """The configured predictor's ``(prediction_steps, 4)`` output for this step."""
        ...


@runtime_checkable
class ActionDriven(Protocol):
    """An interaction layer that takes an RL action: its role becomes a PettingZoo agent."""

    action_space: gymnasium.spaces.Box

    def set_action(self, action: list[float]) -> None:
        """Use ``action`` in the next step: finite floats, already clipped to the space."""


@runtime_checkable
class EpisodeReporter(Protocol):
    """Optional for interaction layers: numbers to add to the episode metrics and infos."""

    def episode_metrics(self) -> dict[str, Any]:
        """Flat ``{name: value}`` about the episode so far (e.g. ``mpc_infeasible_steps``)."""
        ...
