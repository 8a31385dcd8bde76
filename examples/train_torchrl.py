"""Train the crossing roles with TorchRL: IPPO, one policy per role (MAPPO as an option).

The env is :class:`vpi_marl.torchrl.CrossingEnv`: ``--envs`` episodes (256 by default)
stepped at once on the batched engine, one TorchRL env with ``batch_size=[envs]`` and
one group per role, so the pedestrian and the vehicle keep their own observation and
action spaces, and each group gets its own actor (a tanh-squashed Gaussian), critic, GAE
and clipped PPO loss. The critic sees the role's own observation (``--critic
independent``, IPPO) or the env's global ``state`` (``--critic centralised``,
MAPPO-style). A role that is not trained is simulated by its built-in layer (the social
force pedestrian; ``--vehicle-controller``). The env gives the episode metrics as its
infos (``infos="episode"``): the script logs them at each episode's end (collisions,
mean speed, waiting time, ...).

Training for the rare dangerous starts: ``--oversample SHARE`` draws that share of
the episodes from the grid cells ``--oversample-d-front`` x ``--oversample-speeds``
(the env's ``scenario_mix``); ``--reward NAME=VALUE`` sets a weight of
:class:`~vpi_marl.rewards.CrossingRewards`.

A curriculum over rewards: ``--reward-from NAME=VALUE@FRAMES`` sets a weight once
FRAMES env steps have been collected (for example a smoothness cost switched on after
the policy has learned to be safe, while it still explores). Fine-tuning:
``--init DIR/training_state.pt`` starts from an earlier run's actors, critics and
observation normalisation instead of new ones (a new optimiser), for example with other
``--reward`` weights.

Outputs in ``--out``: ``metrics.csv`` (one row per iteration), ``learning_curve.png``,
``checkpoint_<frames>.npz`` every ``--checkpoint-every`` iterations and ``final.npz``:
the deterministic actors in the format of :mod:`vpi_marl.policies` (numpy archives by
default, ``--checkpoint-format pt`` for torch files); ``training_state.pt``: every
trained role's actor and critic, what ``--init`` reads. A trained role is then the layer
``policy`` with the checkpoint as its setting, which needs numpy alone::

    vpi_marl.run_episode(vehicle={"type": "policy", "checkpoint": "results/x/final.npz"})
    vpi-marl episode --vehicle policy:checkpoint=results/x/final.npz

Run ``python examples/train_torchrl.py --help``; ``make train`` is the documented run.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import Compose, EnvBase, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from vpi_marl.batched.env import BatchedCrossingEnv
from vpi_marl.cli.common import add_preset_flag, add_set_flag, floats_arg
from vpi_marl.crossing_v0 import EPISODE_INFO_KEYS
from vpi_marl.kinds import DEFAULT_LAYERS, ROLES
from vpi_marl.params import make_params
from vpi_marl.policies import FEATURES, check_features, save_checkpoint, with_features
from vpi_marl.protocols import ActionDriven, Stochastic, implements
from vpi_marl.rewards import CrossingRewards
from vpi_marl.simulation import build_layers
from vpi_marl.specs import LayerSpec, parse_spec_text
from vpi_marl.torchrl import CrossingEnv

#: The episode metrics logged per iteration: crossing_v0's ``infos="episode"`` but the time.
EPISODE_METRICS = tuple(key for key in EPISODE_INFO_KEYS if key != "t")


# -- environment ---------------------------------------------------------------------------
def env_kwargs(
    roles: Sequence[str], preset: str, vehicle_controller: str, overrides: dict[str, Any]
) -> dict[str, Any]:
    """The env's arguments (crossing_v0's): the trained roles learned, the rest built-in.

    The pedestrian's built-in layer is :data:`vpi_marl.kinds.DEFAULT_LAYERS`'s.
    """
    return {
        "preset": preset,
        "pedestrian": "learned" if "pedestrian" in roles else DEFAULT_LAYERS["pedestrian"],
        "vehicle": "learned" if "vehicle" in roles else vehicle_controller,
        **overrides,
    }


def with_counters(base: EnvBase, roles: Sequence[str]) -> TransformedEnv:
    """``base`` with the step counter and each trained role's episode return."""
    return TransformedEnv(
        base,
        Compose(
            StepCounter(),
            RewardSum(
                in_keys=[(role, "reward") for role in roles],
                out_keys=[(role, "episode_reward") for role in roles],
            ),
        ),
    )


def make_env(
    kwargs: dict[str, Any],
    roles: Sequence[str],
    n_envs: int,
    seed: int,
    infos: str = "episode",
    **options: Any,
) -> TransformedEnv:
    """``n_envs`` crossings in one :class:`CrossingEnv`, with step and return counters.

    The groups are the trained ``roles``; row i's episodes come from the generator of
    ``numpy.random.SeedSequence(seed, spawn_key=(i,))``. ``options`` are the env's own
    (``rewards``, ``scenario_mix``).
    """
    env = with_counters(CrossingEnv(n_envs, infos=infos, **options, **kwargs), roles)
    env.set_seed(seed)
    return env


def scenario_mix(args: argparse.Namespace) -> list[tuple[float, dict[str, float]]] | None:
    """The env's ``scenario_mix`` for ``--oversample`` (None for 0).

    That share of the episodes starts in the cells ``--oversample-d-front`` x
    ``--oversample-speeds`` (equally), the rest anywhere in the grid.
    """
    if args.oversample == 0.0:
        return None
    cells = [
        {"d_front": d, "vehicle_speed": v}
        for d in args.oversample_d_front
        for v in args.oversample_speeds
    ]
    share = args.oversample / len(cells)
    return [(1.0 - args.oversample, {}), *((share, cell) for cell in cells)]


def names_arg(text: str) -> tuple[str, ...]:
    """``--features``: comma-separated names of the vehicle's :data:`FEATURES`."""
    try:
        return check_features([n.strip() for n in text.split(",") if n.strip()], "vehicle")
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def features_of(args: argparse.Namespace, role: str) -> tuple[str, ...]:
    """The derived inputs of ``role``'s networks: ``--features`` for the vehicle."""
    return tuple(args.features) if role == "vehicle" else ()


def reward_arg(text: str) -> tuple[str, float]:
    """An argparse ``type`` for ``--reward NAME=VALUE``: a weight of CrossingRewards."""
    name, sep, value = text.partition("=")
    names = [field.name for field in fields(CrossingRewards)]
    if not sep or name.strip() not in names:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=VALUE with NAME one of {names}")
    try:
        return name.strip(), float(value)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"{text!r}: the value is not a number") from error


def scheduled_reward_arg(text: str) -> tuple[str, float, int]:
    """An argparse ``type`` for ``--reward-from NAME=VALUE@FRAMES``."""
    weight, sep, frames = text.rpartition("@")
    if not sep:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=VALUE@FRAMES")
    name, value = reward_arg(weight)
    try:
        CrossingRewards(**{name: value})
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"{text!r}: {error}") from error
    if not frames.strip().isdigit():
        raise argparse.ArgumentTypeError(f"{text!r}: FRAMES must be an integer >= 0")
    return name, value, int(frames)


def apply_schedule(
    rewards: CrossingRewards, pending: list[tuple[str, float, int]], frames: int
) -> list[str]:
    """Set the weights of ``pending`` due at ``frames`` (in FRAMES order), removing them.

    Returns the weights set, as ``NAME=VALUE``.
    """
    due = sorted((entry for entry in pending if frames >= entry[2]), key=lambda e: e[2])
    for entry in due:
        pending.remove(entry)
        setattr(rewards, entry[0], entry[1])
    return [f"{name}={value:g}" for name, value, _ in due]


def rewards_of(args: argparse.Namespace) -> CrossingRewards:
    """The rewards with ``--reward NAME=VALUE``'s weights (ValueError if one is bad)."""
    return CrossingRewards(**dict(args.reward))


# -- networks ------------------------------------------------------------------------------
class Normalise(nn.Module):
    """A fixed affine map ``(x - loc) / scale``, kept with the network (buffers).

    With ``features``, ``x`` is first followed by those derived inputs of ``role``
    (:data:`vpi_marl.policies.FEATURES`), as :class:`vpi_marl.policies.Policy` does.
    """

    def __init__(
        self, loc: torch.Tensor, scale: torch.Tensor, role: str = "", features: Sequence[str] = ()
    ) -> None:
        super().__init__()
        self.register_buffer("loc", loc.clone())
        self.register_buffer("scale", scale.clone())
        self.role, self.features = role, tuple(features)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise ``x`` (followed by its features)."""
        return (with_features(x, self.role, self.features) - self.loc) / self.scale


class AgentDim(nn.Module):
    """Adds the group's agent dimension: a centralised critic's ``(..., 1)`` -> ``(..., 1, 1)``."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Unsqueeze the agent dimension."""
        return x.unsqueeze(-2)


@dataclass
class RoleModels:
    """One role's actor, critic, advantage and loss."""

    role: str
    features: tuple[str, ...]
    actor: ProbabilisticActor
    actor_net: nn.Sequential
    critic: TensorDictModule
    gae: GAE
    loss: ClipPPOLoss


def normalisation(samples: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-feature mean and standard deviation of ``samples`` (..., n); scale 1 if constant."""
    flat = samples.reshape(-1, samples.shape[-1]).double()
    loc = flat.mean(0)
    scale = flat.std(0)
    scale = torch.where(scale > 1e-6, scale, torch.ones_like(scale))
    return loc.float(), scale.float()


def build_role(
    role: str,
    action_space: Any,
    obs_stats: tuple[torch.Tensor, torch.Tensor],
    state_stats: tuple[torch.Tensor, torch.Tensor] | None,
    hidden: Sequence[int],
    args: argparse.Namespace,
) -> RoleModels:
    """Actor, critic (own observation, or the state if ``state_stats``), GAE and PPO loss.

    ``obs_stats`` normalise the observation followed by the role's ``args.features``.
    """
    features = features_of(args, role)
    obs_size = obs_stats[0].shape[0]
    act_size = int(np.prod(action_space.shape))
    actor_net = nn.Sequential(
        Normalise(*obs_stats, role, features),
        MLP(
            in_features=obs_size,
            out_features=2 * act_size,
            num_cells=list(hidden),
            activation_class=nn.Tanh,
        ),
        NormalParamExtractor(),
    )
    actor = ProbabilisticActor(
        TensorDictModule(
            actor_net, in_keys=[(role, "observation")], out_keys=[(role, "loc"), (role, "scale")]
        ),
        in_keys=[(role, "loc"), (role, "scale")],
        out_keys=[(role, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={
            "low": torch.as_tensor(action_space.low),
            "high": torch.as_tensor(action_space.high),
        },
        return_log_prob=True,
        log_prob_key=(role, "action_log_prob"),
    )
    if state_stats is None:
        critic_net = nn.Sequential(
            Normalise(*obs_stats, role, features),
            MLP(
                in_features=obs_size,
                out_features=1,
                num_cells=list(hidden),
                activation_class=nn.Tanh,
            ),
        )
        critic_in = [(role, "observation")]
    else:
        critic_net = nn.Sequential(
            Normalise(*state_stats),
            MLP(
                in_features=state_stats[0].shape[0],
                out_features=1,
                num_cells=list(hidden),
                activation_class=nn.Tanh,
            ),
            AgentDim(),
        )
        critic_in = ["state"]
    critic = TensorDictModule(critic_net, in_keys=critic_in, out_keys=[(role, "state_value")])
    keys = {
        "reward": (role, "reward"),
        "done": (role, "done"),
        "terminated": (role, "terminated"),
        "value": (role, "state_value"),
        "advantage": (role, "advantage"),
        "value_target": (role, "value_target"),
    }
    gae = GAE(gamma=args.gamma, lmbda=args.lmbda, value_network=critic, average_gae=False)
    gae.set_keys(**keys)
    loss = ClipPPOLoss(
        actor_network=actor,
        critic_network=critic,
        clip_epsilon=args.clip_epsilon,
        entropy_coeff=args.entropy,
        normalize_advantage=True,
    )
    loss.set_keys(action=(role, "action"), sample_log_prob=(role, "action_log_prob"), **keys)
    return RoleModels(role, features, actor, actor_net, critic, gae, loss)


def build_roles(
    roles: Sequence[str],
    spaces: dict[str, Any],
    warmup: TensorDictBase,
    centralised: bool,
    hidden: Sequence[int],
    args: argparse.Namespace,
) -> list[RoleModels]:
    """:func:`build_role` for every trained role, normalised by the ``warmup`` rollout."""
    state_stats = normalisation(warmup.get("state")) if centralised else None
    return [
        build_role(
            role,
            spaces[role],
            normalisation(
                with_features(warmup.get((role, "observation")), role, features_of(args, role))
            ),
            state_stats,
            hidden,
            args,
        )
        for role in roles
    ]


def save_training_state(path: Path, models: Sequence[RoleModels]) -> None:
    """Every role's actor and critic networks (with their normalisation), for ``--init``."""
    state = {
        m.role: {"actor": m.actor_net.state_dict(), "critic": m.critic.state_dict()} for m in models
    }
    torch.save(state, path)


def load_training_state(path: Path, models: Sequence[RoleModels]) -> None:
    """Load :func:`save_training_state`'s networks into ``models`` (same roles and sizes)."""
    state = torch.load(path, weights_only=True)
    roles = [m.role for m in models]
    if sorted(state) != sorted(roles):
        raise ValueError(
            f"--init = {path}: holds the roles {sorted(state)}, this run trains {roles}"
        )
    for m in models:
        try:
            m.actor_net.load_state_dict(state[m.role]["actor"])
            m.critic.load_state_dict(state[m.role]["critic"])
        except RuntimeError as error:
            raise ValueError(
                f"--init = {path}: the {m.role}'s networks do not fit this run's "
                f"(--hidden, --critic, --features, the observation): {error}"
            ) from error


def policy_entry(models: RoleModels, action_space: Any) -> dict[str, Any]:
    """The role's deterministic actor as a :mod:`vpi_marl.policies` checkpoint entry."""
    normalise, mlp = models.actor_net[0], models.actor_net[1]
    linears = [layer for layer in mlp if isinstance(layer, nn.Linear)]
    return {
        "observation_size": linears[0].in_features - len(models.features),
        "action_size": linears[-1].out_features // 2,
        "features": list(models.features),
        "obs_loc": normalise.loc,
        "obs_scale": normalise.scale,
        "activation": "tanh",
        "layers": [{"weight": layer.weight, "bias": layer.bias} for layer in linears],
        "action_low": action_space.low,
        "action_high": action_space.high,
    }


# -- imitation -----------------------------------------------------------------------------
def teacher_spec(teacher: str) -> LayerSpec:
    """``--imitate``'s vehicle layer spec; ValueError naming the flag for a bad one."""
    try:
        return LayerSpec.of("vehicle", parse_spec_text("vehicle", teacher))
    except ValueError as error:
        raise ValueError(f"--imitate = {teacher!r}: {error}") from None


def teacher_layer(teacher: str, params: Any) -> Any:
    """The vehicle layer of ``--imitate``'s spec, built with ``params``.

    Raises:
        ValueError: for a bad spec, or a layer that takes RL actions, has no batched
            form or draws random numbers (its batched form would not be seeded here).
    """
    layer = build_layers(params, vehicle=teacher_spec(teacher)).built["vehicle"]
    if implements(layer, ActionDriven):  # the built layer: a spec may need its settings
        raise ValueError(f"--imitate = {teacher!r}: takes RL actions; expected a controller")
    if not hasattr(layer, "batched") or implements(layer, Stochastic):
        raise ValueError(
            f"--imitate = {teacher!r}: expected a deterministic vehicle controller with a "
            "batched form (vkc, oac, mpc, ppo, ...)"
        )
    return layer


class Demonstrations:
    """The vehicle's observations in episodes of the training env, with a teacher's commands.

    The teacher (a vehicle layer spec, such as ``mpc``) commands each step from the
    vehicle's percept, as it would as the vehicle's layer, in ``--envs`` episodes of the
    training env (its scenarios, ``--oversample`` included, seeded from ``--seed``). Who
    drives is :meth:`collect`'s choice: the teacher (its command is the learned
    vehicle's action, so the episodes are the teacher's), or the cloned actor, the
    teacher's commands then labelling the states the actor visits (DAgger). Episodes
    run on from one collection to the next.
    """

    def __init__(self, teacher: str, kwargs: dict[str, Any], args: argparse.Namespace) -> None:
        self.env = BatchedCrossingEnv(
            args.envs, autoreset=None, scenario_mix=scenario_mix(args), **kwargs
        )
        self.teacher = teacher_layer(teacher, self.env.params).batched(args.envs)
        self.space = self.env.action_space("vehicle")
        self.steps = -(-args.imitate_frames // args.envs)
        self.rows = np.arange(args.envs)
        self.env.reset(seed=args.seed)
        self.teacher.reset(self.rows, self.env.sim.vehicle_percept)

    def collect(self, driver: Any = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``--imitate-frames`` steps: ``(N, 11)`` observations, ``(N, 1)`` commands [m/s^2].

        ``driver`` maps ``(B, 11)`` observations to ``(B, 1)`` actions (None: the
        teacher drives). Only the rows running at a step are recorded.
        """
        env, sim = self.env, self.env.sim
        observations, actions = [], []
        for _ in range(self.steps):
            running = sim.running.copy()
            observation = env.observations()["vehicle"]
            command = self.teacher.command(sim.vehicle_percept)
            action = np.clip(command, self.space.low, self.space.high)
            observations.append(observation[running])
            actions.append(action[running])
            driving = action if driver is None else driver(observation)
            env.step({"vehicle": driving})
            ended = self.rows[~sim.running]
            if ended.size:
                env.reset_rows(ended)
                self.teacher.reset(ended, sim.vehicle_percept)
        return (
            torch.as_tensor(np.concatenate(observations), dtype=torch.float32),
            torch.as_tensor(np.concatenate(actions), dtype=torch.float32),
        )


def clone(
    source: Any,
    teacher: str,
    models: RoleModels,
    action_space: Any,
    args: argparse.Namespace,
    generator: torch.Generator,
) -> Imitation:
    """``--imitate-rounds`` rounds of cloning ``teacher``: its own episodes, then DAgger.

    ``source`` collects the demonstrations (:class:`Demonstrations`' ``collect(driver)``).
    Round 1 fits the actor to the teacher's episodes; each later round adds the states
    the cloned actor visits, labelled with the teacher's commands, and fits again on
    everything collected so far. Returns the demonstrations, weighted by
    ``--imitate-weight`` for PPO's loss.
    """
    imitation = Imitation(models, *source.collect(), action_space)
    for round_ in range(1, args.imitate_rounds + 1):
        if round_ > 1:
            visited, labels = source.collect(imitation.act)
            imitation.observations = torch.cat([imitation.observations, visited])
            imitation.actions = torch.cat([imitation.actions, labels])
        errors = imitate(imitation, args, generator)
        print(
            f"cloning {teacher}, round {round_}, {imitation.observations.shape[0]} steps: "
            + ", ".join(f"{k} {v:.3g}" for k, v in errors.items()),
            flush=True,
        )
    imitation.weight = args.imitate_weight
    return imitation


@dataclass
class Imitation:
    """The teacher's commands that the vehicle's actor is fitted to, and how strongly."""

    models: RoleModels
    observations: torch.Tensor
    actions: torch.Tensor
    action_space: Any
    #: The weight of the cloning error in PPO's loss (``--imitate-weight``, decayed).
    weight: float = 0.0

    def __post_init__(self) -> None:
        low = torch.as_tensor(self.action_space.low)
        high = torch.as_tensor(self.action_space.high)
        self._mid, self._half = 0.5 * (high + low), 0.5 * (high - low)

    def _act(self, observations: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The deterministic action ``mid + half * tanh(loc)`` and the Gaussian's scale."""
        loc, scale = self.models.actor_net(observations)
        return self._mid + self._half * torch.tanh(loc), scale

    def action_error(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The deterministic action's squared error and the Gaussian's scale on ``index``.

        The error is against the demonstrations' commands, normalised by the half-width.
        """
        action, scale = self._act(self.observations[index])
        return ((action - self.actions[index]) / self._half) ** 2, scale

    def act(self, observations: np.ndarray) -> np.ndarray:
        """The actor's deterministic actions for ``(B, n)`` observations (DAgger's driver)."""
        with torch.no_grad():
            action, _ = self._act(torch.as_tensor(observations, dtype=torch.float32))
        result: np.ndarray = action.numpy().astype(float)
        return result


def imitate(
    imitation: Imitation, args: argparse.Namespace, generator: torch.Generator
) -> dict[str, float]:
    """Behaviour cloning: fit the actor's deterministic action to the teacher's commands.

    ``--imitate-epochs`` passes of minibatches (``--minibatch-size``, Adam at ``--lr``)
    on the mean squared error of ``mid + half * tanh(loc)`` against the command
    (normalised by the half-width), plus that of the Gaussian's scale against
    ``--imitate-std``, PPO's exploration from the cloned policy. Returns the last
    epoch's mean errors.
    """
    optimiser = torch.optim.Adam(imitation.models.actor_net.parameters(), lr=args.lr)
    errors: dict[str, float] = {}
    for _ in range(args.imitate_epochs):
        sums = {"imitation_action_error": 0.0, "imitation_scale_error": 0.0}
        order = torch.randperm(imitation.observations.shape[0], generator=generator)
        batches = order.split(args.minibatch_size)
        for index in batches:
            action_error, scale = imitation.action_error(index)
            scale_error = (scale - args.imitate_std) ** 2
            loss = action_error.mean() + scale_error.mean()
            optimiser.zero_grad()
            loss.backward()  # type: ignore[no-untyped-call]
            optimiser.step()
            sums["imitation_action_error"] += float(action_error.mean().detach())
            sums["imitation_scale_error"] += float(scale_error.mean().detach())
        errors = {name: value / len(batches) for name, value in sums.items()}
    return errors


def imitation_columns(
    row: dict[str, Any], imitation: Imitation | None, warming: bool, args: argparse.Namespace
) -> None:
    """An iteration's cloning columns (the same in every row), then the weight's decay."""
    if imitation is None:
        return
    row["imitation_weight"] = 0.0 if warming else imitation.weight
    row.setdefault("imitation_action_error", math.nan)
    if not warming:
        imitation.weight *= args.imitate_decay


# -- one iteration -------------------------------------------------------------------------
def ppo_update(
    data: TensorDictBase,
    models: Sequence[RoleModels],
    optimiser: torch.optim.Optimizer,
    args: argparse.Namespace,
    generator: torch.Generator,
    critic_only: bool = False,
    imitation: Imitation | None = None,
    after_gae: Callable[[TensorDictBase, RoleModels], None] | None = None,
) -> dict[str, float]:
    """GAE on the batch, then ``--epochs`` passes of clipped-PPO minibatch steps per role.

    ``after_gae(data, role_models)``, called for each role after its GAE, may change its
    advantages in place.

    With ``critic_only`` (``--critic-warmup``'s iterations) only the critics learn. With
    an ``imitation`` of positive weight, each step adds that weight times the cloning
    error on as many demonstrations, drawn at random (DAPG-style: PPO kept near the
    teacher while the weight decays).
    """
    with torch.no_grad():
        for m in models:
            m.gae(data)
            if after_gae is not None:
                after_gae(data, m)
    flat = data.reshape(-1)
    parameters = [p for m in models for p in m.loss.parameters()]
    sums: dict[str, float] = {}
    steps = 0
    for _ in range(args.epochs):
        order = torch.randperm(flat.shape[0], generator=generator)
        for index in order.split(args.minibatch_size):
            batch = flat[index]
            total = torch.zeros(())
            for m in models:
                out = m.loss(batch)
                if critic_only:
                    total = total + out["loss_critic"]
                else:
                    total = total + out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                for key in ("loss_objective", "loss_critic", "entropy"):
                    name = f"{key}_{m.role}"
                    sums[name] = sums.get(name, 0.0) + float(out[key].detach().mean())
            if imitation is not None and imitation.weight > 0.0 and not critic_only:
                size = imitation.observations.shape[0]
                demos = torch.randint(size, (index.shape[0],), generator=generator)
                error = imitation.action_error(demos)[0].mean()
                total = total + imitation.weight * error
                sums["imitation_action_error"] = sums.get("imitation_action_error", 0.0) + float(
                    error.detach()
                )
            optimiser.zero_grad()
            total.backward()
            nn.utils.clip_grad_norm_(parameters, args.max_grad_norm)
            optimiser.step()
            steps += 1
    return {name: value / steps for name, value in sums.items()}


def finite_mean(values: torch.Tensor) -> float:
    """The mean of the finite ``values`` (NaN when there are none)."""
    values = values[torch.isfinite(values)]
    return float(values.float().mean()) if values.numel() else math.nan


def episode_returns(data: TensorDictBase, roles: Sequence[str]) -> dict[str, float]:
    """The episodes that ended in the batch: their count, mean return per role and length.

    A role's return is per agent; the means are NaN when no episode ended.
    """
    done = data.get(("next", "done")).squeeze(-1)
    out: dict[str, float] = {"episodes": float(done.sum())}
    for role in roles:
        out[f"return_{role}"] = finite_mean(data.get(("next", role, "episode_reward"))[done])
    out["episode_length"] = finite_mean(data.get(("next", "step_count"))[done])
    return out


def episode_metrics(data: TensorDictBase, roles: Sequence[str]) -> dict[str, float]:
    """:func:`episode_returns`, then the env's episode metrics, means over the same episodes."""
    out = episode_returns(data, roles)
    done = data.get(("next", "done")).squeeze(-1)
    info = data.get(("next", roles[0], "info"))
    for key in EPISODE_METRICS:
        name = "collision_rate" if key == "collided" else key
        out[name] = finite_mean(info.get(key)[done])
    return out


# -- outputs -------------------------------------------------------------------------------
class MetricsLog:
    """``metrics.csv``: one row per iteration, the first row's keys as the columns.

    Each row is printed too, without the losses.
    """

    def __init__(self, handle: Any) -> None:
        self.handle = handle
        self.writer: csv.DictWriter[str] | None = None

    def write(self, row: dict[str, Any]) -> None:
        """Append ``row`` to the file (flushed) and print it."""
        if self.writer is None:
            self.writer = csv.DictWriter(self.handle, fieldnames=list(row))
            self.writer.writeheader()
        self.writer.writerow(row)
        self.handle.flush()
        shown = (f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items())
        print(", ".join(s for s in shown if not s.startswith("loss")), flush=True)


def write_learning_curve(rows: Sequence[dict[str, Any]], roles: Sequence[str], path: Path) -> None:
    """The learning curve: returns per role, collision rate, mean speed (and waiting time)."""
    panels = [("episode return", [f"return_{r}" for r in roles])]
    panels += [("collision rate", ["collision_rate"])]
    panels += [("vehicle mean speed [m/s]", ["mean_speed"])]
    if "pedestrian" in roles:
        panels += [("pedestrian waiting [s]", ["waiting_time"])]
    learning_curve(rows, panels, path)


def learning_curve(
    rows: Sequence[dict[str, Any]], panels: Sequence[tuple[str, Sequence[str]]], path: Path
) -> None:
    """One panel per ``(label, columns)`` of ``rows`` against the frames, saved to ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(3.2 * len(panels), 3.0), dpi=90)
    FigureCanvasAgg(figure)
    axes = figure.subplots(1, len(panels), squeeze=False)[0]
    frames = [row["frames"] / 1000.0 for row in rows]
    for ax, (label, columns) in zip(axes, panels, strict=True):
        for column in columns:
            ax.plot(frames, [row[column] for row in rows], label=column.replace("return_", ""))
        ax.set_xlabel("frames [thousands]")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if len(columns) > 1:
            ax.legend(frameon=False)
    figure.tight_layout()
    figure.savefig(path)


def add_ppo_flags(
    parser: argparse.ArgumentParser,
    *,
    frames: int = 430_080,
    frames_per_batch: int = 6_144,
    envs: int = 256,
    epochs: int = 10,
    minibatch_size: int = 512,
    gamma: float = 0.99,
    hidden: str = "64,64",
) -> None:
    """The run's size and PPO's settings as flags, with these defaults."""
    parser.add_argument("--frames", type=int, default=frames, help="total env steps")
    parser.add_argument(
        "--frames-per-batch",
        type=int,
        default=frames_per_batch,
        help="env steps per training iteration",
    )
    parser.add_argument(
        "--envs", type=int, default=envs, help="episodes stepped at once (the env's B)"
    )
    parser.add_argument("--epochs", type=int, default=epochs, help="PPO passes over each batch")
    parser.add_argument("--minibatch-size", type=int, default=minibatch_size, help="env steps")
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--gamma", type=float, default=gamma)
    parser.add_argument("--lmbda", type=float, default=0.95)
    parser.add_argument("--clip-epsilon", type=float, default=0.2)
    parser.add_argument("--entropy", type=float, default=1e-3)
    parser.add_argument("--max-grad-norm", type=float, default=1.0)
    parser.add_argument("--hidden", default=hidden, help="hidden layer widths")
    parser.add_argument(
        "--warmup-frames",
        type=int,
        default=25_600,
        help="random-action frames that fix the observation normalisation (at least one "
        "step of every env)",
    )
    parser.add_argument("--torch-threads", type=int, default=1, help="torch threads")


def add_imitation_flags(parser: argparse.ArgumentParser, teacher_help: str) -> None:
    """Behaviour cloning's flags and ``--critic-warmup`` (:func:`check_imitation_flags`)."""
    parser.add_argument(
        "--imitate",
        default=None,
        metavar="SPEC",
        help=teacher_help,
    )
    parser.add_argument(
        "--imitate-frames",
        type=int,
        default=131_072,
        help="env steps of the teacher's demonstrations",
    )
    parser.add_argument(
        "--imitate-epochs", type=int, default=30, help="cloning passes over the demonstrations"
    )
    parser.add_argument(
        "--imitate-rounds",
        type=int,
        default=1,
        help="rounds of cloning: the teacher's episodes, then (DAgger) the cloned actor's, "
        "labelled by the teacher",
    )
    parser.add_argument(
        "--imitate-std",
        type=float,
        default=0.3,
        help="the cloned Gaussian's scale (before the tanh), PPO's initial exploration",
    )
    parser.add_argument(
        "--imitate-weight",
        type=float,
        default=0.0,
        help="weight of the cloning error in PPO's loss (0: cloning only sets the start)",
    )
    parser.add_argument(
        "--imitate-decay",
        type=float,
        default=1.0,
        help="factor on --imitate-weight after each iteration in which the actor learns, in (0, 1]",
    )
    parser.add_argument(
        "--critic-warmup",
        type=int,
        default=0,
        help="first iterations in which only the critics learn (after cloning, or from "
        "another starting actor)",
    )


def check_run_flags(parser: argparse.ArgumentParser, args: argparse.Namespace, *names: str) -> None:
    """Refuse counts below 1 (:func:`add_ppo_flags`' and ``names``), batches not of whole steps."""
    shared = ("frames", "frames_per_batch", "envs", "epochs", "minibatch_size")
    for name in (*shared, "torch_threads", "warmup_frames", *names):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} = {getattr(args, name)}: must be >= 1")
    if args.frames_per_batch % args.envs:
        parser.error(
            f"--frames-per-batch = {args.frames_per_batch}: must be a multiple of "
            f"--envs = {args.envs}"
        )


def check_imitation_flags(
    parser: argparse.ArgumentParser,
    args: argparse.Namespace,
    check_teacher: Callable[[str], Any],
) -> None:
    """Refuse bad :func:`add_imitation_flags` values.

    ``check_teacher(spec)`` raises ValueError for a teacher the script cannot clone.
    """
    check_run_flags(parser, args, "imitate_frames", "imitate_epochs", "imitate_rounds")
    if not (math.isfinite(args.imitate_weight) and args.imitate_weight >= 0.0):
        parser.error(f"--imitate-weight = {args.imitate_weight}: must be finite and >= 0")
    if not 0.0 < args.imitate_decay <= 1.0:
        parser.error(f"--imitate-decay = {args.imitate_decay}: must be in (0, 1]")
    if args.imitate is None:
        cloning = ("imitate_frames", "imitate_epochs", "imitate_rounds", "imitate_std")
        for name in (*cloning, "imitate_weight", "imitate_decay"):
            if getattr(args, name) != parser.get_default(name):
                parser.error(f"--{name.replace('_', '-')} needs --imitate (the teacher)")
    else:
        try:
            check_teacher(args.imitate)
        except ValueError as error:
            parser.error(str(error))
    iterations = -(-args.frames // args.frames_per_batch)
    cloned_only = args.imitate is not None and args.critic_warmup == iterations
    if args.critic_warmup >= iterations and not cloned_only:
        parser.error(
            f"--critic-warmup = {args.critic_warmup}: must be below the run's {iterations} "
            "iterations (--frames / --frames-per-batch), or no actor would learn (with "
            "--imitate it may equal them: the clone is then the result)"
        )
    if args.critic_warmup < 0:
        parser.error(f"--critic-warmup = {args.critic_warmup}: must be >= 0")
    if not (math.isfinite(args.imitate_std) and args.imitate_std > 0.0):
        parser.error(f"--imitate-std = {args.imitate_std}: must be finite and > 0")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--roles", choices=["vehicle", "pedestrian", "both"], default="vehicle")
    parser.add_argument(
        "--critic",
        choices=["independent", "centralised"],
        default="independent",
        help="IPPO (own observation) or MAPPO-style (the env's global state)",
    )
    parser.add_argument(
        "--vehicle-controller",
        default=DEFAULT_LAYERS["vehicle"],
        help="the vehicle's built-in layer when it is not trained",
    )
    add_preset_flag(parser)
    parser.add_argument(
        "--d-front",
        type=floats_arg,
        default=(),
        help="sample d_front,0 from these [m], e.g. 11.5,21.5",
    )
    parser.add_argument(
        "--speeds", type=floats_arg, default=(), help="sample the vehicle speed from these [m/s]"
    )
    add_set_flag(parser)
    parser.add_argument(
        "--oversample",
        type=float,
        default=0.0,
        help="share of the episodes drawn from the --oversample-* cells, in [0, 1)",
    )
    parser.add_argument(
        "--oversample-d-front",
        type=floats_arg,
        default=(11.5, 16.5, 21.5),
        help="the oversampled cells' d_front,0 [m]",
    )
    parser.add_argument(
        "--oversample-speeds",
        type=floats_arg,
        default=(8.0, 10.0),
        help="the oversampled cells' vehicle speeds [m/s]",
    )
    parser.add_argument(
        "--reward",
        action="append",
        default=[],
        type=reward_arg,
        metavar="NAME=VALUE",
        help="a weight of vpi_marl.rewards.CrossingRewards, e.g. collision=200; repeatable",
    )
    parser.add_argument(
        "--reward-from",
        action="append",
        default=[],
        type=scheduled_reward_arg,
        metavar="NAME=VALUE@FRAMES",
        help="set a reward weight once FRAMES env steps are collected, e.g. "
        "peak_accel=1@1048576; repeatable",
    )
    add_ppo_flags(parser)
    parser.add_argument(
        "--features",
        type=names_arg,
        default=(),
        help="derived inputs appended to the vehicle's observation, of "
        f"vpi_marl.policies.FEATURES: {', '.join(FEATURES['vehicle'])}",
    )
    add_imitation_flags(
        parser,
        "first clone this vehicle layer's commands (behaviour cloning, e.g. mpc or "
        "mpc:w_u=0.3), then run PPO from the cloned actor",
    )
    parser.add_argument(
        "--init",
        default=None,
        help="start from this training_state.pt of an earlier run (fine-tuning)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--checkpoint-every", type=int, default=10, help="iterations")
    parser.add_argument(
        "--checkpoint-format", choices=["npz", "pt"], default="npz", help="numpy or torch file"
    )
    parser.add_argument("--out", default="results/train-vehicle")
    args = parser.parse_args(argv)
    check_run_flags(parser, args, "checkpoint_every")
    check_imitation_flags(
        parser,
        args,
        lambda teacher: teacher_layer(teacher, make_params(args.preset, **overrides_of(args))),
    )
    if args.imitate is not None and args.roles != "vehicle":
        parser.error(f"--imitate clones a vehicle layer: --roles vehicle, not {args.roles}")
    if args.imitate is not None and args.init is not None:
        parser.error("--imitate and --init both set the starting actor: give one")
    if args.init is not None and not Path(args.init).is_file():
        parser.error(f"--init = {args.init}: no such file (a run's training_state.pt)")
    if not 0.0 <= args.oversample < 1.0:
        parser.error(f"--oversample = {args.oversample}: must be in [0, 1)")
    if args.features and args.roles == "pedestrian":
        parser.error(
            "--features: derived inputs of the vehicle's observation; --roles "
            "pedestrian trains no vehicle"
        )
    return args


def overrides_of(args: argparse.Namespace) -> dict[str, Any]:
    """Parameter overrides from ``--set``, ``--d-front`` and ``--speeds`` (the grid)."""
    out: dict[str, Any] = dict(args.set)
    for flag, name in (("d_front", "d_front_grid"), ("speeds", "speed_grid")):
        values = getattr(args, flag)
        if values:
            out[name] = list(values)
    return out


def train(args: argparse.Namespace) -> Path:
    """Train, writing the metrics, the learning curve and the checkpoints; returns ``final``."""
    torch.set_num_threads(args.torch_threads)
    torch.manual_seed(args.seed)
    roles = list(ROLES) if args.roles == "both" else [args.roles]
    kwargs = env_kwargs(roles, args.preset, args.vehicle_controller, overrides_of(args))
    centralised = args.critic == "centralised"
    rewards = rewards_of(args)
    schedule = list(args.reward_from)
    env = make_env(
        kwargs,
        roles,
        args.envs,
        args.seed,
        rewards=rewards,
        scenario_mix=scenario_mix(args),
    )
    spaces = {role: env.base_env.base.action_space(role) for role in roles}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        warmup = env.rollout(-(-args.warmup_frames // args.envs), break_when_any_done=False)
        hidden = [int(v) for v in args.hidden.split(",") if v.strip()]
        models = build_roles(roles, spaces, warmup, centralised, hidden, args)
        if args.init is not None:
            load_training_state(Path(args.init), models)
        generator = torch.Generator().manual_seed(args.seed)
        imitation = None
        if args.imitate is not None:
            source = Demonstrations(args.imitate, kwargs, args)
            imitation = clone(source, args.imitate, models[0], spaces["vehicle"], args, generator)
        apply_schedule(rewards, schedule, 0)
        policy = TensorDictSequential(*(m.actor for m in models))
        collector = Collector(
            env,
            policy,
            frames_per_batch=args.frames_per_batch,
            total_frames=args.frames,
            auto_register_policy_transforms=False,
        )
        optimiser = torch.optim.Adam([p for m in models for p in m.loss.parameters()], lr=args.lr)
        info = {
            "algorithm": "MAPPO" if centralised else "IPPO",
            "args": vars(args),
            "command": sys.argv,
        }
        rows: list[dict[str, Any]] = []
        frames = 0
        start = time.perf_counter()
        metrics_path = out / "metrics.csv"
        with open(metrics_path, "w", newline="") as handle:
            log = MetricsLog(handle)
            for iteration, data in enumerate(collector, start=1):
                frames += data.numel()
                row: dict[str, Any] = {"iteration": iteration, "frames": frames}
                row.update(episode_metrics(data, roles))
                warming = iteration <= args.critic_warmup
                row.update(ppo_update(data, models, optimiser, args, generator, warming, imitation))
                imitation_columns(row, imitation, warming, args)
                collector.update_policy_weights_()
                row["wall_time_s"] = time.perf_counter() - start
                rows.append(row)
                log.write(row)
                changed = apply_schedule(rewards, schedule, frames)
                if changed:
                    print(f"from frame {frames}: {', '.join(changed)}", flush=True)
                if iteration % args.checkpoint_every == 0:
                    save(
                        out / f"checkpoint_{frames}.{args.checkpoint_format}",
                        models,
                        spaces,
                        kwargs,
                        {**info, "frames": frames},
                    )
        collector.shutdown()
        final = save(
            out / f"final.{args.checkpoint_format}",
            models,
            spaces,
            kwargs,
            {**info, "frames": frames},
        )
        save_training_state(out / "training_state.pt", models)
        write_learning_curve(rows, roles, out / "learning_curve.png")
    finally:
        if not env.is_closed:
            env.close()
    return final


def save(
    path: Path,
    models: Sequence[RoleModels],
    spaces: dict[str, Any],
    kwargs: dict[str, Any],
    info: dict[str, Any],
) -> Path:
    """A :mod:`vpi_marl.policies` checkpoint of every role's deterministic actor."""
    policies = {m.role: policy_entry(m, spaces[m.role]) for m in models}
    return save_checkpoint(path, policies, env=kwargs, training=info)


def deterministic_actions(models: Sequence[RoleModels], data: TensorDictBase) -> TensorDictBase:
    """The actors' deterministic actions on ``data`` (what the checkpoint reproduces)."""
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for m in models:
            data = m.actor(data)
    return data


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    final = train(parse_args(argv))
    print(f"final policy: {final}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
