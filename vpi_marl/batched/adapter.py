"""Per-episode layers inside the batched engine: one copy per episode, stepped in turn.

A layer that implements only today's per-episode protocol (:mod:`vpi_marl.protocols`)
runs in the batched engine through :func:`adapt`: the engine keeps B copies of it, hands
each its episode's world, percept and action as floats, and gathers the outputs into
arrays. The results are those of the single-episode engine; the speed is that of B
single episodes (a one-time :class:`PerEpisodeAdapterWarning` says so). Give the layer a
``batched(num_envs)`` method to run it as arrays (docs/plugins.md).
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from vpi_marl.batched.state import (
    BatchedWorld,
    PedestrianPercepts,
    VehicleEstimates,
    VehiclePercepts,
)
from vpi_marl.batched.track import BatchedTrack
from vpi_marl.kinds import KIND
from vpi_marl.outputs import check_array, checked_command, checked_force
from vpi_marl.percepts import PedestrianPercept, VehiclePercept
from vpi_marl.phases import Phase
from vpi_marl.protocols import ActionDriven, implements, members
from vpi_marl.world import World


class PerEpisodeAdapterWarning(UserWarning):
    """A layer without a batched form runs once per episode in the batched engine."""


_warned: set[tuple[str, str]] = set()


def adapt(
    kind: str, name: str, layer: Any, num_envs: int, make: Callable[[], Any] | None = None
) -> Any:
    """The batched form of ``layer``: its own, or a :class:`PerEpisodeAdapter`.

    The adapter's copies are built by ``make`` (the layer's factory), or else copied
    from ``layer`` (``copy.deepcopy``).

    Raises:
        ValueError: if the layer has neither a batched form nor can be copied per episode.
    """
    batched = getattr(layer, "batched", None)
    stale = overridden_since(kind, layer)
    if callable(batched) and not stale:
        return batched(num_envs)
    another = make if make is not None else lambda: copy.deepcopy(layer)
    try:
        copies = [layer] + [another() for _ in range(num_envs - 1)]
    except Exception as error:
        raise ValueError(
            f"{kind} = {name!r} has no batched form (a batched(num_envs) method) and cannot "
            f"be built once per episode ({type(error).__name__}: {error}); give it a "
            "batched form, or make it copyable (copy.deepcopy) or buildable from its spec"
        ) from error
    if (kind, name) not in _warned:
        _warned.add((kind, name))
        why = (
            f"overrides {', '.join(stale)} but inherits its batched form"
            if stale
            else "has no batched form"
        )
        warnings.warn(
            f"{kind} = {name!r} {why}: the batched engine runs one copy per episode "
            "(correct, but as slow as that many single episodes; see docs/plugins.md, "
            "'The batched form')",
            PerEpisodeAdapterWarning,
            stacklevel=3,
        )
    return ADAPTERS[kind](copies, f"{kind} {name!r}")


def overridden_since(kind: str, layer: Any, form: str = "batched") -> list[str]:
    """The kind's methods a subclass redefines below the class that defines ``form``.

    A subclass of a built-in layer that changes, say, ``predict`` but not ``batched``
    would otherwise run the parent's batched form: it runs through the adapter instead
    (and a predictor's crowd form, ``filters``, is refused). ``layer``: a layer or its
    class.
    """
    classes = (layer if isinstance(layer, type) else type(layer)).__mro__
    owner = next((n for n, cls in enumerate(classes) if form in vars(cls)), None)
    if owner is None:
        return []
    methods = [*members(KIND[kind].protocol), "set_action"]
    below = classes[:owner]
    return [name for name in methods if any(name in vars(cls) for cls in below)]


class PerEpisodeAdapter:
    """B copies of a per-episode layer; ``active`` (set by the engine) says whose turn it is.

    ``label`` names the layer in messages (``"vehicle 'bad'"``, its registered name).
    """

    def __init__(self, copies: list[Any], label: str) -> None:
        self.copies = copies
        self.label = label
        self.active = np.ones(len(copies), dtype=bool)
        first = copies[0]
        if implements(first, ActionDriven):
            self.action_space = first.action_space

    def turns(self) -> list[int]:
        """The rows to step now."""
        return np.flatnonzero(self.active).tolist()

    def row_label(self, i: int) -> str:
        """The layer of row ``i``, for messages: ``"vehicle 'bad' in row 2"``."""
        return f"{self.label} in row {i}"

    def set_action(self, actions: np.ndarray) -> None:
        """Each copy's action, from ``(B, n, *shape)``."""
        for i, layer in enumerate(self.copies):
            layer.set_action(actions[i, 0].tolist())

    def reseed(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """Each reset row's copy gets its episode's generator."""
        for i, rng in zip(rows.tolist(), rngs, strict=True):
            self.copies[i].reseed(rng)

    def episode_metrics(self, row: int) -> dict[str, Any]:
        """What the copy of ``row`` reports."""
        metrics: dict[str, Any] = self.copies[row].episode_metrics()
        return metrics


def _scratch_world(world: BatchedWorld, i: int, scratch: list[World]) -> World:
    if not scratch:
        scratch.append(World(world.params))
    return world.row(i, scratch[0])


class PredictorAdapter(PerEpisodeAdapter):
    """A per-episode predictor per episode, on its episode's observed track.

    A row is predicted again when its track has grown or was reset since its last
    prediction (every time for a predictor driven by actions); the others keep theirs.
    """

    def __init__(self, copies: list[Any], label: str) -> None:
        super().__init__(copies, label)
        self._out: np.ndarray | None = None
        self._seen = np.full(len(copies), -1)
        self._acting = hasattr(self, "action_space")

    def reset(self, rows: np.ndarray) -> None:
        """Reset the copies of ``rows``."""
        for i in rows.tolist():
            self.copies[i].reset()
        self._seen[rows] = -1

    def predict(
        self, history: np.ndarray, length: np.ndarray, horizon: int, dt: float
    ) -> np.ndarray:
        """Each episode's prediction of pedestrian 0 (of its track as it is now)."""
        if self._out is None or self._out.shape[2] != horizon:
            self._out = np.zeros((len(self.copies), 1, horizon, 4))
            self._seen[:] = -1
        out = self._out
        stale = (length > 0) & ((length != self._seen) | self._acting)
        for i in np.flatnonzero(stale).tolist():
            prediction = self.copies[i].predict(history[i, 0, : length[i]], horizon, dt)
            check_array(self.row_label(i), prediction, (horizon, 4))
            out[i, 0] = prediction
        self._seen[:] = length
        return out.copy()


class GapEstimatorAdapter(PerEpisodeAdapter):
    """A per-episode gap estimator per episode, on its episode's world."""

    def __init__(self, copies: list[Any], label: str) -> None:
        super().__init__(copies, label)
        self._scratch: list[World] = []
        self._estimates: list[Any] = [None] * len(copies)

    def reset(self, rows: np.ndarray) -> None:
        """Reset the copies of ``rows``."""
        for i in rows.tolist():
            self.copies[i].reset()

    def estimate(self, world: BatchedWorld) -> VehicleEstimates:
        """Each active episode's estimate; the others keep their last one."""
        for i in self.turns():
            self._estimates[i] = self.copies[i].estimate(_scratch_world(world, i, self._scratch))
        return VehicleEstimates.stack(self._estimates)


class PedestrianAdapter(PerEpisodeAdapter):
    """A per-episode pedestrian model per episode, with a percept of its own."""

    def __init__(self, copies: list[Any], label: str) -> None:
        super().__init__(copies, label)
        self.percepts = [PedestrianPercept() for _ in copies]
        self._forces = np.zeros((len(copies), 1, 2))
        self._percept: PedestrianPercepts | None = None

    @property
    def phase(self) -> np.ndarray:
        """Each copy's phase, ``(B, 1)`` int8, with its percept brought up to date.

        A per-episode layer may read its phase off the percept it keeps (the ``learned``
        pedestrian does), which the single engine updates after every step.
        """
        if self._percept is not None:
            for i in range(len(self.copies)):
                self._sync(i, self._percept)
        return np.array([int(layer.phase) for layer in self.copies], dtype=np.int8)[:, None]

    def _sync(self, i: int, percept: PedestrianPercepts) -> PedestrianPercept:
        own = self.percepts[i]
        own.t = float(percept.t[i])
        own.x, own.y = float(percept.x[i, 0]), float(percept.y[i, 0])
        own.vx, own.vy = float(percept.vx[i, 0]), float(percept.vy[i, 0])
        own.desired_speed = float(percept.desired_speed[i, 0])
        own.gap_threshold = float(percept.gap_threshold[i, 0])
        own.vehicle = percept.vehicle.row(i)
        return own

    def reset(self, rows: np.ndarray, percept: PedestrianPercepts) -> None:
        """Start the copies of ``rows`` from their percepts."""
        self._percept = percept
        for i in rows.tolist():
            self.copies[i].reset(self._sync(i, percept))
            phase = self.copies[i].phase
            if not isinstance(phase, Phase):
                raise TypeError(
                    f"{self.row_label(i)} reports the phase {phase!r}; expected a "
                    "vpi_marl.phases.Phase"
                )

    def force(self, percept: PedestrianPercepts) -> tuple[np.ndarray, np.ndarray]:
        """Each active episode's force ``(fx, fy)``."""
        forces = self._forces
        for i in self.turns():
            force = self.copies[i].force(self._sync(i, percept))
            forces[i, 0] = checked_force(self.row_label(i), force)
        return forces[:, :, 0].copy(), forces[:, :, 1].copy()


class RowFeed:
    """Episode ``i``'s view of the batched track (a :class:`~vpi_marl.protocols.PredictionFeed`)."""

    def __init__(self, track: BatchedTrack, i: int) -> None:
        self.track, self.i = track, i

    @property
    def all_seen(self) -> bool:
        """Whether the episode's pedestrian has been perceived."""
        return not bool(self.track.waiting[self.i])

    @property
    def x(self) -> float:
        """The observed x now [m]."""
        return float(self.track.x[self.i, 0])

    @property
    def y(self) -> float:
        """The observed y now [m]."""
        return float(self.track.y[self.i, 0])

    @property
    def vx(self) -> float:
        """The observed vx now [m/s]."""
        return float(self.track.vx[self.i, 0])

    @property
    def vy(self) -> float:
        """The observed vy now [m/s]."""
        return float(self.track.vy[self.i, 0])

    def current(self) -> np.ndarray:
        """The state observed now (NaN before the pedestrian is perceived)."""
        length = self.track.length[self.i]
        if length == 0:
            return np.full(4, np.nan)
        current: np.ndarray = self.track.history[self.i, 0, length - 1]
        return current

    def observed(self) -> np.ndarray:
        """The episode's observed states."""
        return self.track.observed(self.i)

    def predicted(self) -> np.ndarray:
        """The episode's prediction."""
        predicted: np.ndarray = self.track.predicted()[self.i, 0]
        return predicted


class VehicleAdapter(PerEpisodeAdapter):
    """A per-episode vehicle controller per episode, with a percept of its own."""

    def __init__(self, copies: list[Any], label: str) -> None:
        super().__init__(copies, label)
        self.percepts: list[VehiclePercept] | None = None
        self._commands = np.zeros((len(copies), 1))

    def _sync(self, i: int, percept: VehiclePercepts) -> VehiclePercept:
        if self.percepts is None:
            self.percepts = [
                VehiclePercept(RowFeed(percept.pedestrian, n))  # type: ignore[arg-type]
                for n in range(len(self.copies))
            ]
        own = self.percepts[i]
        own.t = float(percept.t[i])
        own.s, own.front = float(percept.s[i, 0]), float(percept.front[i, 0])
        own.v, own.u = float(percept.v[i, 0]), float(percept.u[i, 0])
        own.desired_speed = float(percept.desired_speed[i, 0])
        return own

    def reset(self, rows: np.ndarray, percept: VehiclePercepts) -> None:
        """Start the copies of ``rows`` from their percepts."""
        for i in rows.tolist():
            self.copies[i].reset(self._sync(i, percept))

    def command(self, percept: VehiclePercepts) -> np.ndarray:
        """Each active episode's command."""
        commands = self._commands
        for i in self.turns():
            u = self.copies[i].command(self._sync(i, percept))
            commands[i, 0] = checked_command(self.row_label(i), u)
        return commands.copy()


class PedestrianDynamicsAdapter(PerEpisodeAdapter):
    """A per-episode pedestrian motion layer per episode, on its episode's world."""

    def __init__(self, copies: list[Any], label: str) -> None:
        super().__init__(copies, label)
        self._scratch: list[World] = []

    def reset(self, rows: np.ndarray) -> None:
        """Reset the copies of ``rows``."""
        for i in rows.tolist():
            self.copies[i].reset()

    def advance(self, world: BatchedWorld, fx: np.ndarray, fy: np.ndarray) -> None:
        """Advance each active episode's pedestrian."""
        for i in self.turns():
            own = _scratch_world(world, i, self._scratch)
            self.copies[i].advance(own, float(fx[i, 0]), float(fy[i, 0]))
            world.set_row(i, own)


class VehicleDynamicsAdapter(PedestrianDynamicsAdapter):
    """A per-episode vehicle motion layer per episode, on its episode's world."""

    def limit(self, world: BatchedWorld, u: np.ndarray) -> np.ndarray:
        """Each active episode's applied command."""
        out = u.copy()
        for i in self.turns():
            own = _scratch_world(world, i, self._scratch)
            out[i, 0] = self.copies[i].limit(own, float(u[i, 0]))
        return out

    def advance(self, world: BatchedWorld, u: np.ndarray) -> None:  # type: ignore[override]
        """Advance each active episode's vehicle."""
        for i in self.turns():
            own = _scratch_world(world, i, self._scratch)
            self.copies[i].advance(own, float(u[i, 0]))
            world.set_row(i, own)


#: The adapter of each kind.
ADAPTERS: dict[str, type[PerEpisodeAdapter]] = {
    "gap_estimator": GapEstimatorAdapter,
    "pedestrian": PedestrianAdapter,
    "pedestrian_dynamics": PedestrianDynamicsAdapter,
    "predictor": PredictorAdapter,
    "vehicle": VehicleAdapter,
    "vehicle_dynamics": VehicleDynamicsAdapter,
}
