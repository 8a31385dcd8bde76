"""``crowd_crossing_v0``: pedestrians from both kerbs and traffic in every lane (PettingZoo).

Environment card
----------------

* **Agents**: ``pedestrian_0 ... pedestrian_{n-1}`` (the near kerb's first, then the
  far kerb's) and ``vehicle_0 ... vehicle_{k-1}`` (lane by lane from the near lane, the
  front-most of each lane first), as many as the scenario places (default
  ``crowd_crossing``: 3 + 3 pedestrians, one vehicle in each of two lanes, two-way).
  ``learned`` chooses which agents take actions: ``"all"`` (default), ``"pedestrians"``,
  ``"vehicles"`` or a list of agent names; the others are driven by their layers
  (``pedestrian=``: the lane-by-lane social force pedestrian by default,
  :mod:`vpi_marl.crowd.pedestrians`, or a policy trained in crowds, ``crowd_policy``
  with its ``checkpoint``, :mod:`vpi_marl.crowd.policy`; ``vehicle=``
  for every vehicle, or a list of one per vehicle, capped by ``car_following=`` behind a
  leader, each predicting the pedestrians it perceives with ``predictor=``:
  ``constant_velocity`` by default, or ``kalman``, a filter per vehicle and pedestrian).
  At least one agent must be learned.
* **Actions**: a pedestrian's ``Box(-v_p,max, v_p,max, (2,))``: its desired velocity
  [m/s] in its own frame (along the road, across it away from its kerb), followed with
  the relaxation k_des (v_cmd - v); a vehicle's ``Box(u_min, u_max, (1,))``: its
  command u [m/s^2], under the actuator limits. Finite values outside are clipped; NaN,
  a wrong shape, a missing, unknown or not learned agent raise ``ValueError`` naming
  the agent. A pedestrian's action before it appears is ignored (it appears at its spawn
  time once its disc is clear of every present pedestrian's, and never if it is still
  waiting for its slot when the episode ends: its ``present`` stays 0, its reward 0).
* **Observations** (float32, fixed size, masked entries zero):

  - pedestrian (48): own ``[x, q, vx, vq, v0, present, lane / lanes, road width]`` in its
    frame (x along the road, mirrored for the far kerb; q its progress across the road
    from its kerb) [m, m/s]; then the 4 nearest vehicles, each ``[dx, dq, v_x, distance,
    mask]`` (centre relative to the pedestrian [m], its velocity along the road in the
    pedestrian's frame [m/s], distance to its contour [m]); then the 4 nearest present
    pedestrians, each ``[dx, dq, dvx, dvq, mask]``.
  - vehicle (39): own ``[front, v, v_0,veh, u, direction, lane, leader gap, leader speed,
    has leader]`` (front bumper to the crossing line along its direction, negative
    before it [m], speeds [m/s], last command [m/s^2], +1 / -1, lane index, the gap to
    the vehicle ahead capped at 100 m, its speed); then the 6 nearest perceived
    pedestrians, each ``[x - front, y, vx, vy, mask]`` in its lane's frame
    (:mod:`vpi_marl.crowd.vehicles`).
* **Rewards**: a pedestrian gets its progress across the road per step over the road
  width, counted from kerb to far kerb only (q clipped to ``[0, road width]``): 1 for a
  whole crossing whatever its spawn row, nothing for walking on the pavement; a
  vehicle ``-0.1 ((v_0 - v) / max(v_0, 1 m/s))^2`` per step (its speed's distance
  from the desired one, below or above, as crossing_v0's speed term; a vehicle that
  waits pays for every step until its episode ends) minus ``0.01 u^2``; a road user in
  a collision gets -100.
* **Episode end**: a collision terminates every agent; a pedestrian is terminated once
  it has crossed (phase finish), a vehicle once its rear bumper has cleared the
  crosswalk; the time limit (``time_limit``, default 20 s here) truncates the rest.
  ``infos[agent]`` hold ``t``; at the end each agent's info holds ``episode``, the
  crowd metrics (:meth:`vpi_marl.crowd.engine.CrowdSimulation.metrics`).
* **Seeding and options**: ``reset(seed=s)`` seeds the scenario's draws; the same seed
  gives the same episode, row 0's of ``batched_env(B).reset(seed=s)`` whatever B is.
  ``reset(options=...)`` takes the scenario's option keys (``crowd_crossing``'s:
  ``d_front``, every lane's first vehicle's front bumper to the crossing line [m], and
  ``vehicle_speed``, every vehicle's speed [m/s]); an unknown key is ignored with a
  warning, or refused with ``strict_options=True``.
* **Batched**: ``crowd_crossing_v0.batched_env(B)`` steps B crowds as dicts of agent ->
  ``(B, ...)`` arrays with automatic reset (:mod:`vpi_marl.crowd.env`);
  ``vpi_marl.torchrl.CrowdCrossingEnv`` is the same as a native TorchRL env.
* **Rendering**: ``rgb_array`` (and ``human`` with pygame): every vehicle, present
  pedestrian and parked car, top-down. The view is fixed for an episode and holds
  every road user where it starts (60 m of road or more, symmetric about the
  crossing: the frames of episodes with vehicles far out are wider), so a vehicle
  stays in view until it has driven as far past the crossing, long after its episode
  ended.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from vpi_marl.actions import Limits, checked, refuse_agents
from vpi_marl.crossing_v0 import check_render_mode, metadata
from vpi_marl.crowd.env import BatchedCrowdEnv, refuse_not_learned
from vpi_marl.crowd.observations import PEDESTRIAN_OBS, VEHICLE_OBS
from vpi_marl.crowd.pedestrians import CrowdPedestrianSettings
from vpi_marl.crowd.scenario import SLOT_ROWS, SLOT_SPACING
from vpi_marl.rendering import Renderer
from vpi_marl.scenario import checked_options, checked_seed
from vpi_marl.specs import SpecLike

#: The least x range [m] of a crowd's frames: both directions' approaches.
CROWD_VIEW_X = (-30.0, 30.0)
#: The view's half-width grows in steps of this [m] (frame widths of 240 px, a multiple
#: of the video codecs' 16) to hold every road user of an episode's start with
#: VIEW_MARGIN [m] to spare.
VIEW_STEP = 10.0
VIEW_MARGIN = 2.0

__all__ = ["PEDESTRIAN_OBS", "VEHICLE_OBS", "batched_env", "env", "parallel_env", "raw_env"]


class raw_env(ParallelEnv[str, np.ndarray, Any]):
    """The crowd environment; see the module docstring for the documentation card."""

    metadata = {**metadata, "name": "crowd_crossing_v0"}  # noqa: RUF012 (PettingZoo's)

    def __init__(
        self,
        preset: str = "paper",
        render_mode: str | None = None,
        *,
        scenario: SpecLike = "crowd_crossing",
        vehicle: SpecLike | Sequence[SpecLike] = "oac",
        car_following: SpecLike | None = "idm",
        predictor: SpecLike = "constant_velocity",
        pedestrian: SpecLike = "social_force",
        learned: str | Sequence[str] = "all",
        pedestrian_settings: CrowdPedestrianSettings | Mapping[str, Any] | None = None,
        time_limit: float = 20.0,
        strict_options: bool = False,
        **params: Any,
    ) -> None:
        check_render_mode(render_mode)
        if not isinstance(strict_options, bool):
            raise ValueError(f"strict_options = {strict_options!r}: expected True or False")
        self.strict_options = strict_options
        self.base = BatchedCrowdEnv(
            1,
            preset,
            autoreset=None,
            scenario=scenario,
            vehicle=vehicle,
            car_following=car_following,
            predictor=predictor,
            pedestrian=pedestrian,
            learned=learned,
            pedestrian_settings=pedestrian_settings,
            time_limit=time_limit,
            **params,
        )
        self.sim = self.base.sim
        self.params = self.base.params
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.params.dt}
        self.render_mode = render_mode
        self.possible_agents = list(self.base.possible_agents)
        self.agents: list[str] = []
        self._limits = {a: Limits.of(space) for a, space in self.base.action_spaces.items()}
        self._renderer: Renderer | None = None
        self._started = False

    # -- spaces ------------------------------------------------------------------------
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """The observation space of ``agent`` (the same object every call)."""
        return self.base.observation_space(agent)

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """The action space of ``agent`` (the same object every call)."""
        return self.base.action_space(agent)

    @property
    def state_space(self) -> gymnasium.spaces.Box:
        """The space of :meth:`state`."""
        return self.base.state_space

    def state(self) -> np.ndarray:
        """The global state (float32), for centralised critics.

        Every pedestrian's ``[x, y, vx, vy, present]``, then every vehicle's ``[s, v, u]``
        (lane frame), then t.
        """
        state: np.ndarray = self.base.state()[0]
        return state

    # -- episode -----------------------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode drawn from the scenario (``options`` as its ``option_keys``).

        ``reset(seed=s)`` plays the episodes of row 0 of ``batched_env(B).reset(seed=s)``.
        An unknown option key is ignored with a warning naming it and the valid keys, or
        raises ``ValueError`` with ``strict_options=True``.
        """
        seed, options = checked_seed(seed), checked_options(options)
        keys = self.base.sampler.option_keys
        unknown = sorted(set(options) - set(keys), key=str)
        if unknown and not self.strict_options:
            warnings.warn(
                f"reset(options=...): ignoring unknown option(s) {unknown}; valid options: "
                f"{list(keys)} (strict_options=True makes this an error)",
                UserWarning,
                stacklevel=2,
            )
            options = {k: v for k, v in options.items() if k in keys}
        observations = self.base.next_episodes(seed, options)
        self.agents = list(self.possible_agents)
        self._started = True
        if self.render_mode == "human":
            self.render()
        return {a: obs[0] for a, obs in observations.items()}, {a: {"t": 0.0} for a in self.agents}

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Advance every road user by one step of dt."""
        if not self._started:
            raise RuntimeError("step() called before reset(): call reset() first")
        if not self.agents:
            raise RuntimeError("step() called after the episode ended: call reset() first")
        if set(actions) != set(self.agents):
            refuse_not_learned(actions, list(self.base.index), self.possible_agents)
            refuse_agents(self.agents, actions)
        rows = {}
        for agent in self.possible_agents:
            if agent in actions:
                space = self.base.action_spaces[agent]
                rows[agent] = np.asarray(
                    checked(agent, space, self._limits[agent], actions[agent]), dtype=float
                )[None]
            else:  # ended earlier: ignored
                rows[agent] = np.zeros((1, *self.base.action_spaces[agent].shape))
        observations, rewards, terminated, truncated, infos = self.base.step(rows)
        t = float(infos["t"][0])
        live = self.agents
        out_infos: dict[str, dict[str, Any]] = {a: {"t": t} for a in live}
        terms = {a: bool(terminated[a][0]) for a in live}
        truncs = {a: bool(truncated[a][0]) for a in live}
        episode = infos["episodes"].get(0)
        if episode is None and all(terms[a] or truncs[a] for a in live):
            episode = self._run_to_end(rows)
        if episode is not None:
            for agent in live:
                out_infos[agent]["episode"] = episode
        self.agents = [a for a in live if not (terms[a] or truncs[a])]
        if self.render_mode == "human":
            self.render()
        return (
            {a: observations[a][0] for a in live},
            {a: float(rewards[a][0]) for a in live},
            terms,
            truncs,
            out_infos,
        )

    def _run_to_end(self, idle: dict[str, np.ndarray]) -> dict[str, Any]:
        """The crowd's episode run on to its end once every learned agent has ended.

        Their actions are ignored from then on (``idle``); the episode's metrics.
        """
        while True:
            _, _, _, _, infos = self.base.step(idle)
            if 0 in infos["episodes"]:
                episode: dict[str, Any] = infos["episodes"][0]
                return episode

    # -- rendering -----------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """``rgb_array``: an (H, W, 3) uint8 frame of every road user; ``human``: show it."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; nothing to render")
            return None
        self._renderer = crowd_renderer(self.sim, 0, self._renderer)
        frame = crowd_frame(self._renderer, self.sim, 0)
        if self.render_mode == "rgb_array":
            return frame
        title = f"crowd_crossing_v0  t = {float(self.sim.world.t[0]):.1f} s"
        self._renderer.show(frame, self.metadata["render_fps"], title)
        return None

    def close(self) -> None:
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()


def crowd_view_x(sim: Any, row: int) -> tuple[float, float]:
    """The x range [m] of the frames of crowd ``row``'s episode (a CrowdSimulation's).

    Symmetric about the crossing, :data:`CROWD_VIEW_X` or wider, by :data:`VIEW_STEP`, so
    as to hold every vehicle, parked car and pedestrian where the episode starts. No
    vehicle is ever farther upstream than at the start, so each stays in view until it
    has driven as far past the crossing (its episode ended when it cleared the
    crosswalk).
    """
    scenario = sim.scenarios[row]
    boxes = [*scenario.vehicle_boxes(sim.params, sim.road), *scenario.occluders]
    reach = max([abs(x) for box in boxes for x in box[:2]] + np.abs(scenario.ped_x).tolist())
    half = max(CROWD_VIEW_X[1], VIEW_STEP * math.ceil((reach + VIEW_MARGIN) / VIEW_STEP))
    return (-half, half)


def crowd_renderer(sim: Any, row: int, current: Renderer | None = None) -> Renderer:
    """A renderer for crowd ``row``'s episode: both kerbs' spawn slots, :func:`crowd_view_x`.

    ``current`` if it has that view already (else it is closed); no paper marks.
    """
    view_x = crowd_view_x(sim, row)
    if current is not None and current.view_x == view_x:
        return current
    if current is not None:
        current.close()
    p = sim.params
    depth = SLOT_ROWS * SLOT_SPACING - p.ped_start_y + 0.5
    return Renderer(p, view_y=(-depth, sim.road.width + depth), marks=False, view_x=view_x)


def crowd_frame(renderer: Renderer, sim: Any, row: int) -> np.ndarray:
    """An (H, W, 3) uint8 frame of crowd ``row`` of ``sim`` (a CrowdSimulation)."""
    w = sim.world
    x_min, x_max, y_min, y_max = (side[row].tolist() for side in sim.frames.boxes(w.veh_s))
    vehicles = list(zip(x_min, x_max, y_min, y_max, strict=True))
    present = sim.present[row]
    pedestrians = [
        (float(w.ped_x[row, i]), float(w.ped_y[row, i])) for i in range(sim.n_ped) if present[i]
    ]
    scenario = sim.scenarios[row]
    occluders = scenario.occluders if scenario is not None else ()
    frame = np.empty((renderer.height, renderer.width, 3), dtype=np.uint8)
    frame[: renderer.scene_height] = renderer.crowd_scene(vehicles, pedestrians, occluders)
    finished = int(sim.pedestrian_done()[row].sum())
    lines = (
        f"t = {float(w.t[row]):5.1f} s   pedestrians {int(present.sum())}/{sim.n_ped} present, "
        f"{finished} across   vehicles {sim.n_veh}",
        "collision" if sim.collided[row] else "",
    )
    frame[renderer.scene_height :] = renderer.caption(lines)
    return frame


def parallel_env(**kwargs: Any) -> raw_env:
    """The parallel environment; keyword arguments as in the module docstring."""
    return raw_env(**kwargs)


def env(**kwargs: Any) -> Any:
    """The AEC version of :func:`parallel_env` (``parallel_to_aec``)."""
    return parallel_to_aec(parallel_env(**kwargs))


def batched_env(num_envs: int, **kwargs: Any) -> BatchedCrowdEnv:
    """``num_envs`` crowds at once, as dicts of agent -> arrays (automatic reset).

    :class:`vpi_marl.crowd.env.BatchedCrowdEnv`: this env's agents, spaces,
    observations, rewards and ends for B episodes with ``(B, ...)`` arrays; keyword
    arguments as :func:`parallel_env` takes them, besides ``render_mode`` and
    ``strict_options``, and ``autoreset`` ("next_step" or None).
    """
    return BatchedCrowdEnv(num_envs, **kwargs)
