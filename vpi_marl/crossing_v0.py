"""Crossing: a vehicle and a pedestrian at an uncontrolled crossing (PettingZoo, parallel).

The IV 2020 multi-state social force framework. The pedestrian walks from the sidewalk
to a waiting area, judges the gap to the approaching vehicle and crosses a two-lane road;
the vehicle drives in the near lane and controls its longitudinal speed. Each role is a
stack of perception, interaction and motion layers, each chosen by a layer spec: a
registered name or ``{"type": name, **settings}``. A role is an agent when any of its
layers takes actions (``"learned"``, registered for every kind); a role whose layers all
are built-in (``social_force``; ``vkc``, ``oac``, ``mpc``) is simulated inside the
environment. The defaults learn both interaction layers.

==================  ===================================================================
Import              ``from vpi_marl import crossing_v0``
Agents              ``["pedestrian", "vehicle"]`` (the roles with a learned layer)
Action shape        pedestrian ``(2,)``, vehicle ``(1,)`` (defaults; see Actions)
Action values       pedestrian ``[-v_p,max, v_p,max]``, vehicle ``[u_min, u_max]``
Observation shape   pedestrian ``(10,)``, vehicle ``(11,)``
Parallel API        yes (``env()`` is the AEC version via ``parallel_to_aec``)
==================  ===================================================================

Coordinates: x along the road (the vehicle drives toward +x; the crossing line is x = 0),
y across it (the road is ``0 <= y <= num_lanes * lane_width``, the vehicle's lane is
``0 <= y <= lane_width``, the pedestrian starts at y = ``ped_start_y`` < 0).

Actions (float32). The action of an agent is the output of its learned layer, one
``Box`` per layer; an agent that learns several layers (``vehicle="learned",
predictor="learned"``) takes a ``Dict`` keyed by kind, each entry that layer's ``Box``.
Finite out-of-range values are clipped to the space; NaN, infinite, non-numeric or
wrongly shaped actions, and a ``Dict`` action missing a kind, raise ``ValueError``
naming the agent and its space (a scalar is accepted for a ``(1,)`` space).

======================  ===========  ========================================  ===========
layer (kind = learned)  shape        meaning                                   unit
======================  ===========  ========================================  ===========
pedestrian              (2,)         desired velocity [vx, vy] in +-v_p,max;   m/s
                                     followed with the force k_des (v_cmd - v)
                                     under the speed and acceleration limits
gap_estimator           (1,)         the time gap t_gap the pedestrian         s
                                     perceives, in [-100, 100]
pedestrian_dynamics     (2,)         the pedestrian's acceleration [ax, ay] in  m/s^2
                                     +-a_p,max, under point_mass's limits (the
                                     interaction layer's force is not used)
vehicle                 (1,)         acceleration command u in [u_min, u_max];  m/s^2
                                     the motion layer applies the rate limit,
                                     [u_min, u_max] and the speed bounds
predictor               (N, 4)       the predicted pedestrian states 1..N      m, m/s
                                     steps ahead (N = prediction_steps): x, y
                                     relative to the observed position now
                                     (row n within +-v_p,max n dt), vx, vy in
                                     +-v_p,max
vehicle_dynamics        (1,)         the applied command u in [u_min, u_max],  m/s^2
                                     through the actuator limits (the
                                     controller's command is not used)
======================  ===========  ========================================  ===========

An action-driven perception layer's output in a step is that step's action (it is asked
again after the actions are handed over).

Pedestrian observation (float32 Box), from the pedestrian's percept (its gap
estimator's view of the vehicle):

=====  ========================================================  ======  ===============
index  meaning                                                   unit    bounds
=====  ========================================================  ======  ===============
0, 1   own position x, y                                         m       +-inf
2, 3   own velocity vx, vy                                       m/s     +-v_p,max
4      own desired walking speed v0                              m/s     [0, v_p,max]
5      vehicle front bumper minus own x                          m       +-inf
6      vehicle rear bumper minus own x                           m       +-inf
7      vehicle speed                                             m/s     [v_min, v_max]
8      vehicle control applied in the last step                  m/s^2   [u_min, u_max]
9      gap estimate t_gap (clipped; +100 when stopped)           s       [-100, 100]
=====  ========================================================  ======  ===============

Vehicle observation (float32 Box), from the vehicle's percept (the observed pedestrian
track and its predictor's output):

=====  ========================================================  ======  ===============
index  meaning                                                   unit    bounds
=====  ========================================================  ======  ===============
0      distance from the front bumper to the crossing line       m       +-inf
1      own speed v                                               m/s     [v_min, v_max]
2      own desired speed v_0,veh                                 m/s     [0, v_max]
3      own control applied in the last step                      m/s^2   [u_min, u_max]
4      pedestrian x minus own front bumper                       m       +-inf
5      pedestrian y                                              m       +-inf
6, 7   pedestrian velocity vx, vy                                m/s     +-v_p,max
8      1 if the predictor's trajectory obstructs the lane        -       [0, 1]
9      time until the first obstructing predicted state          s       [0, T_pred]
       (T_pred = prediction_steps dt if none)
10     that state's target minus own front bumper (0 if none)    m       +-inf
=====  ========================================================  ======  ===============

In a scenario with occluders (Euro NCAP's CPNCO-50), a pedestrian the vehicle has not
perceived yet reads as one standing far behind and off the road: 4-7 are ``(-100, -10, 0, 0)``
(:data:`vpi_marl.observations.UNSEEN_PEDESTRIAN`) and nothing obstructs.

Rewards (:class:`vpi_marl.rewards.CrossingRewards`, replaceable with ``rewards=``):
safety (a collision penalty and a proximity penalty within d_safe, shared), efficiency
(pedestrian progress to its destination; vehicle speed tracking) and smoothness
(pedestrian acceleration; vehicle |u| and rate).

Episode end: all agents are terminated on a collision (the pedestrian's centre inside
the vehicle rectangle inflated by R_p) or when both roles are done (the pedestrian in
its finish phase and the vehicle's rear bumper past the pedestrian); all agents are
truncated at ``time_limit`` (10 s).

Infos (``infos=``), the same dict for every agent:

* ``"step"`` (the default), numbers only (what TorchRL's PettingZoo wrapper and vector
  wrappers need): ``ped_phase`` (the pedestrian's phase, :class:`vpi_marl.phases.Phase`,
  an ``int``: 0 approach, 1 wait, 2 cross, 3 finish), ``gap`` [s] (``inf`` when the
  vehicle is stopped), ``collided``, ``distance`` and ``min_distance`` (centre to
  contour) [m], ``t`` [s], ``ped_done``, ``vehicle_done``, ``vehicle_speed`` [m/s],
  ``u`` [m/s^2], ``gap_threshold`` [s], ``ped_desired_speed`` [m/s], and the numeric
  entries the layers report about the episode so far (``mpc_infeasible_steps`` for the
  MPC; NaN where a layer reports None, so the keys never change);
* ``"full"``: the same with ``ped_state`` (the phase's name) and every entry the layers
  report, text included;
* ``"episode"``: the episode's metrics so far, all floats (:data:`EPISODE_INFO_KEYS`:
  ``collided`` 0/1, ``min_distance`` [m], ``mean_speed`` [m/s], ``max_abs_accel``
  [m/s^2], ``waiting_time`` [s], ``accepted_gap`` [s], NaN until the pedestrian
  crosses, capped at 100, and ``t`` [s]);
* ``"none"``: empty dicts, the cheapest.

Arguments: ``preset`` ("paper", "reference" or a preset file), ``render_mode`` (None,
"rgb_array", or "human" with the ``human`` extra), ``infos`` (above), ``rewards``,
``strict_options``, a layer spec for any kind (:data:`vpi_marl.kinds.KINDS`):
``pedestrian`` ("learned", "social_force", "ppo", "policy", "ncap_target"), ``vehicle``
("learned", "vkc", "oac", "mpc", "idm", "ppo", "policy"), ``gap_estimator`` ("time_gap",
"learned"), ``predictor`` ("constant_velocity", "kalman", "learned"),
``pedestrian_dynamics`` ("point_mass", "learned"), ``vehicle_dynamics`` ("longitudinal",
"learned"), ``scenario`` (the
episodes' initial conditions: "paper_crossing", the default, or a Euro NCAP test such as
"ncap_cpna_25"), or any registered third-party name, each also as ``{"type": name,
**settings}`` (``predictor={"type": "kalman", "sigma_a": 0.5}``); and any parameter of
:class:`vpi_marl.params.Params` by name (``d_safe=2.5``). ``reset(seed=...,
options=...)`` fixes the scenario's draws by key (its ``option_keys``; the paper's
crossing: ``d_front`` [m], ``vehicle_speed`` [m/s], ``gap_threshold`` [s] and
``ped_desired_speed`` [m/s]); anything not fixed is sampled as in the paper. An unknown
option key is ignored with a ``UserWarning`` naming it and the valid keys;
``strict_options=True`` makes it a ``ValueError``.

Rendering: ``render_mode="rgb_array"`` makes ``render()`` return ``(H, W, 3)`` uint8
frames (224 x 720 with the presets): the road, the vehicle's contour, the pedestrian,
the waiting area, the destination, the predicted positions and a caption (time, speeds,
phase, gap); ``"human"`` shows them in a pygame window at 1 / dt frames per second. The
``metadata["render_modes"]`` list "human" only where pygame is installed (the ``human``
extra). The same frames make the videos of ``vpi-marl episode --video``
(docs/visualisation.md).

``state()`` returns the global state for centralised critics (``state_space``): both
agents' positions and speeds, the pedestrian's desired speed and gap threshold, the
vehicle's desired speed and command, and the time.

Version history: v0, the first release. Since vpi_marl 0.2: layer specs and learned
layers of every kind, numeric default infos (``infos="step"``), unknown reset options
warned about rather than refused.
"""

from __future__ import annotations

import importlib.util
import math
import numbers
import warnings
from typing import TYPE_CHECKING, Any

import gymnasium
import numpy as np
from gymnasium.error import DependencyNotInstalled
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from vpi_marl.actions import AgentActions, checked, refuse_agents
from vpi_marl.kinds import ROLES
from vpi_marl.observations import (
    GAP_OBS_CAP,
    Observer,
    global_state,
    observation_space,
    state_space,
)
from vpi_marl.ops import minimum, select
from vpi_marl.params import PRESETS, make_params
from vpi_marl.phases import Phase
from vpi_marl.rendering import Renderer
from vpi_marl.rewards import CrossingRewards, RewardFunction
from vpi_marl.scenario import checked_options, checked_seed
from vpi_marl.simulation import Simulation, build_layers
from vpi_marl.specs import own_arguments, split_layer_kwargs

if TYPE_CHECKING:
    from vpi_marl.batched.env import BatchedCrossingEnv

PEDESTRIAN, VEHICLE = ROLES

#: Allowed values of the ``infos`` argument.
INFO_LEVELS = ("step", "full", "episode", "none")
#: The keys of ``infos="step"`` (the default), all numbers; the simulated layers'
#: numeric episode metrics follow them.
STEP_INFO_KEYS = (
    "ped_phase",
    "gap",
    "collided",
    "distance",
    "min_distance",
    "t",
    "ped_done",
    "vehicle_done",
    "vehicle_speed",
    "u",
    "gap_threshold",
    "ped_desired_speed",
)
#: The env's own info names, which no layer may report.
INFO_NAMES: frozenset[str] = frozenset(STEP_INFO_KEYS) | {"ped_state"}
#: The keys of ``infos="episode"``: the episode's metrics so far, as floats.
EPISODE_INFO_KEYS = (
    "collided",
    "min_distance",
    "mean_speed",
    "max_abs_accel",
    "waiting_time",
    "accepted_gap",
    "t",
)


def episode_info(
    collided: Any,
    min_distance: Any,
    duration: Any,
    travelled: Any,
    speed: Any,
    max_abs_accel: Any,
    waiting_time: Any,
    accepted_gap: Any,
    t: Any,
) -> dict[str, Any]:
    """:data:`EPISODE_INFO_KEYS` from the episode's statistics (floats, or arrays of B).

    The mean speed is the distance ``travelled`` over the ``duration`` (the speed now
    before the first move); the accepted gap is NaN until the pedestrian crosses, capped
    at :data:`~vpi_marl.observations.GAP_OBS_CAP`.
    """
    moved = duration > 0.0
    return {
        "collided": collided,
        "min_distance": min_distance,
        "mean_speed": select(moved, travelled / select(moved, duration, 1.0), speed),
        "max_abs_accel": max_abs_accel,
        "waiting_time": waiting_time,
        "accepted_gap": minimum(accepted_gap, GAP_OBS_CAP),
        "t": t,
    }


#: Whether ``render_mode="human"`` can be offered: it needs pygame (the ``human`` extra).
HUMAN_RENDERING = importlib.util.find_spec("pygame") is not None

metadata: dict[str, Any] = {
    "name": "crossing_v0",
    "render_modes": ["human", "rgb_array"] if HUMAN_RENDERING else ["rgb_array"],
    # The paper's dt; an instance's ``metadata["render_fps"]`` is its own 1 / dt.
    "render_fps": 1.0 / PRESETS["paper"].dt,
    "is_parallelizable": True,
}

#: The layers of a role that the env learns by default: both interaction layers.
DEFAULT_ENV_LAYERS: dict[str, str] = {PEDESTRIAN: "learned", VEHICLE: "learned"}


class NoAgentsError(ValueError):
    """No layer takes actions: the env would have no agent (use ``run_episode`` instead).

    ``names`` are the layers chosen, by kind.
    """

    def __init__(self, message: str, names: dict[str, str]) -> None:
        super().__init__(message)
        self.names = names

    def __reduce__(self) -> tuple[type[NoAgentsError], tuple[str, dict[str, str]]]:
        """Pickled with its names (an env built in a worker process)."""
        return type(self), (str(self), self.names)


def check_render_mode(render_mode: str | None) -> None:
    """Raise unless ``render_mode`` is None or one this installation can render.

    Raises:
        ValueError: for an unknown mode.
        gymnasium.error.DependencyNotInstalled: for ``"human"`` without pygame.
    """
    if render_mode is None or render_mode in metadata["render_modes"]:
        return
    if render_mode == "human":
        raise DependencyNotInstalled(
            "render_mode = 'human' needs pygame: pip install 'vpi-marl[human]' "
            f"(available here: None, {', '.join(map(repr, metadata['render_modes']))})"
        )
    raise ValueError(
        f"render_mode = {render_mode!r}: expected None or one of {metadata['render_modes']}"
    )


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real)


class raw_env(ParallelEnv[str, np.ndarray, Any]):
    """The crossing environment; see the module docstring for the documentation card."""

    metadata = metadata

    def __init__(
        self,
        preset: str = "paper",
        render_mode: str | None = None,
        *,
        rewards: RewardFunction | None = None,
        strict_options: bool = False,
        infos: str = "step",
        **kwargs: Any,
    ) -> None:
        check_render_mode(render_mode)
        if not isinstance(strict_options, bool):
            raise ValueError(f"strict_options = {strict_options!r}: expected True or False")
        if rewards is not None and not (
            callable(rewards) and callable(getattr(rewards, "reset", None))
        ):
            raise ValueError(
                f"rewards = {rewards!r}: expected a reward function, callable with the "
                "simulation and with a reset(sim) method (see vpi_marl.rewards.CrossingRewards)"
            )
        if infos not in INFO_LEVELS:
            raise ValueError(f"infos = {infos!r}: expected one of {list(INFO_LEVELS)}")
        self.infos = infos
        specs, params = split_layer_kwargs(kwargs, own_arguments(raw_env.__init__))
        self.params = make_params(preset, **params)
        #: The class metadata, with this env's frame rate: one frame per step of dt.
        self.metadata = {**metadata, "render_fps": 1.0 / self.params.dt}
        self.layers = build_layers(self.params, **{**DEFAULT_ENV_LAYERS, **specs})
        learned = self.layers.learned()
        if not learned:
            chosen = ", ".join(f"{k} = {n!r}" for k, n in self.layers.names.items())
            raise NoAgentsError(
                f"no layer takes actions ({chosen}): at least one layer must be learned, "
                "such as pedestrian='learned' (for a plain simulation use "
                "vpi_marl.run_episode)",
                dict(self.layers.names),
            )
        self._actions = {
            role: AgentActions(role, layers, self.layers.names) for role, layers in learned.items()
        }
        self.possible_agents = list(learned)
        self.agents: list[str] = []
        self.render_mode = render_mode
        self.rewards = rewards if rewards is not None else CrossingRewards()
        self.strict_options = strict_options
        self.sim = Simulation(self.params, self.layers)
        self.observer = Observer(self.params)
        self._observation_spaces = {
            role: observation_space(self.params, role) for role in self.possible_agents
        }
        self._action_spaces = {role: actions.space for role, actions in self._actions.items()}
        self._single_actions = {role: actions.single for role, actions in self._actions.items()}
        self._state_space = state_space(self.params)
        # Constants of the per-step path, looked up once.
        p = self.params
        self._dt = p.dt
        self._n_steps = p.n_steps
        self._pedestrian_learned = PEDESTRIAN in learned
        self._vehicle_learned = VEHICLE in learned
        self._observation_sizes = [
            (role, self._observation_spaces[role].shape[0]) for role in self.possible_agents
        ]
        self._rng = np.random.default_rng()
        self._renderer: Renderer | None = None
        self._started = False

    # -- spaces ------------------------------------------------------------------------
    @property
    def np_random(self) -> np.random.Generator:
        """The generator of the scenario draws; ``reset(seed=...)`` replaces it."""
        return self._rng

    @np_random.setter
    def np_random(self, generator: np.random.Generator) -> None:
        self._rng = generator

    @property
    def state_space(self) -> gymnasium.spaces.Box:
        """The space of :meth:`state`."""
        return self._state_space

    def state(self) -> np.ndarray:
        """The global state, for centralised critics (float32).

        ``[x_p, y_p, vx_p, vy_p, v0, tau_gap, d_front, v, v_0,veh, u, t]``: the pedestrian's
        position [m], velocity [m/s], desired speed [m/s] and gap threshold [s] (clipped to
        +-100), the vehicle's front bumper to crossing line [m], speed, desired speed
        [m/s], last applied command [m/s^2], and the time [s].
        """
        return np.array(global_state(self.sim.world, self.params), dtype=np.float32)

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """The observation space of ``agent`` (the same object every call)."""
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Space[Any]:
        """The action space of ``agent`` (the same object every call).

        A ``Box``, or a ``Dict`` keyed by kind when the agent learns several layers.
        """
        return self._action_spaces[agent]

    # -- episode -----------------------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode; ``options`` fixes any of the scenario's draws.

        The keys are d_front, vehicle_speed, gap_threshold and ped_desired_speed (see the
        module docstring). An unknown key is ignored with a warning naming it and the
        valid keys, or raises ``ValueError`` with ``strict_options=True``.

        Raises:
            ValueError: for a seed that is not None or a non-negative int, or options
                that are not a dict.
        """
        seed, options = checked_seed(seed), checked_options(options)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        sampler = self.layers.scenario
        if options:
            keys = sampler.option_keys
            unknown = sorted(set(options) - set(keys), key=str)
            if unknown and not self.strict_options:
                warnings.warn(
                    f"reset(options=...): ignoring unknown option(s) {unknown}; valid "
                    f"options: {list(keys)} (strict_options=True makes this an error)",
                    UserWarning,
                    stacklevel=2,
                )
                options = {k: v for k, v in options.items() if k in keys}
        scenario = sampler.sample(self._rng, options or {})
        self.sim.reset(scenario, self._rng)
        self.rewards.reset(self.sim)
        self.agents = list(self.possible_agents)
        self._started = True
        info = self._info(*self.sim.status())
        if self.render_mode == "human":
            self.render()
        return self._observations(), self._infos_of(info, self.agents)

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Advance both roles by one step of ``dt``."""
        if not self._started:
            raise RuntimeError("step() called before reset(): call reset() first")
        if not self.agents:
            raise RuntimeError("step() called after the episode ended: call reset() first")
        pending = []  # every action checked before any is applied
        for agent in self.agents:
            if agent not in actions:
                refuse_agents(self.agents, actions)
            single = self._single_actions[agent]
            if single is None:
                pending += self._actions[agent].check(actions[agent])
            else:  # AgentActions.check, without the call
                set_action, box, limits = single
                pending.append((set_action, checked(agent, box, limits, actions[agent])))
        if len(actions) != len(self.agents):
            refuse_agents(self.agents, actions)
        for set_action, values in pending:
            set_action(values)

        sim = self.sim
        collided = sim.step()
        r_ped, r_veh = self.rewards(sim)
        phase, ped_done, vehicle_done = sim.status()
        terminated = collided or (ped_done and vehicle_done)
        truncated = not terminated and sim.world.k >= self._n_steps
        agents = self.agents
        rewards = {PEDESTRIAN: r_ped, VEHICLE: r_veh}
        if len(agents) < len(rewards):
            rewards = {agent: rewards[agent] for agent in agents}
        info = self._info(phase, ped_done, vehicle_done)
        result = (
            self._observations(),
            rewards,
            dict.fromkeys(agents, terminated),
            dict.fromkeys(agents, truncated),
            self._infos_of(info, agents),
        )
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return result

    # -- observations and infos --------------------------------------------------------
    def _observations(self) -> dict[str, np.ndarray]:
        sim = self.sim
        values: tuple[float, ...] = ()
        if self._pedestrian_learned:
            values = self.observer.pedestrian(sim.pedestrian_percept)
        if self._vehicle_learned:
            values += self.observer.vehicle(sim.vehicle_percept)
        # One float32 array for both roles, handed out as views: one allocation a step.
        flat = np.array(values, dtype=np.float32)
        out = {}
        start = 0
        for agent, size in self._observation_sizes:
            out[agent] = flat[start : start + size]
            start += size
        return out

    @staticmethod
    def _infos_of(info: dict[str, Any], agents: list[str]) -> dict[str, dict[str, Any]]:
        """One copy of ``info`` per agent (none needed when it is empty)."""
        if not info:
            return {agent: {} for agent in agents}
        return {agent: dict(info) for agent in agents}

    def _info(self, phase: Phase, ped_done: bool, vehicle_done: bool) -> dict[str, Any]:
        if self.infos == "episode":
            return self._episode_info()
        if self.infos == "none":
            return {}
        sim = self.sim
        w = sim.world
        info: dict[str, Any] = {
            "ped_phase": phase,
            "gap": sim.pedestrian_percept.vehicle.gap,
            "collided": sim.collided,
            "distance": sim.distance,
            "min_distance": sim.stats.min_distance,
            "t": w.t,
            "ped_done": ped_done,
            "vehicle_done": vehicle_done,
            "vehicle_speed": w.veh_v,
            "u": w.veh_u,
            "gap_threshold": w.gap_threshold,
            "ped_desired_speed": w.ped_desired_speed,
        }
        if sim.reporters:
            reported = sim.layer_metrics(INFO_NAMES)
            if self.infos == "full":
                info.update(reported)
            else:  # numbers only; a missing value is NaN, so the keys stay the same
                for name, value in reported.items():
                    if value is None:
                        info[name] = math.nan
                    elif _is_number(value):
                        info[name] = value
        if self.infos == "full":
            info["ped_state"] = phase.label
        return info

    def _episode_info(self) -> dict[str, Any]:
        """:data:`EPISODE_INFO_KEYS`: the episode's metrics so far, as plain floats.

        At the last step they are the episode's :meth:`Simulation.metrics` values (a
        collision is 1.0, an accepted gap NaN until the pedestrian starts crossing).
        """
        sim = self.sim
        stats = sim.stats
        gap = stats.accepted_gap
        return episode_info(
            float(sim.collided),
            stats.min_distance,
            stats.moves * self._dt,
            sim.world.veh_s - sim.initial_s,
            sim.world.veh_v,
            stats.max_abs_accel,
            stats.wait_steps * self._dt,
            math.nan if gap is None else gap,
            sim.world.t,
        )

    # -- rendering ---------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """``rgb_array``: an (H, W, 3) uint8 frame; ``human``: show it, return None.

        The frame is :class:`vpi_marl.rendering.Renderer`'s, the same as in the videos
        of ``vpi-marl episode --video`` (docs/visualisation.md); ``human`` mode shows it
        at real time (1 / dt frames per second).
        """
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; nothing to render")
            return None
        if self._renderer is None:
            self._renderer = Renderer(self.params)
        frame = self._renderer.frame(self.sim)
        if self.render_mode == "rgb_array":
            return frame
        title = f"crossing_v0  t = {self.sim.world.t:.1f} s"
        self._renderer.show(frame, self.metadata["render_fps"], title)
        return None

    def close(self) -> None:
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()


def parallel_env(**kwargs: Any) -> raw_env:
    """The parallel environment; keyword arguments as in the module docstring."""
    return raw_env(**kwargs)


def env(**kwargs: Any) -> Any:
    """The AEC version of :func:`parallel_env` (``parallel_to_aec``)."""
    return parallel_to_aec(parallel_env(**kwargs))


def batched_env(num_envs: int, **kwargs: Any) -> BatchedCrossingEnv:
    """``num_envs`` episodes at once on the batched engine, as dicts of agent -> arrays.

    :class:`vpi_marl.batched.env.BatchedCrossingEnv`: this env's agents, spaces,
    observations, rewards and episode end for B episodes, with ``(B, ...)`` arrays and
    automatic reset (``autoreset="next_step"``, ``"same_step"`` or None); keyword
    arguments as :func:`parallel_env` takes them, besides ``render_mode``,
    ``strict_options`` and ``infos``.
    """
    from vpi_marl.batched.env import BatchedCrossingEnv

    return BatchedCrossingEnv(num_envs, **kwargs)
