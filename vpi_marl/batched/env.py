"""crossing_v0 for B episodes at once: the core of the vectorised APIs.

:class:`BatchedCrossingEnv` has crossing_v0's agents, spaces, observations, rewards and
episode end (:mod:`vpi_marl.crossing_v0`), for B episodes stepped together on the
batched engine (:class:`~vpi_marl.batched.engine.BatchedSimulation`): observations are
``(B, obs_dim)`` float32 arrays, actions ``(B, *action_shape)``, rewards, terminations
and truncations ``(B,)``. ``crossing_v0.batched_env``, the Gymnasium vector envs and the
TorchRL env are thin layers over it.

Seeding: ``reset(seed=s)`` gives row i the generator of
``numpy.random.SeedSequence(s, spawn_key=(i,))``, and row i draws all its episodes from
it, so episode n of row i is the same whatever B is. The single env plays the same
episode with ``env.np_random = numpy.random.default_rng(SeedSequence(s, spawn_key=(i,)))``
before ``env.reset()``.

Automatic reset (``autoreset``): ``"next_step"`` (Gymnasium's default) resets an ended
row at the next :meth:`step`, which ignores that row's action and returns its first
observation with reward 0 and no end; ``"same_step"`` resets it within the step that
ended it, returning the new episode's first observation and the last one in
``infos["final_observation"]``; ``None`` leaves ended rows as they are until
:meth:`reset_rows` (TorchRL's partial resets).

Weighted scenarios (``scenario_mix``, for training): a list of ``(weight, options)``;
each new episode first picks one entry with probability proportional to its weight
(one draw from its row's generator), then draws its scenario with that entry's options
(the scenario layer's, as in ``reset(options=...)``, which take precedence), so a share
of the episodes can start in chosen cells of the grid (the rare dangerous ones). An
entry ``(w, {})`` is the plain draw. Without it the episodes are crossing_v0's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np

from vpi_marl.actions import checked_space, describe_space
from vpi_marl.batched.engine import BatchedSimulation, check_num_envs, checked_rows
from vpi_marl.batched.state import set_rows
from vpi_marl.kinds import ROLES
from vpi_marl.observations import (
    Observer,
    as_rows,
    global_state,
    observation_space,
    state_space,
)
from vpi_marl.ops import any_true
from vpi_marl.params import make_params
from vpi_marl.rewards import CrossingRewards
from vpi_marl.scenario import check_option_keys, checked_options, checked_seed
from vpi_marl.simulation import build_layers
from vpi_marl.specs import own_arguments, split_layer_kwargs

PEDESTRIAN, VEHICLE = ROLES

#: Allowed values of ``autoreset``.
AUTORESET_MODES = ("next_step", "same_step", None)


#: The batched env's keyword arguments that the envs built on it pass on as they are.
PASSED_ON = ("rewards", "scenario_mix")


def check_keywords(kwargs: Mapping[str, Any], arguments: Sequence[str]) -> None:
    """Refuse a key that is no argument of an env built on this one.

    The valid keys: the env's own ``arguments``, :data:`PASSED_ON`, the layer kinds and
    the parameters.

    Raises:
        ValueError: naming the key, a close match and every valid key.
    """
    rest = {key: value for key, value in kwargs.items() if key not in PASSED_ON}
    split_layer_kwargs(rest, (*arguments, *(a for a in PASSED_ON if a not in arguments)))


class PettingZooAttributes:
    """PettingZoo's attributes of an env of B episodes.

    Each step takes every agent's actions (an agent that has ended in a row is ignored
    in that row).
    """

    possible_agents: list[str]

    @property
    def num_agents(self) -> int:
        """How many agents each step takes actions for: every possible one."""
        return len(self.possible_agents)

    @property
    def max_num_agents(self) -> int:
        """The number of possible agents."""
        return len(self.possible_agents)

    @property
    def unwrapped(self) -> Any:
        """The env itself (no wrappers)."""
        return self

    def close(self) -> None:
        """Release nothing: the env holds numpy arrays only."""


class BatchedCrossingEnv(PettingZooAttributes):
    """crossing_v0 for ``num_envs`` episodes in lockstep (see the module).

    Args:
        num_envs: B >= 1.
        preset: "paper", "reference" or a preset file.
        autoreset: "next_step", "same_step" or None (see the module).
        rewards: a :class:`~vpi_marl.rewards.CrossingRewards` (its weights).
        scenario_mix: ``(weight, options)`` pairs to draw each episode's scenario from
            (see the module); None: crossing_v0's draw.
        **kwargs: layer specs by kind and parameter overrides, as crossing_v0 takes them
            (the defaults learn both interaction layers).

    Raises:
        ValueError: for a bad argument, naming it and what is allowed.
    """

    #: PettingZoo's: the env's name; it renders nothing (render an episode of the single env).
    metadata: dict[str, Any] = {"name": "crossing_v0_batched", "render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        num_envs: int,
        preset: str = "paper",
        *,
        autoreset: str | None = "next_step",
        rewards: CrossingRewards | None = None,
        scenario_mix: Sequence[tuple[float, Mapping[str, Any]]] | None = None,
        **kwargs: Any,
    ) -> None:
        from vpi_marl.crossing_v0 import DEFAULT_ENV_LAYERS, NoAgentsError

        self.num_envs = check_num_envs(num_envs)
        if autoreset not in AUTORESET_MODES:
            raise ValueError(f"autoreset = {autoreset!r}: expected one of {list(AUTORESET_MODES)}")
        if rewards is not None and not (
            isinstance(rewards, CrossingRewards)
            and type(rewards).__call__ is CrossingRewards.__call__
            and type(rewards).reset is CrossingRewards.reset
        ):
            raise ValueError(
                f"rewards = {rewards!r}: the batched env takes a "
                "vpi_marl.rewards.CrossingRewards (its weights; a subclass may change "
                "initial() and step(), which it calls, not __call__ or reset)"
            )
        self.autoreset = autoreset
        self.rewards = rewards if rewards is not None else CrossingRewards()
        specs, params = split_layer_kwargs(kwargs, own_arguments(BatchedCrossingEnv.__init__))
        self.params = make_params(preset, **params)
        self.layers = build_layers(self.params, **{**DEFAULT_ENV_LAYERS, **specs})
        learned = self.layers.learned()
        if not learned:
            raise NoAgentsError(
                "no layer takes actions: at least one layer must be learned, such as "
                "pedestrian='learned'",
                dict(self.layers.names),
            )
        self.sim = BatchedSimulation(self.params, self.layers, self.num_envs)
        self._sample = self.layers.scenario.sample
        self._mix = checked_mix(scenario_mix, self.layers.scenario)
        self.possible_agents = list(learned)
        self.agents = list(learned)
        self._kinds = {role: list(kinds) for role, kinds in learned.items()}
        self._boxes = {
            role: {
                kind: checked_space(kind, self.layers.names[kind], layer.action_space)
                for kind, layer in kinds.items()
            }
            for role, kinds in learned.items()
        }
        # The bounds as float64 arrays of the actions' shape: clipping float64 actions to
        # float32 bounds casts them every step (three times the cost of the clip), and to
        # bounds repeated along the rows runs a loop of a few values per row (seven times).
        self._bounds = {
            (role, kind): (_per_row(box.low, self.num_envs), _per_row(box.high, self.num_envs))
            for role, boxes in self._boxes.items()
            for kind, box in boxes.items()
        }
        self.action_spaces: dict[str, gymnasium.spaces.Space[Any]] = {
            role: next(iter(boxes.values()))
            if len(boxes) == 1
            else gymnasium.spaces.Dict(dict(boxes.items()))
            for role, boxes in self._boxes.items()
        }
        self.observation_spaces = {
            role: observation_space(self.params, role) for role in self.possible_agents
        }
        self.state_space = state_space(self.params)
        self.observer = Observer(self.params)
        self._rngs = [
            np.random.default_rng(np.random.SeedSequence(None)) for _ in range(self.num_envs)
        ]
        self._options: dict[str, Any] = {}
        self._memory: dict[str, np.ndarray] = {}
        self._ended = np.zeros(self.num_envs, dtype=bool)
        #: The actions last applied (``autoreset=None``: held in the rows that have ended).
        self._applied: list[np.ndarray] = []
        self._started = False

    # -- spaces ---------------------------------------------------------------------------
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """One episode's observation space of ``agent`` (crossing_v0's)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Space[Any]:
        """One episode's action space of ``agent`` (crossing_v0's)."""
        return self.action_spaces[agent]

    # -- episodes -------------------------------------------------------------------------
    def reset(
        self,
        seed: int | None = None,
        options: Mapping[str, Any] | None = None,
        *,
        keep_options: bool = True,
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Start an episode in every row; ``options`` fixes draws in all of them.

        The options hold for every later episode until the next reset, or, with
        ``keep_options=False``, for the episodes this reset starts only (as Gymnasium's
        vector envs take them).

        Raises:
            ValueError: for a seed that is not None or a non-negative int, options that
                are not a dict, an unknown option or a bad value (the scenario layer's).
        """
        seed, options = checked_seed(seed), checked_options(options)
        check_option_keys(options, self.layers.scenario.option_keys)
        self._sample(np.random.default_rng(0), options)  # bad values raise
        if seed is not None or not self._started:
            root = np.random.SeedSequence(seed)
            self._rngs = [
                np.random.default_rng(np.random.SeedSequence(root.entropy, spawn_key=(i,)))
                for i in range(self.num_envs)
            ]
        self._options = options
        self._started = True
        self.reset_rows(np.arange(self.num_envs))
        if not keep_options:
            self._options = {}
        return self.observations(), self.infos()

    def reset_rows(self, rows: Sequence[int] | np.ndarray) -> None:
        """Start the next episode of each row in ``rows`` (from its own generator).

        Raises:
            ValueError: for rows that are not distinct integers in ``0..B-1`` or a
                ``(B,)`` boolean mask (nothing is drawn then).
        """
        if not self._started:
            raise RuntimeError("reset_rows() before reset(): call reset() first")
        rows = checked_rows(rows, self.num_envs)
        if rows.size == 0:
            return
        rngs = [self._rngs[i] for i in rows.tolist()]
        sample = self._sample
        scenarios = [sample(rng, self._row_options(rng)) for rng in rngs]
        initial = self.rewards.initial(self.sim.start(rows, scenarios, rngs), self.params)
        shape = (len(rows), 1)
        for name, value in initial.items():
            memory = self._memory.get(name)
            if memory is None:
                memory = self._memory[name] = np.zeros((self.num_envs, 1))
            if not (type(value) is np.ndarray and value.shape == shape):
                value = np.broadcast_to(np.asarray(value, dtype=float), shape)
            set_rows(memory, rows, value)
        self._ended[rows] = False

    def _row_options(self, rng: np.random.Generator) -> dict[str, Any]:
        """The options of a row's next episode: a ``scenario_mix`` entry's, then reset's."""
        if self._mix is None:
            return self._options
        weights, entries = self._mix
        entry = entries[int(np.searchsorted(weights, rng.random(), side="right"))]
        return {**entry, **self._options}

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, np.ndarray],
        np.ndarray,
        np.ndarray,
        dict[str, Any],
    ]:
        """Advance every episode by one step of dt.

        Returns ``(observations, rewards, terminated, truncated, infos)``: observations
        and rewards by agent, ``(B, obs_dim)`` and ``(B,)``; the rest ``(B,)``.

        Raises:
            ValueError: for a missing or unknown agent, or an action of the wrong shape,
                non-numeric or not finite, naming the agent and the first bad row;
                nothing is stepped.
            RuntimeError: before :meth:`reset`.
        """
        if not self._started:
            raise RuntimeError("step() called before reset(): call reset() first")
        pending = self._checked_actions(actions)
        if self.autoreset is None:
            self._hold_ended_rows(pending)
        restart = self._ended.copy() if self.autoreset == "next_step" else None
        for set_action, values in pending:
            set_action(values)
        sim = self.sim
        was_running = sim.running.copy()
        collided = sim.step()
        r_ped, r_veh, self._memory = self.rewards.step(
            sim.world, self.params, sim.distance, collided[:, None], self._memory
        )
        if restart is not None and any_true(restart):
            # rows that were not running: their end below is False whatever their status
            self.reset_rows(restart.nonzero()[0])
        status = sim.status()
        _, ped_done, vehicle_done = status
        terminated = was_running & (collided | (ped_done & vehicle_done))
        truncated = was_running & ~terminated & (sim.world.k >= self.params.n_steps)
        sim.running &= ~terminated
        rewards = {PEDESTRIAN: r_ped[:, 0], VEHICLE: r_veh[:, 0]}
        rewards = {
            agent: np.where(was_running, rewards[agent], 0.0) for agent in self.possible_agents
        }
        ended = terminated | truncated
        observations = self.observations()
        infos = self.infos(status)
        if self.autoreset == "same_step" and ended.any():
            final = {agent: obs.copy() for agent, obs in observations.items()}
            self.reset_rows(np.flatnonzero(ended))
            observations = self.observations()
            infos = {**self.infos(), "final_observation": final, "final_info": infos}
        else:
            self._ended |= ended
        return observations, rewards, terminated, truncated, infos

    def _hold_ended_rows(self, pending: list[tuple[Any, np.ndarray]]) -> None:
        """Give the rows that have ended the actions they ended with (``autoreset=None``).

        Their actions are ignored: an action-driven perception layer (a learned gap or
        prediction) would otherwise change what an ended row observes.
        """
        ended = (~self.sim.running).nonzero()[0]
        if ended.size and len(self._applied) == len(pending):
            for (_, values), applied in zip(pending, self._applied, strict=True):
                values[ended] = applied[ended]
        self._applied = [values for _, values in pending]

    def _checked_actions(self, actions: Mapping[str, Any]) -> list[tuple[Any, np.ndarray]]:
        """Every agent's action checked (and clipped) before any is applied."""
        if not isinstance(actions, Mapping) or set(actions) != set(self.possible_agents):
            given = sorted(actions) if isinstance(actions, Mapping) else actions
            raise ValueError(
                f"actions = {given!r:.80}: expected a dict with one entry per agent "
                f"{self.possible_agents}"
            )
        pending = []
        for agent, kinds in self._kinds.items():
            action = actions[agent]
            if len(kinds) > 1:
                if not isinstance(action, Mapping) or set(action) != set(kinds):
                    raise ValueError(
                        f"action for {agent!r}: expected a dict keyed by kind {sorted(kinds)}"
                    )
                parts = [(kind, f"{agent}.{kind}", action[kind]) for kind in kinds]
            else:
                parts = [(kinds[0], agent, action)]
            for kind, name, part in parts:
                box = self._boxes[agent][kind]
                layer = self.sim.batched[kind]
                checked = self._checked(name, box, self._bounds[agent, kind], part)
                pending.append((layer.set_action, checked))
        return pending

    def _checked(
        self,
        name: str,
        box: gymnasium.spaces.Box,
        bounds: tuple[np.ndarray, np.ndarray],
        action: Any,
    ) -> np.ndarray:
        shape = (self.num_envs, *box.shape)
        try:
            given = np.asarray(action)
        except (TypeError, ValueError, RuntimeError) as error:  # ragged; a tensor with grad
            raise ValueError(
                f"action for {name!r} is not numeric; expected shape {shape} within "
                f"{describe_space(box)}"
            ) from error
        if given.dtype.kind not in "iuf":
            raise ValueError(
                f"action for {name!r} has dtype {given.dtype}; expected real numbers, shape "
                f"{shape} within {describe_space(box)}"
            )
        array = given.astype(np.float64, copy=False)
        if array.shape == (self.num_envs,) and box.shape == (1,):
            array = array[:, None]
        if array.shape != shape:
            raise ValueError(
                f"action for {name!r} has shape {array.shape}; expected {shape} (one row per "
                f"episode of {describe_space(box)})"
            )
        if not np.isfinite(array).all():
            finite = np.isfinite(array.reshape(self.num_envs, -1)).all(axis=1)
            row = int(np.flatnonzero(~finite)[0])
            raise ValueError(
                f"action for {name!r} is not finite in row {row} ({array[row].tolist()!r:.60}); "
                f"expected finite values within {describe_space(box)}"
            )
        low, high = bounds
        clipped: np.ndarray = np.minimum(np.maximum(array, low), high)[:, None]
        return clipped

    # -- what the agents see ----------------------------------------------------------------
    def observations(self) -> dict[str, np.ndarray]:
        """Each agent's observations now, ``(B, obs_dim)`` float32."""
        sim = self.sim
        out = {}
        if PEDESTRIAN in self.possible_agents:
            out[PEDESTRIAN] = as_rows(
                self.observer.pedestrian(sim.pedestrian_percept), self.num_envs
            )
        if VEHICLE in self.possible_agents:
            out[VEHICLE] = as_rows(self.observer.vehicles(sim.vehicle_percept), self.num_envs)
        return out

    def state(self) -> np.ndarray:
        """The global state of every episode, ``(B, 11)`` float32 (crossing_v0's ``state``)."""
        return as_rows(global_state(self.sim.world, self.params), self.num_envs)

    def infos(
        self, status: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    ) -> dict[str, Any]:
        """The per-row numbers of crossing_v0's step infos, ``(B,)`` arrays.

        ``status`` is the engine's :meth:`~BatchedSimulation.status` if known already.
        """
        sim = self.sim
        w = sim.world
        phase, ped_done, vehicle_done = sim.status() if status is None else status
        return {
            "ped_phase": phase.astype(np.int64),
            "gap": np.asarray(sim.pedestrian_percept.vehicle.gap)[:, 0].copy(),
            "collided": sim.collided.copy(),
            "distance": sim.distance[:, 0].copy(),
            "min_distance": sim.values["min_distance"][:, 0].copy(),
            "t": w.t.copy(),
            "ped_done": ped_done,
            "vehicle_done": vehicle_done,
            "vehicle_speed": w.veh_v[:, 0].copy(),
            "u": w.veh_u[:, 0].copy(),
            "gap_threshold": w.gap_threshold[:, 0].copy(),
            "ped_desired_speed": w.ped_desired_speed[:, 0].copy(),
        }

    def metrics(self, row: int) -> dict[str, Any]:
        """The metrics of the episode in ``row`` (so far, or as it ended).

        Raises:
            ValueError: for a row that is not an integer in ``0..B-1``.
        """
        if (
            isinstance(row, bool)
            or not isinstance(row, int | np.integer)
            or not 0 <= row < self.num_envs
        ):
            raise ValueError(f"row = {row!r:.60}: expected an integer in 0..{self.num_envs - 1}")
        return self.sim.metrics(int(row))


def _per_row(bound: np.ndarray, num_envs: int) -> np.ndarray:
    """``bound`` as float64, repeated in each of ``num_envs`` rows."""
    rows: np.ndarray = np.broadcast_to(bound.astype(np.float64), (num_envs, *bound.shape)).copy()
    return rows


def checked_mix(
    mix: Sequence[tuple[float, Mapping[str, Any]]] | None, sampler: Any
) -> tuple[np.ndarray, list[dict[str, Any]]] | None:
    """``scenario_mix`` as (cumulative probabilities, options), checked; None stays None.

    Raises:
        ValueError: for an entry that is not ``(weight, options)``, a negative or
            non-finite weight, weights summing to 0, or options the scenario layer
            ``sampler`` rejects; naming the entry.
    """
    if mix is None:
        return None
    weights, entries = [], []
    for n, entry in enumerate(mix):
        if not (isinstance(entry, Sequence) and len(entry) == 2 and isinstance(entry[1], Mapping)):
            raise ValueError(
                f"scenario_mix[{n}] = {entry!r:.80}: expected a (weight, options) pair"
            )
        weight, options = entry
        if isinstance(weight, bool) or not isinstance(weight, int | float):
            raise ValueError(f"scenario_mix[{n}] weight = {weight!r}: expected a number >= 0")
        if not (np.isfinite(weight) and weight >= 0.0):
            raise ValueError(f"scenario_mix[{n}] weight = {weight!r}: must be finite and >= 0")
        try:
            sampler.sample(np.random.default_rng(0), dict(options))
        except ValueError as error:
            raise ValueError(f"scenario_mix[{n}]: {error}") from error
        weights.append(float(weight))
        entries.append(dict(options))
    total = sum(weights)
    if not entries or total <= 0.0:
        raise ValueError(f"scenario_mix = {mix!r:.80}: expected entries whose weights sum to > 0")
    cumulative = np.cumsum(weights) / total
    cumulative[-1] = 1.0
    return cumulative, entries
