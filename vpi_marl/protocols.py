"""The public contracts of the layer kinds (the table of kinds is :mod:`vpi_marl.kinds`).

Each agent is a stack of perception, interaction and motion layers (paper Fig. 2). A
layer is a plain object built once per environment by the factory registered under its
name (see :mod:`vpi_marl.hookspecs`); nothing on the per-step path goes through the
plugin manager. Factories are called as ``factory(params)`` with the resolved
:class:`~vpi_marl.params.Params`, or ``factory(params, settings)`` when the layer
registered a settings class (:mod:`vpi_marl.settings`).

Information flows only through perception: perception layers read the
:class:`~vpi_marl.world.World` and produce the estimates of the other road user;
interaction layers decide on their role's percept (:mod:`vpi_marl.percepts`), never on
the world; only motion layers write the world.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import gymnasium
import numpy as np

from vpi_marl.percepts import PedestrianPercept, VehicleEstimate, VehiclePercept
from vpi_marl.phases import Phase
from vpi_marl.scenario import Scenario
from vpi_marl.world import World


class ScenarioSampler(Protocol):
    """World set-up: draws each episode's initial conditions (the ``scenario`` kind).

    Called once per episode, before any layer's ``reset``; never during a step.
    """

    #: The draws ``options`` may fix, by key (what ``env.reset(options=...)`` takes).
    option_keys: tuple[str, ...]

    def sample(self, rng: np.random.Generator, options: Mapping[str, Any]) -> Scenario:
        """The next episode's :class:`~vpi_marl.scenario.Scenario`, drawn from ``rng`` only.

        ``options`` fixes draws by key (keys of :attr:`option_keys`); the other draws
        are made as if it were empty. Raises ``ValueError`` for an unknown key or a bad
        value, naming it and what is allowed.
        """
        ...


class CrowdScenarioSampler(Protocol):
    """A crowd's set-up (the ``scenario`` kind, for ``crowd_crossing_v0``).

    It carries its road, which tells it from a :class:`ScenarioSampler`
    (:func:`vpi_marl.crowd.scenario.is_crowd`).
    """

    #: The lanes: their width and directions (:class:`vpi_marl.crowd.scenario.Road`).
    road: Any
    n_ped: int  #: pedestrians per episode
    n_veh: int  #: vehicles per episode
    veh_lane: np.ndarray  #: ``(n_veh,)`` each vehicle's lane
    clear_x: float  #: where a vehicle's rear bumper has cleared the crosswalk [m]
    #: The draws ``options`` may fix, by key.
    option_keys: tuple[str, ...]

    def sample(self, rng: np.random.Generator, options: Mapping[str, Any]) -> Any:
        """The next episode's :class:`~vpi_marl.crowd.scenario.CrowdScenario`, from ``rng``."""
        ...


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
    """Pedestrian perception: what the pedestrian sees of the vehicle (paper eq. 1)."""

    def reset(self) -> None:
        """Forget everything about the previous episode."""

    def estimate(self, world: World) -> VehicleEstimate:
        """The vehicle's estimated contour, speed and time gap (``math.inf`` if stopped)."""
        ...


class PedestrianModel(Protocol):
    """Pedestrian interaction: decides the force on the pedestrian each step."""

    @property
    def phase(self) -> Phase:
        """The current crossing phase."""
        ...

    def reset(self, percept: PedestrianPercept) -> None:
        """Start a new episode from ``percept``."""

    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        """The force ``(fx, fy)`` [N] for this step; may change :attr:`phase` for the next."""
        ...


class VehicleController(Protocol):
    """Vehicle interaction: decides the acceleration command each step."""

    def reset(self, percept: VehiclePercept) -> None:
        """Start a new episode from ``percept``."""

    def command(self, percept: VehiclePercept) -> float:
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
    """The vehicle's view of the pedestrian: the observed track and its prediction.

    In a scenario with occluders the pedestrian may not be perceived yet
    (:attr:`all_seen` False): then ``x``, ``y``, ``vx``, ``vy`` and :meth:`current` are
    NaN, :meth:`observed` is empty and :meth:`predicted` means nothing.
    """

    #: Whether the pedestrian has been perceived (always, without occluders).
    all_seen: bool
    #: The latest observed pedestrian position x [m].
    x: float
    #: The latest observed pedestrian position y [m].
    y: float
    #: The latest observed pedestrian velocity x [m/s].
    vx: float
    #: The latest observed pedestrian velocity y [m/s].
    vy: float

    def current(self) -> np.ndarray:
        """The pedestrian state observed now, ``[x, y, vx, vy]`` (NaN if not perceived)."""
        ...

    def observed(self) -> np.ndarray:
        """Every observed state of the episode, ``(k, 4)``, oldest first (read only)."""
        ...

    def predicted(self) -> np.ndarray:
        """The configured predictor's ``(prediction_steps, 4)`` output for this step."""
        ...


@runtime_checkable
class ActionDriven(Protocol):
    """A layer that takes an RL action: its role becomes a PettingZoo agent.

    Any layer kind may take actions; the env hands each step's action to the layer
    before the step, so its output in a step is that step's action.
    """

    action_space: gymnasium.spaces.Box

    def set_action(self, action: list[Any]) -> None:
        """Use ``action`` in the next step.

        The action is finite and already clipped to the space: a list of floats (nested
        lists for a multi-dimensional space).
        """


@runtime_checkable
class Stochastic(Protocol):
    """Optional for every layer: one that draws random numbers (a noisy sensor, say).

    The host calls :meth:`reseed` at every reset, before the layer's own ``reset``,
    with a generator derived from the episode's, so that the same seed gives the same
    episode on any machine and in any number of worker processes. A layer must draw
    from nothing else.
    """

    def reseed(self, rng: np.random.Generator) -> None:
        """Use ``rng`` for this episode's random numbers."""


@runtime_checkable
class EpisodeReporter(Protocol):
    """Optional for every layer: numbers to add to the episode metrics and infos."""

    def episode_metrics(self) -> dict[str, Any]:
        """Flat ``{name: value}`` about the episode so far (e.g. ``mpc_infeasible_steps``).

        Names must not clash with the core metrics, the layers' labels (``<kind>_layer``)
        or the env's info keys (:data:`vpi_marl.metrics.RESERVED_METRICS`,
        :data:`vpi_marl.crossing_v0.INFO_NAMES`); values are numbers (or text, which
        only the richer info level shows). The experiment stores every entry.
        """
        ...


@functools.cache
def members(protocol: type) -> tuple[str, ...]:
    """The attributes and methods a protocol declares (what ``isinstance`` tests for)."""
    declared = set(vars(protocol).get("__annotations__", {}))
    declared |= {name for name in vars(protocol) if not name.startswith("_")}
    return tuple(sorted(declared))


def implements(layer: object, protocol: type) -> bool:
    """``isinstance(layer, protocol)`` for a runtime-checkable protocol, faster.

    Whether ``layer`` has every attribute and method ``protocol`` declares. Typing's
    ``isinstance`` works the protocol's members out again at every call (tens of
    microseconds on Python 3.11), and building a scenario's layers asks it about a dozen
    times.
    """
    return all(hasattr(layer, name) for name in members(protocol))
