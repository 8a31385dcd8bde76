"""The batched forms of the layer contracts (:mod:`vpi_marl.protocols`).

A layer offers a batched form through a ``batched(num_envs)`` method that returns an
object of the matching protocol below; each holds the per-episode state of
``num_envs`` episodes (an integral, a phase, a filter) as arrays with one row per
episode. Methods mirror the per-episode ones with arrays in place of floats:

* ``reset(rows, ...)`` starts new episodes in the rows ``rows`` (an int array) only;
* the per-step methods compute every row at once. The engine asks them for all rows,
  also rows whose episode has ended (their outputs are discarded until the row is reset),
  so they must not fail on any finite state.

Shapes: pedestrian values ``(B, n_ped)``, vehicle values ``(B, n_veh)``, the
pedestrians' tracks ``(B, n_ped, n_steps + 1, 4)`` with ``(B,)`` lengths. A layer
without ``batched`` runs through :class:`vpi_marl.batched.adapter.PerEpisodeAdapter`.
The equations are written once: the built-in layers' per-episode and batched forms call
the same functions, on floats and on arrays.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from vpi_marl.batched.state import (
    BatchedWorld,
    PedestrianPercepts,
    VehicleEstimates,
    VehiclePercepts,
)


class BatchedPredictor(Protocol):
    """Vehicle perception for B episodes."""

    def reset(self, rows: np.ndarray) -> None:
        """Forget the tracks of episodes ``rows``."""

    def predict(
        self, history: np.ndarray, length: np.ndarray, horizon: int, dt: float
    ) -> np.ndarray:
        """``(B, n_ped, horizon, 4)`` predicted states 1..horizon steps ahead.

        ``history[i, j, :length[i]]`` is episode i's observed track of pedestrian j, oldest
        first, last row = now; rows past ``length[i]`` are not part of it.
        """
        ...


class BatchedGapEstimator(Protocol):
    """Pedestrian perception for B episodes (eq. 1)."""

    def reset(self, rows: np.ndarray) -> None:
        """Forget episodes ``rows``."""

    def estimate(self, world: BatchedWorld) -> VehicleEstimates:
        """Each pedestrian's estimate of the vehicle, ``(B, n_ped)`` fields."""
        ...


class BatchedPedestrianModel(Protocol):
    """Pedestrian interaction for B episodes."""

    #: ``(B, n_ped)`` int8: each pedestrian's :class:`~vpi_marl.phases.Phase`.
    phase: np.ndarray

    def reset(self, rows: np.ndarray, percept: PedestrianPercepts) -> None:
        """Start new episodes in ``rows`` from ``percept``."""

    def force(self, percept: PedestrianPercepts) -> tuple[np.ndarray, np.ndarray]:
        """``(fx, fy)`` [N] of this step; may change :attr:`phase` for the next."""
        ...


class BatchedVehicleController(Protocol):
    """Vehicle interaction for B episodes."""

    def reset(self, rows: np.ndarray, percept: VehiclePercepts) -> None:
        """Start new episodes in ``rows`` from ``percept``."""

    def command(self, percept: VehiclePercepts) -> np.ndarray:
        """``(B, n_veh)`` commands u [m/s^2] before the actuator limits."""
        ...


class BatchedPedestrianDynamics(Protocol):
    """Pedestrian motion for B episodes."""

    def reset(self, rows: np.ndarray) -> None:
        """Start new episodes in ``rows``."""

    def advance(self, world: BatchedWorld, fx: np.ndarray, fy: np.ndarray) -> None:
        """Advance every pedestrian of ``world`` by one step.

        The engine keeps the rows that must not move.
        """


class BatchedVehicleDynamics(Protocol):
    """Vehicle motion for B episodes."""

    def reset(self, rows: np.ndarray) -> None:
        """Start new episodes in ``rows``."""

    def limit(self, world: BatchedWorld, u: np.ndarray) -> np.ndarray:
        """The commands actually applied for the requested ``u``."""
        ...

    def advance(self, world: BatchedWorld, u: np.ndarray) -> None:
        """Advance every vehicle of ``world`` by one step under the applied ``u``."""


class BatchedStochastic(Protocol):
    """A batched layer that draws random numbers: one generator per episode."""

    def reseed(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """Use ``rngs[n]`` for the episode in row ``rows[n]``."""


class BatchedEpisodeReporter(Protocol):
    """A batched layer that reports episode metrics, per episode."""

    def episode_metrics(self, row: int) -> dict[str, Any]:
        """Flat ``{name: value}`` about the episode in ``row`` so far."""
        ...


class BatchedActionDriven(Protocol):
    """A batched layer driven by RL actions: one action per episode and agent."""

    def set_action(self, actions: np.ndarray) -> None:
        """Use ``actions`` (``(B, n_agents, *action_shape)``, finite, clipped) next step."""
