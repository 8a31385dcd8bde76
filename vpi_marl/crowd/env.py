"""crowd_crossing_v0 for B crowds at once: the core of its PettingZoo and TorchRL forms.

:class:`BatchedCrowdEnv` has the agents, spaces, observations, rewards and ends of the
card in :mod:`vpi_marl.crowd_crossing_v0`, for B episodes stepped together on
:class:`~vpi_marl.crowd.engine.CrowdSimulation`: observations ``(B, obs_dim)`` float32
per agent, actions ``(B, *action_shape)``, rewards, terminations and truncations ``(B,)``
per agent.

An agent's episode can end before its row's: a pedestrian across, a vehicle clear of
the crosswalk. It is then terminated in that step; until its row's episode ends it is
inactive there (:attr:`BatchedCrowdEnv.active` False): its action is ignored, its
reward is 0 and its ends are False. A row's episode ends with a collision (every active
agent terminated), with the time limit (every active agent truncated), or once every
road user is done.

Seeding and automatic reset are :class:`~vpi_marl.batched.env.BatchedCrossingEnv`'s:
row i draws its episodes from ``numpy.random.SeedSequence(seed, spawn_key=(i,))``;
``autoreset="next_step"`` restarts an ended row at the next step (its actions ignored,
its first observation returned with reward 0 and no end), None leaves it until
:meth:`~BatchedCrowdEnv.reset_rows`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np

from vpi_marl.batched.engine import check_num_envs, checked_rows
from vpi_marl.batched.env import PettingZooAttributes
from vpi_marl.crowd.engine import CrowdSimulation
from vpi_marl.crowd.observations import (
    PEDESTRIAN_OBS,
    VEHICLE_OBS,
    global_state,
    pedestrian_observations,
    vehicle_observations,
)
from vpi_marl.crowd.pedestrians import CrowdPedestrianSettings, progress
from vpi_marl.crowd.scenario import is_crowd, refuse_road_params
from vpi_marl.params import make_params
from vpi_marl.scenario import check_option_keys, checked_options, checked_seed
from vpi_marl.specs import LayerSpec, SpecLike

#: The reward of a road user in a collision.
COLLISION_REWARD = -100.0
#: Allowed values of ``autoreset``.
AUTORESET_MODES = ("next_step", None)
#: Bound of the observation boxes (the observations are finite and much smaller).
OBSERVATION_BOUND = 1e6


def row_generators(seed: int | None, count: int) -> list[np.random.Generator]:
    """Row i's generator: ``SeedSequence(seed, spawn_key=(i,))`` (fresh entropy if None)."""
    root = np.random.SeedSequence(seed)
    return [
        np.random.default_rng(np.random.SeedSequence(root.entropy, spawn_key=(i,)))
        for i in range(count)
    ]


def learned_agents(learned: Any, pedestrians: list[str], vehicles: list[str]) -> list[str]:
    """The agents ``learned`` names ("all", "pedestrians", "vehicles" or a list), in order.

    Raises:
        ValueError: for another value, an unknown agent, or none at all.
    """
    everyone = pedestrians + vehicles
    if learned == "all":
        chosen = everyone
    elif learned == "pedestrians":
        chosen = pedestrians
    elif learned == "vehicles":
        chosen = vehicles
    elif isinstance(learned, list | tuple) and all(isinstance(a, str) for a in learned):
        unknown = sorted(set(learned) - set(everyone))
        if unknown:
            raise ValueError(
                f"learned = {list(learned)!r}: unknown agent(s) {unknown}; this scenario's "
                f"agents are {everyone}"
            )
        chosen = [a for a in everyone if a in learned]
    else:
        raise ValueError(
            f"learned = {learned!r}: expected 'all', 'pedestrians', 'vehicles' or a list "
            "of agent names"
        )
    if not chosen:
        raise ValueError(
            f"learned = {learned!r} leaves no agent: at least one must be learned "
            "(for a plain simulation use vpi_marl.crowd.engine.CrowdSimulation)"
        )
    return chosen


def refuse_not_learned(
    actions: Mapping[str, Any], agents: Sequence[str], learned: list[str]
) -> None:
    """Raise ValueError if ``actions`` name one of ``agents`` that is not ``learned``."""
    driven = [a for a in agents if a in actions and a not in learned]
    if driven:
        raise ValueError(
            f"actions for agent(s) {driven}, which are not learned (their layers drive "
            f"them); the learned agents: {learned}"
        )


class BatchedCrowdEnv(PettingZooAttributes):
    """crowd_crossing_v0 for ``num_envs`` crowds in lockstep (see the module).

    Args:
        num_envs: B >= 1.
        preset: "paper", "reference" or a preset file.
        autoreset: "next_step" or None (see the module).
        scenario: a crowd scenario's spec (default ``crowd_crossing``).
        vehicle: every vehicle's controller, for the vehicles not learned, or a list of
            one per vehicle (vehicle_0 first: mixed traffic).
        car_following: the layer that caps it behind a leader (None or ``"none"``: none).
        predictor: how every vehicle predicts each pedestrian it perceives
            (``constant_velocity``, or ``kalman``: a filter per vehicle and pedestrian).
        pedestrian: the model of the pedestrians not learned: the crowd's social force
            model (``social_force``), or a layer with a crowd form, such as a policy
            trained in crowds (``crowd_policy`` with its ``checkpoint``).
        learned: "all", "pedestrians", "vehicles" or a list of agent names.
        pedestrian_settings: the crowd pedestrian's settings, or a mapping of them.
        time_limit: the episode length [s].
        **params: parameter overrides of the preset, but the road's (``num_lanes``,
            ``lane_width``: the scenario's settings).

    Raises:
        ValueError: for a bad argument, naming it and what is allowed.
    """

    #: PettingZoo's: the env's name; it renders nothing (render an episode of the single env).
    metadata: dict[str, Any] = {"name": "crowd_crossing_v0_batched", "render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        num_envs: int,
        preset: str = "paper",
        *,
        autoreset: str | None = "next_step",
        scenario: SpecLike = "crowd_crossing",
        vehicle: SpecLike | Sequence[SpecLike] = "oac",
        car_following: SpecLike | None = "idm",
        predictor: SpecLike = "constant_velocity",
        pedestrian: SpecLike = "social_force",
        learned: str | Sequence[str] = "all",
        pedestrian_settings: CrowdPedestrianSettings | Mapping[str, Any] | None = None,
        time_limit: float = 20.0,
        **params: Any,
    ) -> None:
        self.num_envs = check_num_envs(num_envs)
        if autoreset not in AUTORESET_MODES:
            raise ValueError(f"autoreset = {autoreset!r}: expected one of {list(AUTORESET_MODES)}")
        self.autoreset = autoreset
        if isinstance(pedestrian_settings, Mapping):
            pedestrian_settings = CrowdPedestrianSettings.from_mapping(
                dict(pedestrian_settings), "pedestrian_settings"
            )
        refuse_road_params(params)
        base = make_params(preset, time_limit=time_limit, **params)
        self.scenario_spec = LayerSpec.of("scenario", scenario)
        self.sampler = self.scenario_spec.build(base)
        if not is_crowd(self.sampler):
            raise ValueError(
                f"scenario = {self.scenario_spec.label!r} is a one-on-one scenario: run it in "
                "crossing_v0 (crowd_crossing_v0 takes crowd scenarios, such as "
                "'crowd_crossing')"
            )
        n_ped, n_veh = self.sampler.n_ped, self.sampler.n_veh
        self.pedestrians = [f"pedestrian_{i}" for i in range(n_ped)]
        self.vehicles = [f"vehicle_{j}" for j in range(n_veh)]
        self.possible_agents = learned_agents(learned, self.pedestrians, self.vehicles)
        #: Each agent's role and index among its role's road users.
        self.index = {name: ("pedestrian", i) for i, name in enumerate(self.pedestrians)}
        self.index.update({name: ("vehicle", j) for j, name in enumerate(self.vehicles)})
        chosen = set(self.possible_agents)
        self.sim = CrowdSimulation.of_scenario(
            base,
            self.sampler,
            self.num_envs,
            vehicle=vehicle,
            car_following=car_following,
            predictor=predictor,
            pedestrian=pedestrian,
            pedestrian_settings=pedestrian_settings,
            learned_pedestrians=[i for i, a in enumerate(self.pedestrians) if a in chosen],
            learned_vehicles=[j for j, a in enumerate(self.vehicles) if a in chosen],
        )
        p = self.params = self.sim.params
        ped_box = gymnasium.spaces.Box(-p.ped_max_speed, p.ped_max_speed, (2,), np.float64)
        veh_box = gymnasium.spaces.Box(p.u_min, p.u_max, (1,), np.float64)
        self.action_spaces = {
            a: ped_box if self.index[a][0] == "pedestrian" else veh_box
            for a in self.possible_agents
        }
        self.observation_spaces = {
            a: gymnasium.spaces.Box(
                -OBSERVATION_BOUND,
                OBSERVATION_BOUND,
                (PEDESTRIAN_OBS if self.index[a][0] == "pedestrian" else VEHICLE_OBS,),
                np.float32,
            )
            for a in self.possible_agents
        }
        size = 5 * n_ped + 3 * n_veh + 1
        self.state_space = gymnasium.spaces.Box(-np.inf, np.inf, (size,), np.float32)
        #: Per agent, ``(B,)``: still in its row's episode.
        self.active = {a: np.zeros(self.num_envs, dtype=bool) for a in self.possible_agents}
        self._rngs: list[np.random.Generator] = []
        self._options: dict[str, Any] = {}
        self._progress = np.zeros((self.num_envs, n_ped))
        self._ended = np.zeros(self.num_envs, dtype=bool)
        self._started = False

    @property
    def started(self) -> bool:
        """Whether :meth:`reset` has been called (the rows have generators)."""
        return self._started

    # -- spaces ---------------------------------------------------------------------------
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """One episode's observation space of ``agent``."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """One episode's action space of ``agent``."""
        return self.action_spaces[agent]

    # -- episodes -------------------------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode in every row (``options`` as the scenario's ``option_keys``).

        Raises:
            ValueError: for a seed that is not None or a non-negative int, options that
                are not a dict, or an unknown option (the scenario's).
        """
        seed, options = checked_seed(seed), checked_options(options)
        check_option_keys(options, self.sampler.option_keys)
        if seed is not None or not self._started:
            self._rngs = row_generators(seed, self.num_envs)
        self._options = options
        self._started = True
        self.reset_rows(np.arange(self.num_envs))
        return self.observations(), self.infos()

    def next_episodes(
        self, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> dict[str, np.ndarray]:
        """Every row's next episode, and the observations.

        :meth:`reset` with a seed (or the first time), else each row's next draw from
        its generator.
        """
        seed, options = checked_seed(seed), checked_options(options)
        if seed is not None or not self._started:
            return self.reset(seed=seed, options=options)[0]
        self.reset_rows(np.arange(self.num_envs), options)
        return self.observations()

    def reset_rows(
        self, rows: Sequence[int] | np.ndarray, options: Mapping[str, Any] | None = None
    ) -> None:
        """Start the next episode of each row in ``rows`` (from its own generator).

        ``options`` replaces those of :meth:`reset` from these episodes on.

        Raises:
            ValueError: for rows that are not distinct integers in ``0..B-1`` or a
                ``(B,)`` boolean mask, or an unknown option (nothing changes then).
        """
        if not self._started:
            raise RuntimeError("reset_rows() before reset(): call reset() first")
        rows = checked_rows(rows, self.num_envs)
        if options is not None:
            check_option_keys(options, self.sampler.option_keys)
            self._options = dict(options)
        if rows.size == 0:
            return
        rngs = [self._rngs[i] for i in rows.tolist()]
        scenarios = [self.sampler.sample(rng, self._options) for rng in rngs]
        self.sim.reset(rows, scenarios, rngs)
        self._progress[rows] = self._progress_now()[rows]
        for active in self.active.values():
            active[rows] = True
        self._ended[rows] = False

    def _progress_now(self) -> np.ndarray:
        """Each pedestrian's progress across the road [m]: q clipped to [0, road width]."""
        w, sim = self.sim.world, self.sim
        width = sim.road.width
        across: np.ndarray = np.clip(progress(w.ped_y, sim.from_far_side, width), 0.0, width)
        return across

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, np.ndarray],
        dict[str, np.ndarray],
        dict[str, np.ndarray],
        dict[str, Any],
    ]:
        """Advance every crowd by one step of dt (see the module for the ends).

        Returns ``(observations, rewards, terminated, truncated, infos)``, each by agent
        (``(B, obs_dim)`` and ``(B,)`` arrays) but ``infos``: ``t`` ``(B,)``,
        ``episodes``, the metrics of each row whose episode ended in this step, and
        ``terminated_rows`` / ``truncated_rows`` ``(B,)``, how the rows' episodes ended
        in this step (a collision or everyone done / the time limit).

        Raises:
            ValueError: for a missing, unknown or not learned agent, an action of the
                wrong shape, non-numeric or not finite, naming the agent and the first
                bad row; nothing is stepped.
        """
        if not self._started:
            raise RuntimeError("step() called before reset(): call reset() first")
        checked = self._checked_actions(actions)
        restart = self._ended.copy() if self.autoreset == "next_step" else None
        sim = self.sim
        ped = sim.ped_command.copy()
        veh = sim.veh_command.copy()
        for agent, values in checked.items():
            role, i = self.index[agent]
            if role == "pedestrian":
                ped[:, i] = values
            else:
                veh[:, i] = values[:, 0]
        sim.set_actions(ped[:, sim.learned_pedestrian], veh[:, sim.learned_vehicle])
        was_running = sim.running.copy()
        collided = sim.step()
        rewards = self._rewards(was_running)
        ended_rows = was_running & ~sim.running
        truncated_rows = ended_rows & ~collided & (sim.world.k >= self.params.n_steps)
        done = {"pedestrian": sim.pedestrian_done(), "vehicle": sim.vehicle_done()}
        terminated: dict[str, np.ndarray] = {}
        truncated: dict[str, np.ndarray] = {}
        for agent in self.possible_agents:
            role, i = self.index[agent]
            active = self.active[agent] & was_running
            finished = active & (done[role][:, i] | collided)
            terminated[agent] = finished
            truncated[agent] = active & ~finished & truncated_rows
            rewards[agent] = np.where(active, rewards[agent], 0.0)
            self.active[agent] &= ~finished
        episodes = {int(row): sim.metrics(int(row)) for row in np.flatnonzero(ended_rows)}
        if restart is not None and restart.any():
            self.reset_rows(np.flatnonzero(restart))
        self._ended |= ended_rows
        infos = {
            **self.infos(),
            "episodes": episodes,
            "terminated_rows": ended_rows & ~truncated_rows,
            "truncated_rows": truncated_rows,
        }
        return self.observations(), rewards, terminated, truncated, infos

    def _rewards(self, was_running: np.ndarray) -> dict[str, np.ndarray]:
        """Each agent's reward of this step (see the card), ``(B,)``."""
        sim = self.sim
        w = sim.world
        now = self._progress_now()
        ped = (now - self._progress) / sim.road.width
        ped = ped + COLLISION_REWARD * sim.ped_collided * was_running[:, None]
        self._progress = now
        v, v0 = w.veh_v, w.veh_desired_speed
        speed_error = (v0 - v) / np.maximum(v0, 1.0)
        veh = -0.1 * speed_error**2 - 0.01 * w.veh_u**2
        veh = veh + COLLISION_REWARD * sim.veh_collided * was_running[:, None]
        table = {"pedestrian": ped, "vehicle": veh}
        return {a: table[self.index[a][0]][:, self.index[a][1]] for a in self.possible_agents}

    def _checked_actions(self, actions: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """Every agent's ``(B, *shape)`` action, checked and clipped, before any is used."""
        if isinstance(actions, Mapping):
            refuse_not_learned(actions, list(self.index), self.possible_agents)
        if not isinstance(actions, Mapping) or set(actions) != set(self.possible_agents):
            given = sorted(actions) if isinstance(actions, Mapping) else actions
            raise ValueError(
                f"actions = {given!r:.80}: expected a dict with one entry per agent "
                f"{self.possible_agents}"
            )
        out = {}
        for agent in self.possible_agents:
            box = self.action_spaces[agent]
            shape = (self.num_envs, *box.shape)
            try:
                array = np.asarray(actions[agent], dtype=np.float64)
            except (TypeError, ValueError) as error:
                raise ValueError(
                    f"action for {agent!r} is not numeric; expected shape {shape}"
                ) from error
            if array.shape == (self.num_envs,) and box.shape == (1,):
                array = array[:, None]
            if array.shape != shape:
                raise ValueError(
                    f"action for {agent!r} has shape {array.shape}; expected {shape} (one row "
                    f"per episode, within [{box.low.min():g}, {box.high.max():g}])"
                )
            finite = np.isfinite(array).all(axis=1)
            if not finite.all():
                row = int(np.flatnonzero(~finite)[0])
                raise ValueError(
                    f"action for {agent!r} is not finite in row {row} ({array[row].tolist()!r})"
                )
            out[agent] = np.minimum(np.maximum(array, box.low), box.high)
        return out

    # -- what the agents see ----------------------------------------------------------------
    def observations(self) -> dict[str, np.ndarray]:
        """Each agent's observations now, ``(B, obs_dim)`` float32."""
        tables = {}
        if any(self.index[a][0] == "pedestrian" for a in self.possible_agents):
            tables["pedestrian"] = pedestrian_observations(self.sim)
        if any(self.index[a][0] == "vehicle" for a in self.possible_agents):
            tables["vehicle"] = vehicle_observations(self.sim)
        return {a: tables[self.index[a][0]][:, self.index[a][1]] for a in self.possible_agents}

    def state(self) -> np.ndarray:
        """The global state of every row (:func:`~vpi_marl.crowd.observations.global_state`)."""
        return global_state(self.sim)

    def infos(self) -> dict[str, Any]:
        """``t`` ``(B,)``: each row's time [s]."""
        return {"t": self.sim.world.t.copy()}
