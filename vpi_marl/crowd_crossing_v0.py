"""``crowd_crossing_v0``: pedestrians from both kerbs and traffic in every lane (PettingZoo).

Environment card
----------------

* **Agents**: ``pedestrian_0 ... pedestrian_{n-1}`` (the near kerb's first, then the
  far kerb's) and ``vehicle_0 ... vehicle_{k-1}`` (lane by lane from the near lane, the
  front-most of each lane first), as many as the scenario places (default
  ``crowd_crossing``: 3 + 3 pedestrians, one vehicle in each of two lanes, two-way).
  ``learned`` chooses which agents take actions: ``"all"`` (default), ``"pedestrians"``,
  ``"vehicles"`` or a list of agent names; the others are driven by their layers (the
  lane-by-lane social force pedestrian, :mod:`vpi_marl.crowd.pedestrians`; ``vehicle=``
  for every vehicle, capped by ``car_following=`` behind a leader). At least one agent
  must be learned.
* **Actions**: a pedestrian's ``Box(-v_p,max, v_p,max, (2,))``: its desired velocity
  [m/s] in its own frame (along the road, across it away from its kerb), followed with
  the relaxation k_des (v_cmd - v); a vehicle's ``Box(u_min, u_max, (1,))``: its
  command u [m/s^2], under the actuator limits. Finite values outside are clipped; NaN,
  a wrong shape, a missing or an unknown agent raise ``ValueError`` naming the agent.
  A pedestrian's action before it appears is ignored.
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
  width (1 for a whole crossing); a vehicle ``0.1 min(v, v_0) / v_0`` per step minus
  ``0.01 u^2``; a road user in a collision gets -100.
* **Episode end**: a collision terminates every agent; a pedestrian is terminated once
  it has crossed (phase finish), a vehicle once its rear bumper has cleared the
  crosswalk; the time limit (``time_limit``, default 20 s here) truncates the rest.
  ``infos[agent]`` hold ``t``; at the end each agent's info holds ``episode``, the
  crowd metrics (:meth:`vpi_marl.crowd.engine.CrowdSimulation.metrics`).
* **Seeding**: ``reset(seed=s)`` seeds the scenario's draws; the same seed gives the
  same episode.
* **Rendering**: ``rgb_array`` (and ``human`` with pygame): every vehicle, present
  pedestrian and parked car, top-down.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from vpi_marl.actions import Limits, checked, refuse_agents
from vpi_marl.crossing_v0 import check_render_mode, metadata
from vpi_marl.crowd.engine import CrowdSimulation
from vpi_marl.crowd.pedestrians import CrowdPedestrianSettings
from vpi_marl.crowd.scenario import SLOT_ROWS, SLOT_SPACING, is_crowd
from vpi_marl.params import make_params
from vpi_marl.rendering import Renderer
from vpi_marl.specs import LayerSpec, SpecLike

NEAREST_VEHICLES = 4
NEAREST_PEDESTRIANS = 4
WATCHED_PEDESTRIANS = 6
LEADER_GAP_CAP = 100.0  # [m]
COLLISION_REWARD = -100.0
PEDESTRIAN_OBS = 8 + 5 * NEAREST_VEHICLES + 5 * NEAREST_PEDESTRIANS
VEHICLE_OBS = 9 + 5 * WATCHED_PEDESTRIANS


def _nearest(distance: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the ``count`` smallest of the last axis (padded) and their mask."""
    n = distance.shape[-1]
    order = np.argsort(distance, axis=-1, kind="stable")[..., :count]
    chosen = np.take_along_axis(distance, order, -1)
    mask = np.isfinite(chosen)
    if n < count:
        pad = [(0, 0)] * (distance.ndim - 1) + [(0, count - n)]
        order = np.pad(order, pad)
        mask = np.pad(mask, pad)
    return order, mask


class raw_env(ParallelEnv[str, np.ndarray, Any]):
    """The crowd environment; see the module docstring for the documentation card."""

    metadata = {**metadata, "name": "crowd_crossing_v0"}  # noqa: RUF012 (PettingZoo's)

    def __init__(
        self,
        preset: str = "paper",
        render_mode: str | None = None,
        *,
        scenario: SpecLike = "crowd_crossing",
        vehicle: SpecLike = "oac",
        car_following: SpecLike | None = "idm",
        learned: str | Sequence[str] = "all",
        pedestrian_settings: CrowdPedestrianSettings | Mapping[str, Any] | None = None,
        time_limit: float = 20.0,
        strict_options: bool = False,
        **params: Any,
    ) -> None:
        check_render_mode(render_mode)
        if isinstance(pedestrian_settings, Mapping):
            pedestrian_settings = CrowdPedestrianSettings.from_mapping(
                dict(pedestrian_settings), "pedestrian_settings"
            )
        if not isinstance(strict_options, bool):
            raise ValueError(f"strict_options = {strict_options!r}: expected True or False")
        self.strict_options = strict_options
        base = make_params(preset, time_limit=time_limit, **params)
        self.scenario_spec = LayerSpec.of("scenario", scenario)
        self.sampler = self.scenario_spec.build(base)
        if not is_crowd(self.sampler):
            raise ValueError(
                f"scenario = {self.scenario_spec.label!r} is a one-on-one scenario: run it in "
                "crossing_v0 (crowd_crossing_v0 takes crowd scenarios, such as "
                "'crowd_crossing')"
            )
        road = self.sampler.road
        n_ped, n_veh = self.sampler.n_ped, self.sampler.n_veh
        pedestrians = [f"pedestrian_{i}" for i in range(n_ped)]
        vehicles = [f"vehicle_{j}" for j in range(n_veh)]
        self.possible_agents = pedestrians + vehicles
        chosen = self._learned(learned, pedestrians, vehicles)
        self.learned = chosen
        learned_ped = [i for i, name in enumerate(pedestrians) if name in chosen]
        learned_veh = [j for j, name in enumerate(vehicles) if name in chosen]
        self.sim = CrowdSimulation(
            base,
            road,
            self.sampler.veh_lane,
            n_ped,
            1,
            vehicle=vehicle,
            car_following=car_following,
            pedestrian_settings=pedestrian_settings,
            learned_pedestrians=learned_ped,
            learned_vehicles=learned_veh,
            clear_x=0.5 * self.sampler.settings.crosswalk_width + base.ped_radius,
        )
        self.params = p = self.sim.params
        self.metadata = {**self.metadata, "render_fps": 1.0 / p.dt}
        self.render_mode = render_mode
        self.possible_agents = [a for a in self.possible_agents if a in chosen]
        self.agents: list[str] = []
        self._index = {name: i for i, name in enumerate(pedestrians)}
        self._index.update({name: j for j, name in enumerate(vehicles)})
        ped_box = gymnasium.spaces.Box(-p.ped_max_speed, p.ped_max_speed, (2,), np.float64)
        veh_box = gymnasium.spaces.Box(p.u_min, p.u_max, (1,), np.float64)
        big = np.float32(1e6)
        self._action_spaces = {
            a: (ped_box if a.startswith("pedestrian") else veh_box) for a in self.possible_agents
        }
        self._limits = {a: Limits.of(space) for a, space in self._action_spaces.items()}
        self._observation_spaces = {
            a: gymnasium.spaces.Box(
                -big,
                big,
                (PEDESTRIAN_OBS if a.startswith("pedestrian") else VEHICLE_OBS,),
                np.float32,
            )
            for a in self.possible_agents
        }
        self._rng = np.random.default_rng()
        self._renderer: Renderer | None = None
        self._started = False
        self._rewarded = np.zeros(n_ped)

    @staticmethod
    def _learned(learned: Any, pedestrians: list[str], vehicles: list[str]) -> list[str]:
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

    # -- spaces ------------------------------------------------------------------------
    @property
    def np_random(self) -> np.random.Generator:
        """The generator of the scenario draws; ``reset(seed=...)`` replaces it."""
        return self._rng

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
        """Start an episode drawn from the scenario (``options`` as its ``option_keys``).

        An unknown option key is ignored with a warning naming it and the valid keys, or
        raises ``ValueError`` with ``strict_options=True``.
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        keys = self.sampler.option_keys
        unknown = sorted(set(options or {}) - set(keys), key=str)
        if unknown and not self.strict_options:
            warnings.warn(
                f"reset(options=...): ignoring unknown option(s) {unknown}; valid options: "
                f"{list(keys)} (strict_options=True makes this an error)",
                UserWarning,
                stacklevel=2,
            )
            options = {k: v for k, v in (options or {}).items() if k in keys}
        scenario = self.sampler.sample(self._rng, options or {})
        self.sim.reset([0], [scenario])
        self.agents = list(self.possible_agents)
        self._started = True
        self._progress = self._progress_now()
        if self.render_mode == "human":
            self.render()
        return self._observations(), {a: {"t": 0.0} for a in self.agents}

    def _progress_now(self) -> np.ndarray:
        w = self.sim.world
        far = self.sim.from_far_side[0]
        q: np.ndarray = np.where(far, self.sim.road.width - w.ped_y[0], w.ped_y[0])
        return q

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
            refuse_agents(self.agents, actions)
        sim = self.sim
        ped = np.array(sim.ped_command[0])
        veh = np.array(sim.veh_command[0])
        for agent, action in actions.items():
            value = checked(agent, self._action_spaces[agent], self._limits[agent], action)
            if agent.startswith("pedestrian"):
                ped[self._index[agent]] = value
            else:
                veh[self._index[agent]] = value[0]
        sim.set_actions(ped[None, sim.learned_pedestrian], veh[None, sim.learned_vehicle])
        sim.step()
        p = self.params
        w = sim.world
        collided = bool(sim.collided[0])
        progress = self._progress_now()
        ped_reward = (progress - self._progress) / sim.road.width
        self._progress = progress
        v, v0 = w.veh_v[0], w.veh_desired_speed[0]
        efficiency = np.where(v0 > 0.0, np.minimum(v, v0) / np.where(v0 > 0.0, v0, 1.0), 1.0)
        veh_reward = 0.1 * efficiency - 0.01 * w.veh_u[0] ** 2
        ped_done, veh_done = sim.pedestrian_done()[0], sim.vehicle_done()[0]
        truncated = not collided and int(w.k[0]) >= p.n_steps
        rewards, terminations, truncations = {}, {}, {}
        for agent in self.agents:
            i = self._index[agent]
            if agent.startswith("pedestrian"):
                reward = float(ped_reward[i]) + (
                    COLLISION_REWARD if sim.ped_collided[0, i] else 0.0
                )
                done = bool(ped_done[i])
            else:
                reward = float(veh_reward[i]) + (
                    COLLISION_REWARD if sim.veh_collided[0, i] else 0.0
                )
                done = bool(veh_done[i])
            rewards[agent] = reward
            terminations[agent] = collided or done
            truncations[agent] = truncated and not (collided or done)
        observations = self._observations()
        t = float(w.t[0])
        infos: dict[str, dict[str, Any]] = {a: {"t": t} for a in self.agents}
        ended = [a for a in self.agents if terminations[a] or truncations[a]]
        if len(ended) == len(self.agents) or not sim.running[0]:
            metrics = sim.metrics(0)
            for agent in self.agents:
                infos[agent]["episode"] = metrics
                if not (terminations[agent] or truncations[agent]):
                    truncations[agent] = True
            ended = list(self.agents)
        self.agents = [a for a in self.agents if a not in ended]
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    # -- observations --------------------------------------------------------------------
    def _observations(self) -> dict[str, np.ndarray]:
        """Each live agent's observation (see the card)."""
        sim, p = self.sim, self.params
        w = sim.world
        out: dict[str, np.ndarray] = {}
        peds = [a for a in self.agents if a.startswith("pedestrian")]
        vehs = [a for a in self.agents if a.startswith("vehicle")]
        if peds:
            table = self._pedestrian_table()
            for agent in peds:
                out[agent] = table[self._index[agent]]
        if vehs:
            table = self._vehicle_table()
            for agent in vehs:
                out[agent] = table[self._index[agent]]
        del w, p
        return out

    def _pedestrian_table(self) -> np.ndarray:
        """Every pedestrian's observation, ``(n_ped, 48)``."""
        sim = self.sim
        w, road = sim.world, sim.road
        far = sim.from_far_side[0]
        side = np.where(far, -1.0, 1.0)
        x, q = side * w.ped_x[0], np.where(far, road.width - w.ped_y[0], w.ped_y[0])
        vx, vq = side * w.ped_vx[0], side * w.ped_vy[0]
        present = sim.present[0]
        own = np.stack(
            (
                x,
                q,
                vx,
                vq,
                w.ped_desired_speed[0],
                present.astype(float),
                sim.pedestrians.lane[0] / road.lanes,
                np.full_like(x, road.width),
            ),
            axis=-1,
        )
        parts = [own]
        n_ped = len(x)
        distances = sim.distances()[0]  # (n_ped, n_veh)
        if sim.n_veh:
            x_min, x_max, y_min, y_max = (side_[0] for side_ in sim.frames.boxes(w.veh_s))
            cx, cy = 0.5 * (x_min + x_max), 0.5 * (y_min + y_max)
            vel_x = sim.frames.direction * w.veh_v[0]
            dx = side[:, None] * (cx[None, :] - w.ped_x[0][:, None])
            dq = side[:, None] * (cy[None, :] - w.ped_y[0][:, None])
            order, mask = _nearest(np.where(present[:, None], distances, np.inf), NEAREST_VEHICLES)
            fields = np.stack(
                (
                    dx,
                    dq,
                    side[:, None] * vel_x[None, :],
                    np.where(np.isfinite(distances), distances, 0.0),
                ),
                axis=-1,
            )
            chosen = np.take_along_axis(fields, order[..., None], 1)
            chosen = np.where(mask[..., None], chosen, 0.0)
            parts.append(np.concatenate((chosen, mask[..., None]), -1).reshape(n_ped, -1))
        else:
            parts.append(np.zeros((n_ped, 5 * NEAREST_VEHICLES)))
        rx = side[:, None] * (w.ped_x[0][None, :] - w.ped_x[0][:, None])
        rq = side[:, None] * (w.ped_y[0][None, :] - w.ped_y[0][:, None])
        rvx = side[:, None] * (w.ped_vx[0][None, :] - w.ped_vx[0][:, None])
        rvq = side[:, None] * (w.ped_vy[0][None, :] - w.ped_vy[0][:, None])
        apart = np.hypot(rx, rq)
        others = present[None, :] & present[:, None] & ~np.eye(n_ped, dtype=bool)
        order, mask = _nearest(np.where(others, apart, np.inf), NEAREST_PEDESTRIANS)
        fields = np.stack((rx, rq, rvx, rvq), axis=-1)
        chosen = np.take_along_axis(fields, np.minimum(order, n_ped - 1)[..., None], 1)
        chosen = np.where(mask[..., None], chosen, 0.0)
        parts.append(np.concatenate((chosen, mask[..., None]), -1).reshape(n_ped, -1))
        table: np.ndarray = np.concatenate(parts, axis=-1).astype(np.float32)
        return table

    def _vehicle_table(self) -> np.ndarray:
        """Every vehicle's observation, ``(n_veh, 39)``."""
        sim, p = self.sim, self.params
        w = sim.world
        frames = sim.frames
        front = w.veh_s[0] + p.front_overhang
        gap, speed = frames.leaders(w.veh_s, w.veh_v)
        has = np.isfinite(gap[0])
        own = np.stack(
            (
                front,
                w.veh_v[0],
                w.veh_desired_speed[0],
                w.veh_u[0],
                frames.direction,
                frames.lane.astype(float),
                np.where(has, np.minimum(gap[0], LEADER_GAP_CAP), LEADER_GAP_CAP),
                speed[0],
                has.astype(float),
            ),
            axis=-1,
        )
        x, y, vx, vy = (a[0] for a in frames.to_lane(w.ped_x, w.ped_y, w.ped_vx, w.ped_vy))
        distance = np.hypot(x - front[:, None], y - 0.5 * sim.road.lane_width)
        perceived = sim.perceived[0]
        order, mask = _nearest(np.where(perceived, distance, np.inf), WATCHED_PEDESTRIANS)
        n_ped = x.shape[-1]
        fields = np.stack((x - front[:, None], y, vx, vy), axis=-1)
        chosen = np.take_along_axis(fields, np.minimum(order, n_ped - 1)[..., None], 1)
        chosen = np.where(mask[..., None], chosen, 0.0)
        watched = np.concatenate((chosen, mask[..., None]), -1).reshape(len(front), -1)
        table: np.ndarray = np.concatenate((own, watched), axis=-1).astype(np.float32)
        return table

    def state(self) -> np.ndarray:
        """The global state (float32), for centralised critics.

        Every pedestrian's ``[x, y, vx, vy, present]``, then every vehicle's ``[s, v, u]``
        (lane frame), then t.
        """
        sim = self.sim
        w = sim.world
        ped = np.stack(
            (w.ped_x[0], w.ped_y[0], w.ped_vx[0], w.ped_vy[0], sim.present[0].astype(float)), -1
        )
        veh = np.stack((w.veh_s[0], w.veh_v[0], w.veh_u[0]), -1)
        return np.concatenate((ped.ravel(), veh.ravel(), w.t[:1])).astype(np.float32)

    @property
    def state_space(self) -> gymnasium.spaces.Box:
        """The space of :meth:`state`."""
        size = 5 * self.sim.n_ped + 3 * self.sim.n_veh + 1
        return gymnasium.spaces.Box(-np.inf, np.inf, (size,), np.float32)

    # -- rendering -----------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """``rgb_array``: an (H, W, 3) uint8 frame of every road user; ``human``: show it."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; nothing to render")
            return None
        sim, p = self.sim, self.params
        if self._renderer is None:
            depth = SLOT_ROWS * SLOT_SPACING - p.ped_start_y + 0.5
            self._renderer = Renderer(p, view_y=(-depth, sim.road.width + depth), marks=False)
        w = sim.world
        boxes = sim.frames.boxes(w.veh_s)
        x_min, x_max, y_min, y_max = (side[0].tolist() for side in boxes)
        vehicles = list(zip(x_min, x_max, y_min, y_max, strict=True))
        present = sim.present[0]
        pedestrians = [
            (float(w.ped_x[0, i]), float(w.ped_y[0, i])) for i in range(sim.n_ped) if present[i]
        ]
        scenario = sim.scenarios[0]
        occluders = scenario.occluders if scenario is not None else ()
        renderer = self._renderer
        frame = np.empty((renderer.height, renderer.width, 3), dtype=np.uint8)
        frame[: renderer.scene_height] = renderer.crowd_scene(vehicles, pedestrians, occluders)
        finished = int(sim.pedestrian_done()[0].sum())
        lines = (
            f"t = {float(w.t[0]):5.1f} s   pedestrians {int(present.sum())}/{sim.n_ped} present,"
            f" {finished} across   vehicles {sim.n_veh}",
            "collision" if sim.collided[0] else "",
        )
        frame[renderer.scene_height :] = renderer.caption(lines)
        if self.render_mode == "rgb_array":
            return frame
        title = f"crowd_crossing_v0  t = {float(w.t[0]):.1f} s"
        renderer.show(frame, self.metadata["render_fps"], title)
        return None

    def close(self) -> None:
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()


def parallel_env(**kwargs: Any) -> raw_env:
    """The parallel environment; keyword arguments as in the module docstring."""
    return raw_env(**kwargs)
