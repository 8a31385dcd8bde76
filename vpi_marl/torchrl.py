"""crossing_v0 as a native TorchRL env: B episodes in one ``EnvBase`` (the ``rl`` extra).

:class:`CrossingEnv` steps B episodes at once on one
:class:`~vpi_marl.batched.env.BatchedCrossingEnv` and hands TorchRL its arrays as
tensors, with no per-episode Python loop: ``batch_size=[B]``, one group per learned
role, each with an agent axis of size 1 (the vehicle's observation ``("vehicle",
"observation")`` is ``[B, 1, 11]``, its action ``("vehicle", "action")`` ``[B, 1, 1]``;
the pedestrian's ``[B, 1, 10]`` and ``[B, 1, 2]``). A role that learns several layers
(``predictor="learned"``) has one action entry per kind, ``("vehicle", "action",
kind)``, as TorchRL's PettingZoo wrapper gives it. Each group has its ``reward``,
``done``, ``terminated`` and ``truncated`` ``[B, 1, 1]`` (both roles' episode ends
together) and, with ``infos``, an ``info`` entry of ``[B, 1]`` floats; the root has
``done``/``terminated``/``truncated`` ``[B, 1]`` and the global ``state`` ``[B, 11]``
(for a centralised critic). The specs are the single episode's spaces, float32.

Resets: ``"_reset"`` (``[B, 1]``) resets only its rows, in one call; without it every
row is reset. Seeding: ``set_seed(s)`` gives row i the generator of
``numpy.random.SeedSequence(s, spawn_key=(i,))``, as ``BatchedCrossingEnv.reset(seed=s)``
does, and the next reset starts the episodes drawn from them (row i's first episode is
the single env's with ``env.np_random = numpy.random.default_rng(SeedSequence(s,
spawn_key=(i,)))``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np

try:
    import torch
    from tensordict import TensorDict, TensorDictBase
    from torchrl.data import Bounded, Categorical, Composite, TensorSpec, Unbounded
    from torchrl.envs import EnvBase
except ImportError as error:  # without the rl extra (tests/test_torchrl_native.py)
    raise ImportError(
        "vpi_marl.torchrl needs torch, torchrl and tensordict: install the rl extra, "
        "pip install 'vpi-marl[rl]'"
    ) from error

from vpi_marl.batched.env import BatchedCrossingEnv, check_keywords
from vpi_marl.crossing_v0 import EPISODE_INFO_KEYS, STEP_INFO_KEYS, episode_info
from vpi_marl.rewards import CrossingRewards
from vpi_marl.specs import own_arguments

#: The values of ``infos`` and their keys: the step infos (crossing_v0's ``infos="step"``
#: without the layers' own metrics), the episode's metrics so far (its ``"episode"``), none.
INFO_LEVELS: dict[str, tuple[str, ...]] = {
    "step": STEP_INFO_KEYS,
    "episode": EPISODE_INFO_KEYS,
    "none": (),
}

#: The end flags of every group and of the root.
DONE_KEYS = ("done", "terminated", "truncated")


def box_spec(box: gymnasium.spaces.Box, shape: tuple[int, ...], device: torch.device) -> TensorSpec:
    """A float32 spec of ``shape`` with ``box``'s bounds (``Unbounded`` if it has none)."""
    low = np.array(np.broadcast_to(box.low, box.shape), dtype=np.float32)
    high = np.array(np.broadcast_to(box.high, box.shape), dtype=np.float32)
    if np.isneginf(low).all() and np.isposinf(high).all():
        return Unbounded(shape=shape, dtype=torch.float32, device=device)
    return Bounded(
        low=torch.as_tensor(low, dtype=torch.float32).expand(shape),
        high=torch.as_tensor(high, dtype=torch.float32).expand(shape),
        shape=shape,
        dtype=torch.float32,
        device=device,
    )


def action_spec(
    space: gymnasium.spaces.Space[Any], group: tuple[int, ...], device: torch.device
) -> TensorSpec:
    """An agent's action spec: a ``Box``'s, or a ``Dict``'s entries by kind, for ``group``."""
    if isinstance(space, gymnasium.spaces.Box):
        return box_spec(space, (*group, *space.shape), device)
    if isinstance(space, gymnasium.spaces.Dict):
        parts = {kind: action_spec(part, group, device) for kind, part in space.spaces.items()}
        return Composite(parts, shape=group, device=device)
    raise TypeError(f"action space {space!r}: expected a Box or a Dict of Boxes")


def done_specs(shape: tuple[int, ...], device: torch.device) -> dict[str, TensorSpec]:
    """``done``, ``terminated`` and ``truncated`` booleans of ``shape``."""
    return {
        key: Categorical(n=2, shape=shape, dtype=torch.bool, device=device) for key in DONE_KEYS
    }


#: The kinds of spec a group has.
GROUP_SPECS = ("observation", "action", "reward", "done")


def group_specs(
    observation: dict[str, TensorSpec],
    action: TensorSpec,
    group: tuple[int, ...],
    device: torch.device,
) -> dict[str, Composite]:
    """A group's ``observation``, ``action``, ``reward`` and ``done`` specs (``group``-shaped)."""
    return {
        "observation": Composite(observation, shape=group, device=device),
        "action": Composite({"action": action}, shape=group, device=device),
        "reward": Composite(
            {"reward": Unbounded(shape=(*group, 1), dtype=torch.float32, device=device)},
            shape=group,
            device=device,
        ),
        "done": Composite(done_specs((*group, 1), device), shape=group, device=device),
    }


def set_specs(
    env: EnvBase, groups: dict[str, dict[str, Composite]], state: gymnasium.spaces.Box
) -> None:
    """``env``'s four root specs from its groups' (:func:`group_specs`) and its state space."""
    b, device = env.batch_size[0], env.device
    entries = {kind: {role: specs[kind] for role, specs in groups.items()} for kind in GROUP_SPECS}
    env.observation_spec = Composite(
        {**entries["observation"], "state": box_spec(state, (b, *state.shape), device)},
        shape=(b,),
        device=device,
    )
    env.action_spec = Composite(entries["action"], shape=(b,), device=device)
    env.reward_spec = Composite(entries["reward"], shape=(b,), device=device)
    env.done_spec = Composite(
        {**done_specs((b, 1), device), **entries["done"]}, shape=(b,), device=device
    )


def episode_infos(env: BatchedCrossingEnv) -> dict[str, np.ndarray]:
    """crossing_v0's ``infos="episode"`` for every row, ``(B,)`` arrays."""
    sim = env.sim
    w = sim.world
    dt = env.params.dt
    info: dict[str, np.ndarray] = episode_info(
        sim.collided.astype(float),
        sim.values["min_distance"][:, 0],
        sim.counts["moves"][:, 0] * dt,
        (w.veh_s - sim.initial_s)[:, 0],
        w.veh_v[:, 0],
        sim.values["max_abs_accel"][:, 0],
        sim.counts["wait_steps"][:, 0] * dt,
        sim.events["accepted_gap"][:, 0],
        w.t,
    )
    return info


def refuse_autoreset(kwargs: Mapping[str, Any]) -> None:
    """Refuse ``autoreset``: the TorchRL envs reset ended rows through ``"_reset"``."""
    if "autoreset" in kwargs:
        raise ValueError(
            f"autoreset = {kwargs['autoreset']!r:.60}: the TorchRL env resets ended rows "
            'itself, those of the "_reset" mask that reset() is given (a collector\'s '
            "partial resets); leave it out"
        )


def restarts_every_row(kwargs: Mapping[str, Any], rows: np.ndarray | None, num_envs: int) -> bool:
    """Whether ``reset(seed=..., options=...)`` asks for every row's next episode so.

    Raises:
        ValueError: for another keyword, or a seed or options with a partial
            ``"_reset"`` mask (they apply to every row).
    """
    unknown = sorted(set(kwargs) - {"seed", "options"})
    if unknown:
        raise ValueError(
            f"reset() got {unknown}: its keyword arguments are seed (every row reseeded, "
            "as set_seed does) and options (the scenario's draws, in every row)"
        )
    given = {key: value for key, value in kwargs.items() if value is not None}
    if given and rows is not None and len(rows) < num_envs:
        raise ValueError(
            f"reset({', '.join(f'{k}=...' for k in given)}) restarts every row, but the "
            f'"_reset" mask asks for rows {rows.tolist()!r:.60} only'
        )
    return bool(given)


class CrossingEnv(EnvBase):  # type: ignore[misc]
    """crossing_v0 for ``num_envs`` episodes as a TorchRL env (see the module).

    Args:
        num_envs: B >= 1.
        preset: "paper", "reference" or a preset file.
        device: where the tensors go (the engine runs on the CPU).
        infos: "step" (the default), "episode" or "none" (:data:`INFO_LEVELS`).
        rewards: a :class:`~vpi_marl.rewards.CrossingRewards` (its weights).
        **kwargs: layer specs by kind and parameter overrides, as crossing_v0 takes them
            (the defaults learn both interaction layers).

    Raises:
        ValueError: for a bad argument, naming it and what is allowed.
    """

    def __init__(
        self,
        num_envs: int = 1,
        preset: str = "paper",
        *,
        device: str | torch.device = "cpu",
        infos: str = "step",
        rewards: CrossingRewards | None = None,
        **kwargs: Any,
    ) -> None:
        if infos not in INFO_LEVELS:
            raise ValueError(f"infos = {infos!r}: expected one of {list(INFO_LEVELS)}")
        refuse_autoreset(kwargs)
        check_keywords(kwargs, own_arguments(CrossingEnv.__init__))
        base = BatchedCrossingEnv(num_envs, preset, autoreset=None, rewards=rewards, **kwargs)
        super().__init__(device=device, batch_size=torch.Size([base.num_envs]))
        self.base = base
        self.infos = infos
        self.groups = list(base.possible_agents)
        #: Each group's action kinds when it learns several layers (a ``Dict`` action).
        self._kinds = {
            role: list(space.spaces) if isinstance(space, gymnasium.spaces.Dict) else None
            for role, space in base.action_spaces.items()
        }
        self._info_keys = INFO_LEVELS[infos]
        self._terminated = np.zeros(base.num_envs, dtype=bool)
        self._truncated = np.zeros(base.num_envs, dtype=bool)
        self._started = self._seeded = False
        self._make_specs()

    @property
    def num_envs(self) -> int:
        """B, the number of episodes stepped together."""
        return self.base.num_envs

    # -- specs -----------------------------------------------------------------------------
    def _make_specs(self) -> None:
        base, device = self.base, self.device
        b = base.num_envs
        info_keys = self._info_keys
        groups = {}
        for role in self.groups:
            group = (b, 1)
            space = base.observation_space(role)
            entries: dict[str, TensorSpec] = {
                "observation": box_spec(space, (*group, *space.shape), device)
            }
            if info_keys:
                entries["info"] = Composite(
                    {
                        key: Unbounded(shape=group, dtype=torch.float32, device=device)
                        for key in info_keys
                    },
                    shape=group,
                    device=device,
                )
            role_action = action_spec(base.action_space(role), group, device)
            groups[role] = group_specs(entries, role_action, group, device)
        set_specs(self, groups, base.state_space)

    # -- episodes --------------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        """Reseed every row (``BatchedCrossingEnv.reset(seed=...)``); None: fresh entropy."""
        if seed is None:
            seed = int(np.random.SeedSequence().entropy)  # type: ignore[arg-type]
        self.base.reset(seed=seed)
        self._started = self._seeded = True
        self._terminated[:] = False
        self._truncated[:] = False

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        """Start new episodes in the rows of ``"_reset"`` (every row without it)."""
        rows = self._rows_to_reset(tensordict)
        base = self.base
        if restarts_every_row(kwargs, rows, self.num_envs):
            base.reset(**kwargs)
            self._started, self._seeded, rows = True, False, None
        elif self._seeded:  # set_seed started every row's first episode of the new seed
            self._seeded = False
        elif not self._started:
            base.reset()
            self._started = True
        else:
            base.reset_rows(np.arange(base.num_envs) if rows is None else rows)
        if rows is None:
            self._terminated[:] = False
            self._truncated[:] = False
        else:
            self._terminated[rows] = False
            self._truncated[rows] = False
        return self._output(base.observations(), None)

    def _rows_to_reset(self, tensordict: TensorDictBase | None) -> np.ndarray | None:
        """The rows a ``"_reset"`` mask (the root's, or any group's) asks for; None: all."""
        if tensordict is None:
            return None
        masks = [
            mask.reshape(self.num_envs, -1).any(-1)
            for mask in (
                tensordict.get(key, None)
                for key in ["_reset", *((g, "_reset") for g in self.groups)]
            )
            if mask is not None
        ]
        if not masks:
            return None
        mask = masks[0]
        for other in masks[1:]:
            mask = mask | other
        rows: np.ndarray = np.flatnonzero(mask.cpu().numpy())
        return rows

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """One step of every episode: the actions to numpy, the engine's arrays to tensors."""
        actions: dict[str, Any] = {}
        for role, kinds in self._kinds.items():
            if kinds is None:
                actions[role] = self._agent_rows(role, tensordict.get((role, "action")))
            else:
                actions[role] = {
                    kind: self._agent_rows(f"{role}.{kind}", tensordict.get((role, "action", kind)))
                    for kind in kinds
                }
        observations, rewards, terminated, truncated, _ = self.base.step(actions)
        self._terminated |= terminated
        self._truncated |= truncated
        return self._output(observations, rewards)

    def _agent_rows(self, name: str, action: torch.Tensor) -> np.ndarray:
        """``action`` ``[B, 1, ...]`` as a ``(B, ...)`` array (one ``.numpy()``)."""
        if action.ndim < 2 or action.shape[:2] != (self.num_envs, 1):
            raise ValueError(
                f"action for {name!r} has shape {tuple(action.shape)}; expected "
                f"({self.num_envs}, 1, ...): one row per episode, one agent"
            )
        rows: np.ndarray = action.detach().cpu().numpy()[:, 0]
        return rows

    # -- what TorchRL sees -----------------------------------------------------------------
    def _tensor(self, array: np.ndarray) -> torch.Tensor:
        tensor = torch.from_numpy(array)
        return (
            tensor if self.device is None or self.device.type == "cpu" else tensor.to(self.device)
        )

    def _output(
        self, observations: Mapping[str, np.ndarray], rewards: Mapping[str, np.ndarray] | None
    ) -> TensorDictBase:
        """Observations, state, ends (and rewards, infos) of every row as one tensordict."""
        base = self.base
        b = base.num_envs
        terminated = self._tensor(self._terminated[:, None].copy())
        truncated = self._tensor(self._truncated[:, None].copy())
        ends = {"done": terminated | truncated, "terminated": terminated, "truncated": truncated}
        info = self._info_tensor()
        out: dict[str, Any] = {
            "state": self._tensor(base.state()),
            **ends,
        }
        group_ends = {key: value[:, :, None] for key, value in ends.items()}
        for role in self.groups:
            entries: dict[str, Any] = {
                "observation": self._tensor(observations[role])[:, None],
                **group_ends,
            }
            if rewards is not None:
                entries["reward"] = self._tensor(rewards[role].astype(np.float32))[:, None, None]
            if info is not None:
                entries["info"] = TensorDict(
                    {key: info[:, n : n + 1] for n, key in enumerate(self._info_keys)},
                    batch_size=(b, 1),
                    device=self.device,
                )
            out[role] = TensorDict(entries, batch_size=(b, 1), device=self.device)
        return TensorDict(out, batch_size=(b,), device=self.device)

    def _info_tensor(self) -> torch.Tensor | None:
        """The infos as one ``[B, n_keys]`` float32 tensor (None without infos)."""
        if self.infos == "none":
            return None
        values = self.base.infos() if self.infos == "step" else episode_infos(self.base)
        keys = self._info_keys
        return self._tensor(np.stack([values[key] for key in keys], axis=1).astype(np.float32))


class CrowdCrossingEnv(EnvBase):  # type: ignore[misc]
    """crowd_crossing_v0 for ``num_envs`` crowds as a TorchRL env.

    ``batch_size=[B]``; one group per role with learned agents, ``"pedestrian"`` and
    ``"vehicle"``, each with an agent axis of its learned agents in order
    (``("pedestrian", "observation")`` ``[B, n, 48]``, ``("vehicle", "action")``
    ``[B, k, 1]``), and per agent ``reward`` ``[B, n, 1]`` and ``done``, ``terminated``,
    ``truncated`` ``[B, n, 1]``: an agent that has ended stays done, with reward 0,
    until its row is reset (:mod:`vpi_marl.crowd.env`). The root's ``done``,
    ``terminated`` and ``truncated`` ``[B, 1]`` are its row's episode's, and ``state``
    ``[B, 5 n_ped + 3 n_veh + 1]`` the global state. ``"_reset"`` resets its rows only;
    ``set_seed(s)`` seeds row i with ``SeedSequence(s, spawn_key=(i,))``, as
    ``crowd_crossing_v0.batched_env(B).reset(seed=s)``.

    Args:
        num_envs: B >= 1.
        device: where the tensors go (the engine runs on the CPU).
        **kwargs: as ``crowd_crossing_v0.batched_env`` takes them (not ``autoreset``).
    """

    def __init__(
        self, num_envs: int = 1, *, device: str | torch.device = "cpu", **kwargs: Any
    ) -> None:
        from vpi_marl.crowd.env import BatchedCrowdEnv

        refuse_autoreset(kwargs)
        base = BatchedCrowdEnv(num_envs, autoreset=None, **kwargs)
        super().__init__(device=device, batch_size=torch.Size([base.num_envs]))
        self.base = base
        self.groups = {
            role: [a for a in base.possible_agents if base.index[a][0] == role]
            for role in ("pedestrian", "vehicle")
        }
        self.groups = {role: agents for role, agents in self.groups.items() if agents}
        b = base.num_envs
        self._row_ended = np.zeros(b, dtype=bool)
        self._row_terminated = np.zeros(b, dtype=bool)
        self._agent_ended = {role: np.zeros((b, len(a)), bool) for role, a in self.groups.items()}
        self._agent_truncated = {
            role: np.zeros((b, len(a)), bool) for role, a in self.groups.items()
        }
        self._started = self._seeded = False
        self._make_specs()

    @property
    def num_envs(self) -> int:
        """B, the number of crowds stepped together."""
        return self.base.num_envs

    def _make_specs(self) -> None:
        base, device = self.base, self.device
        groups = {}
        for role, agents in self.groups.items():
            group = (base.num_envs, len(agents))
            obs_space, act_space = base.observation_space(agents[0]), base.action_space(agents[0])
            groups[role] = group_specs(
                {"observation": box_spec(obs_space, (*group, *obs_space.shape), device)},
                box_spec(act_space, (*group, *act_space.shape), device),
                group,
                device,
            )
        set_specs(self, groups, base.state_space)

    def _set_seed(self, seed: int | None) -> None:
        """Reseed every row (``BatchedCrowdEnv.reset(seed=...)``); None: fresh entropy."""
        if seed is None:
            seed = int(np.random.SeedSequence().entropy)  # type: ignore[arg-type]
        self.base.reset(seed=seed)
        self._started = self._seeded = True
        self._clear(None)

    def _clear(self, rows: np.ndarray | None) -> None:
        chosen = slice(None) if rows is None else rows
        self._row_ended[chosen] = False
        self._row_terminated[chosen] = False
        for role in self.groups:
            self._agent_ended[role][chosen] = False
            self._agent_truncated[role][chosen] = False

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        """Start new crowds in the rows of ``"_reset"`` (every row without it)."""
        rows = None
        if tensordict is not None and tensordict.get("_reset", None) is not None:
            mask = tensordict.get("_reset").reshape(self.num_envs, -1).any(-1)
            rows = np.flatnonzero(mask.cpu().numpy())
        base = self.base
        if restarts_every_row(kwargs, rows, self.num_envs):
            base.reset(**kwargs)
            self._started, self._seeded, rows = True, False, None
        elif self._seeded:
            self._seeded = False
        elif not self._started:
            base.reset()
            self._started = True
        else:
            base.reset_rows(np.arange(self.num_envs) if rows is None else rows)
        self._clear(rows)
        return self._output(base.observations(), None)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """One step of every crowd: the actions to numpy, the engine's arrays to tensors."""
        actions: dict[str, np.ndarray] = {}
        for role, agents in self.groups.items():
            values = tensordict.get((role, "action"))
            if tuple(values.shape[:2]) != (self.num_envs, len(agents)):
                raise ValueError(
                    f"action for group {role!r} has shape {tuple(values.shape)}; expected "
                    f"({self.num_envs}, {len(agents)}, ...): one row per crowd, one per agent"
                )
            array = values.detach().cpu().numpy()
            for n, agent in enumerate(agents):
                actions[agent] = array[:, n]
        observations, rewards, terminated, truncated, infos = self.base.step(actions)
        self._row_ended |= infos["terminated_rows"] | infos["truncated_rows"]
        self._row_terminated |= infos["terminated_rows"]
        for role, agents in self.groups.items():
            for n, agent in enumerate(agents):
                self._agent_ended[role][:, n] |= terminated[agent] | truncated[agent]
                self._agent_truncated[role][:, n] |= truncated[agent]
        return self._output(observations, rewards)

    def _tensor(self, array: np.ndarray) -> torch.Tensor:
        tensor = torch.from_numpy(np.ascontiguousarray(array))
        return tensor if self.device.type == "cpu" else tensor.to(self.device)

    def _output(
        self, observations: Mapping[str, np.ndarray], rewards: Mapping[str, np.ndarray] | None
    ) -> TensorDictBase:
        base, b = self.base, self.base.num_envs
        row_done = self._row_ended[:, None].copy()
        row_terminated = self._row_terminated[:, None].copy()
        out: dict[str, Any] = {
            "state": self._tensor(base.state()),
            "done": self._tensor(row_done),
            "terminated": self._tensor(row_terminated),
            "truncated": self._tensor(row_done & ~row_terminated),
        }
        for role, agents in self.groups.items():
            ended = self._agent_ended[role] | self._row_ended[:, None]
            truncated_agent = self._agent_truncated[role]
            entries: dict[str, Any] = {
                "observation": self._tensor(np.stack([observations[a] for a in agents], 1)),
                "done": self._tensor(ended[..., None]),
                "terminated": self._tensor((ended & ~truncated_agent)[..., None]),
                "truncated": self._tensor(truncated_agent[..., None]),
            }
            if rewards is not None:
                table = np.stack([rewards[a] for a in agents], 1).astype(np.float32)
                entries["reward"] = self._tensor(table[..., None])
            out[role] = TensorDict(entries, batch_size=(b, len(agents)), device=self.device)
        return TensorDict(out, batch_size=(b,), device=self.device)
