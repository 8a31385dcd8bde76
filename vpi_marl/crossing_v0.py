"""Crossing: a vehicle and a pedestrian at an uncontrolled crossing (PettingZoo, parallel).

The IV 2020 multi-state social force framework. The pedestrian walks from the sidewalk
to a waiting area, judges the gap to the approaching vehicle and crosses a two-lane road;
the vehicle drives in the near lane and controls its longitudinal speed. Each role is a
stack of perception, interaction and motion layers chosen by registered name. The roles
whose interaction layer takes actions (``"learned"``) are the agents; a role with a
built-in interaction layer (``social_force``; ``vkc``, ``oac``, ``mpc``) is simulated
inside the environment.

==================  ===================================================================
Import              ``from vpi_marl import crossing_v0``
Agents              ``["pedestrian", "vehicle"]`` (those whose layer is learned)
Action shape        pedestrian ``(2,)``, vehicle ``(1,)``
Action values       pedestrian ``[-v_p,max, v_p,max]``, vehicle ``[u_min, u_max]``
Observation shape   pedestrian ``(10,)``, vehicle ``(11,)``
Parallel API        yes (``env()`` is the AEC version via ``parallel_to_aec``)
==================  ===================================================================

Coordinates: x along the road (the vehicle drives toward +x; the crossing line is x = 0),
y across it (the road is ``0 <= y <= num_lanes * lane_width``, the vehicle's lane is
``0 <= y <= lane_width``, the pedestrian starts at y = ``ped_start_y`` < 0).

Actions (float32 Box). Finite out-of-range actions are clipped to the space; NaN,
infinite, non-numeric or wrongly shaped actions raise ``ValueError`` (a scalar is
accepted for the vehicle's ``(1,)`` space).

=========  =====  ====================================================  ==========
agent      index  meaning                                               unit
=========  =====  ====================================================  ==========
pedestrian 0, 1   desired velocity [vx, vy]; the motion layer follows   m/s
                  it with the force k_des (v_cmd - v) under the speed
                  and acceleration limits
vehicle    0      acceleration command u; the motion layer applies the  m/s^2
                  rate limit, [u_min, u_max] and the speed bounds
=========  =====  ====================================================  ==========

Pedestrian observation (float32 Box):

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

Vehicle observation (float32 Box):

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

Rewards (:class:`vpi_marl.rewards.CrossingRewards`, replaceable with ``rewards=``):
safety (a collision penalty and a proximity penalty within d_safe, shared), efficiency
(pedestrian progress to its destination; vehicle speed tracking) and smoothness
(pedestrian acceleration; vehicle |u| and rate).

Episode end: all agents are terminated on a collision (the pedestrian's centre inside
the vehicle rectangle inflated by R_p) or when both roles are done (the pedestrian in
its ``finish`` phase and the vehicle's rear bumper past the pedestrian); all agents are
truncated at ``time_limit`` (10 s). ``infos[agent]`` carries ``ped_state``, ``gap``,
``collided``, ``distance`` and ``min_distance`` (centre to contour) [m], ``t`` [s],
``ped_done``, ``vehicle_done``, ``vehicle_speed``, ``u``, ``gap_threshold``,
``ped_desired_speed`` and whatever the simulated layers report about the episode so far
(``mpc_infeasible_steps`` for the MPC).
``infos="episode"`` replaces them by the episode's metrics so far, all floats
(:data:`EPISODE_INFO_KEYS`: ``collided`` 0/1, ``min_distance`` [m], ``mean_speed`` [m/s],
``max_abs_accel`` [m/s^2], ``waiting_time`` [s], ``accepted_gap`` [s], NaN until the
pedestrian crosses, capped at 100, and ``t`` [s]), which TorchRL's PettingZoo wrapper
turns into tensors (it cannot take the string ``ped_state``); ``infos="none"`` gives
empty dicts, the cheapest.

Arguments: ``preset`` ("paper" or "reference"), ``render_mode`` ("human",
"rgb_array" or None), ``infos`` ("full", "episode" or "none"), the layer names
``pedestrian`` ("learned", "social_force"), ``vehicle`` ("learned", "vkc", "oac",
"mpc"), ``predictor`` ("constant_velocity", "kalman"),
``gap_estimator`` ("time_gap"), ``pedestrian_dynamics`` ("point_mass"),
``vehicle_dynamics`` ("longitudinal") or any registered third-party name, ``rewards``
and any parameter of :class:`vpi_marl.params.Params` by name (``d_safe=2.5``).
``reset(seed=..., options=...)`` accepts ``d_front`` [m], ``vehicle_speed`` [m/s],
``gap_threshold`` [s] and ``ped_desired_speed`` [m/s]; anything not fixed is sampled as
in the paper. Unknown option keys raise ``ValueError`` (``strict_options=False`` turns
that into a warning, for tools that pass extra options).

Rendering: ``render_mode="rgb_array"`` makes ``render()`` return ``(H, W, 3)`` uint8
frames (224 x 720 with the presets): the road, the vehicle's contour, the pedestrian,
the waiting area, the destination, the predicted positions and a caption (time, speeds,
state, gap); ``"human"`` shows them in a pygame window at 1 / dt frames per second. The
same frames make the videos of ``vpi-marl episode --video`` (docs/visualisation.md).

``state()`` returns the global state for centralised critics (``state_space``): both
agents' positions and speeds, the pedestrian's desired speed and gap threshold, the
vehicle's desired speed and command, and the time.

Version history: v0, the first release.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from vpi_marl.layers.social_force import FINISH
from vpi_marl.observations import GAP_OBS_CAP, Observer
from vpi_marl.params import PRESETS, make_params
from vpi_marl.protocols import ActionDriven
from vpi_marl.rendering import Renderer
from vpi_marl.rewards import CrossingRewards, RewardFunction
from vpi_marl.simulation import OPTION_KEYS, Simulation, build_layers, sample_scenario

PEDESTRIAN, VEHICLE = "pedestrian", "vehicle"
ROLES: tuple[str, str] = (PEDESTRIAN, VEHICLE)

#: Allowed values of the ``infos`` argument.
INFO_LEVELS = ("full", "episode", "none")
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

metadata: dict[str, Any] = {
    "name": "crossing_v0",
    "render_modes": ["human", "rgb_array"],
    # The paper's dt; an instance's ``metadata["render_fps"]`` is its own 1 / dt.
    "render_fps": 1.0 / PRESETS["paper"].dt,
    "is_parallelizable": True,
}


def _box(low: list[float], high: list[float]) -> gymnasium.spaces.Box:
    return gymnasium.spaces.Box(
        np.array(low, dtype=np.float32), np.array(high, dtype=np.float32), dtype=np.float32
    )


class raw_env(ParallelEnv[str, np.ndarray, np.ndarray]):
    """The crossing environment; see the module docstring for the documentation card."""

    metadata = metadata

    def __init__(
        self,
        preset: str = "paper",
        render_mode: str | None = None,
        *,
        pedestrian: str = "learned",
        vehicle: str = "learned",
        predictor: str = "constant_velocity",
        gap_estimator: str = "time_gap",
        pedestrian_dynamics: str = "point_mass",
        vehicle_dynamics: str = "longitudinal",
        rewards: RewardFunction | None = None,
        strict_options: bool = True,
        infos: str = "full",
        **params: Any,
    ) -> None:
        if render_mode is not None and render_mode not in metadata["render_modes"]:
            raise ValueError(
                f"render_mode = {render_mode!r}: expected None or one of {metadata['render_modes']}"
            )
        if infos not in INFO_LEVELS:
            raise ValueError(f"infos = {infos!r}: expected one of {list(INFO_LEVELS)}")
        self.infos = infos
        self.params = make_params(preset, **params)
        #: The class metadata, with this env's frame rate: one frame per step of dt.
        self.metadata = {**metadata, "render_fps": 1.0 / self.params.dt}
        self.layers = build_layers(
            self.params,
            pedestrian=pedestrian,
            vehicle=vehicle,
            predictor=predictor,
            gap_estimator=gap_estimator,
            pedestrian_dynamics=pedestrian_dynamics,
            vehicle_dynamics=vehicle_dynamics,
        )
        self._learned: dict[str, ActionDriven] = {
            role: getattr(self.layers, role) for role in self.layers.learned_roles()
        }
        if not self._learned:
            raise ValueError(
                f"pedestrian = {pedestrian!r} and vehicle = {vehicle!r}: at least one role "
                "must be learned (for a plain simulation use vpi_marl.run_episode)"
            )
        self.possible_agents = list(self._learned)
        self.agents: list[str] = []
        self.render_mode = render_mode
        self.rewards = rewards if rewards is not None else CrossingRewards()
        self.strict_options = strict_options
        self.sim = Simulation(self.params, self.layers)
        self.observer = Observer(self.params)
        self._observation_spaces = {
            role: self._observation_space_of(role) for role in self.possible_agents
        }
        self._action_spaces: dict[str, gymnasium.spaces.Box] = {
            role: layer.action_space for role, layer in self._learned.items()
        }
        self._action_bounds = {
            role: (space.low.tolist(), space.high.tolist())
            for role, space in self._action_spaces.items()
        }
        self._state_space = self._global_state_space()
        # Constants of the per-step path, looked up once.
        p = self.params
        self._front_overhang, self._rear_overhang = p.front_overhang, p.rear_overhang
        self._ped_radius, self._ped_max_speed, self._dt = p.ped_radius, p.ped_max_speed, p.dt
        self._n_steps = p.n_steps
        self._pedestrian_learned = PEDESTRIAN in self._learned
        self._vehicle_learned = VEHICLE in self._learned
        self._observation_sizes = [
            (role, self._observation_spaces[role].shape[0]) for role in self.possible_agents
        ]
        self._rng = np.random.default_rng()
        self._renderer: Renderer | None = None
        self._started = False

    # -- spaces ------------------------------------------------------------------------
    def _observation_space_of(self, role: str) -> gymnasium.spaces.Box:
        p = self.params
        inf, vp = math.inf, p.ped_max_speed
        if role == PEDESTRIAN:
            return _box(
                [-inf, -inf, -vp, -vp, 0.0, -inf, -inf, p.v_min, p.u_min, -GAP_OBS_CAP],
                [inf, inf, vp, vp, vp, inf, inf, p.v_max, p.u_max, GAP_OBS_CAP],
            )
        horizon = p.prediction_steps * p.dt
        return _box(
            [-inf, p.v_min, 0.0, p.u_min, -inf, -inf, -vp, -vp, 0.0, 0.0, -inf],
            [inf, p.v_max, p.v_max, p.u_max, inf, inf, vp, vp, 1.0, horizon, inf],
        )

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
        w = self.sim.world
        return np.array(
            [
                w.ped_x,
                w.ped_y,
                w.ped_vx,
                w.ped_vy,
                min(w.ped_desired_speed, self._ped_max_speed),
                min(max(w.gap_threshold, -GAP_OBS_CAP), GAP_OBS_CAP),
                -(w.veh_s + self._front_overhang),
                w.veh_v,
                w.veh_desired_speed,
                w.veh_u,
                w.t,
            ],
            dtype=np.float32,
        )

    def _global_state_space(self) -> gymnasium.spaces.Box:
        p = self.params
        inf, vp = math.inf, p.ped_max_speed
        return _box(
            [-inf, -inf, -vp, -vp, 0.0, -GAP_OBS_CAP, -inf, p.v_min, 0.0, p.u_min, 0.0],
            [inf, inf, vp, vp, vp, GAP_OBS_CAP, inf, p.v_max, p.v_max, p.u_max, p.time_limit],
        )

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """The observation space of ``agent`` (the same object every call)."""
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """The action space of ``agent`` (the same object every call)."""
        return self._action_spaces[agent]

    # -- episode -----------------------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode; ``options`` fixes any of the scenario's draws.

        The keys are d_front, vehicle_speed, gap_threshold and ped_desired_speed (see the
        module docstring).
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if options and not self.strict_options:
            extra = sorted(set(options) - set(OPTION_KEYS))
            if extra:
                warnings.warn(f"ignoring unknown option(s) {extra}", stacklevel=2)
                options = {k: v for k, v in options.items() if k in OPTION_KEYS}
        scenario = sample_scenario(self.params, self._rng, options)
        self.sim.reset(scenario)
        self.rewards.reset(self.sim)
        self.agents = list(self.possible_agents)
        self._started = True
        info = self._info(self.layers.pedestrian.state, ped_done=False, vehicle_done=False)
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
        for agent in self.agents:
            if agent not in actions:
                raise ValueError(f"no action for agent {agent!r}; expected {self.agents}")
            self._learned[agent].set_action(self._checked(agent, actions[agent]))
        if len(actions) != len(self.agents):
            extra = sorted(set(actions) - set(self.agents))
            raise ValueError(f"actions for unknown agent(s) {extra}; agents: {self.agents}")

        sim = self.sim
        collided = sim.step()
        world = sim.world
        r_ped, r_veh = self.rewards(sim)
        ped_state = self.layers.pedestrian.state
        ped_done = ped_state == FINISH
        vehicle_done = world.veh_s - self._rear_overhang > world.ped_x + self._ped_radius
        terminated = collided or (ped_done and vehicle_done)
        truncated = not terminated and world.k >= self._n_steps
        agents = self.agents
        rewards = {PEDESTRIAN: r_ped, VEHICLE: r_veh}
        if len(agents) < len(rewards):
            rewards = {agent: rewards[agent] for agent in agents}
        info = self._info(ped_state, ped_done, vehicle_done)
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

    def _checked(self, agent: str, action: Any) -> list[float]:
        space = self._action_spaces[agent]
        if type(action) is np.ndarray and action.shape == space.shape and action.dtype.kind == "f":
            values = action.tolist()
        else:
            try:
                array = np.asarray(action, dtype=np.float64)
            except (TypeError, ValueError) as error:
                raise ValueError(
                    f"action for {agent!r} = {action!r} is not numeric; expected {space}"
                ) from error
            scalar_for_one = array.shape == () and space.shape == (1,)
            if array.shape != space.shape and not scalar_for_one:
                raise ValueError(f"action for {agent!r} has shape {array.shape}; expected {space}")
            values = array.reshape(space.shape).tolist()
        low, high = self._action_bounds[agent]
        clipped = []
        for value, lo, hi in zip(values, low, high):  # noqa: B905 (same length by the checks)
            if not math.isfinite(value):
                raise ValueError(
                    f"action for {agent!r} = {action!r} is not finite; expected {space}"
                )
            clipped.append(lo if value < lo else (hi if value > hi else value))
        return clipped

    # -- observations and infos --------------------------------------------------------
    def _observations(self) -> dict[str, np.ndarray]:
        sim = self.sim
        values: tuple[float, ...] = ()
        if self._pedestrian_learned:
            values = self.observer.pedestrian(sim.world, sim.gap)
        if self._vehicle_learned:
            values += self.observer.vehicle(sim.world, sim.track)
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

    def _info(self, ped_state: str, ped_done: bool, vehicle_done: bool) -> dict[str, Any]:
        if self.infos == "episode":
            return self._episode_info()
        if self.infos == "none":
            return {}
        sim = self.sim
        w = sim.world
        info = {
            "ped_state": ped_state,
            "gap": sim.gap,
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
            info.update(sim.layer_metrics())
        return info

    def _episode_info(self) -> dict[str, Any]:
        """:data:`EPISODE_INFO_KEYS`: the episode's metrics so far, as plain floats.

        At the last step they are the episode's :meth:`Simulation.metrics` values (a
        collision is 1.0, an accepted gap NaN until the pedestrian starts crossing).
        """
        sim = self.sim
        stats = sim.stats
        duration = stats.moves * self._dt
        gap = stats.accepted_gap
        return {
            "collided": 1.0 if sim.collided else 0.0,
            "min_distance": stats.min_distance,
            "mean_speed": (sim.world.veh_s - sim.initial_s) / duration
            if duration > 0.0
            else sim.world.veh_v,
            "max_abs_accel": stats.max_abs_accel,
            "waiting_time": stats.wait_steps * self._dt,
            "accepted_gap": math.nan if gap is None else min(gap, GAP_OBS_CAP),
            "t": sim.world.t,
        }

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
