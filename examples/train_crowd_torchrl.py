"""Train a crowd's vehicles, pedestrians or both with TorchRL: PPO, one policy per role.

The env is :class:`vpi_marl.torchrl.CrowdCrossingEnv`: ``--envs`` crowds of a crowd
scenario (``crowd_crossing`` by default: 3 + 3 pedestrians, a vehicle in each of two
lanes) stepped at once, one group per role that learns (``--learn``), with an agent
axis. Each role has one actor and one critic applied to every agent of its group
(parameter sharing; the critic reads the agent's own observation, IPPO), built as
:mod:`train_torchrl` builds a role's; the road users that do not learn are driven by
their layers (the crowd's social force pedestrians, ``--vehicle`` for the vehicles).
The rewards are the env's (its card, :mod:`vpi_marl.crowd_crossing_v0`).

At the end the deterministic policy drives ``--eval-episodes`` crowds drawn from
``--eval-seed``, and the same crowds run again with the built-in layers alone
(``--vehicle`` for every vehicle, the social force pedestrians), both summarised as
``vpi-marl crowd`` summarises them::

    python examples/train_crowd_torchrl.py --learn vehicles --out results/train-crowd

(``make train-crowd``, 7-8 minutes on a shared 2-core VM; docs/crowds.md has its results.)

Outputs in ``--out``: ``metrics.csv`` (one row per iteration), ``learning_curve.png``,
``training_state.pt`` (every trained role's actor and critic), ``final.npz`` (each
trained role's deterministic actor, the ``crowd_vehicle`` and ``crowd_pedestrian``
policies of a :mod:`vpi_marl.policies` checkpoint: ``crowd_policy:checkpoint=...``
drives a crowd's road users of either role with them, :mod:`vpi_marl.crowd.policy`) and
``evaluation.json`` (the two summaries). Run ``python examples/train_crowd_torchrl.py
--help``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from train_torchrl import (
    MetricsLog,
    RoleModels,
    add_imitation_flags,
    add_ppo_flags,
    build_roles,
    check_imitation_flags,
    check_run_flags,
    clone,
    deterministic_actions,
    episode_returns,
    imitation_columns,
    learning_curve,
    policy_entry,
    ppo_update,
    save_training_state,
    teacher_spec,
    with_counters,
)

from vpi_marl.cli.common import format_value, table
from vpi_marl.crowd.engine import CrowdSimulation, batched_vehicle_layer
from vpi_marl.crowd.env import BatchedCrowdEnv, row_generators
from vpi_marl.crowd.observations import vehicle_observations
from vpi_marl.crowd.scenario import is_crowd
from vpi_marl.crowd.summary import summarise
from vpi_marl.params import make_params
from vpi_marl.policies import save_checkpoint
from vpi_marl.specs import LayerSpec, parse_spec_text
from vpi_marl.torchrl import CrowdCrossingEnv

#: ``--learn`` (the env's ``learned``) -> the roles that train.
LEARN = {"vehicles": ["vehicle"], "pedestrians": ["pedestrian"], "all": ["pedestrian", "vehicle"]}


def env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """The crowd env's arguments (``crowd_crossing_v0.batched_env``'s)."""
    return {
        "scenario": parse_spec_text("scenario", args.scenario),
        "learned": args.learn,
        "vehicle": parse_spec_text("vehicle", args.vehicle),
        "preset": args.preset,
        "time_limit": args.time_limit,
    }


def mask_ended_steps(data: TensorDictBase, role_models: RoleModels) -> None:
    """Zero the advantage where the role's agent had already ended, normalise the rest.

    An agent that has ended (across, clear of the crosswalk) stays in its group, done,
    until its row restarts; its actions there do nothing, so with a zero advantage they
    add nothing to the policy's loss. The other steps' advantages are normalised over the
    batch (the loss's own normalisation, over every step, is switched off).
    """
    role = role_models.role
    live = ~data.get((role, "done"))
    advantage = data.get((role, "advantage"))
    kept = advantage[live]
    scale = kept.std().clamp_min(1e-8) if kept.numel() > 1 else torch.ones(())
    centred = (advantage - (kept.mean() if kept.numel() else 0.0)) / scale
    data.set((role, "advantage"), torch.where(live, centred, torch.zeros_like(advantage)))


class CrowdDemonstrations:
    """The vehicles' crowd observations with a teacher's commands (``--imitate``).

    The teacher (a vehicle layer spec, such as ``oac``) is the ``vehicle=`` layer of
    ``--envs`` crowds of the training's scenario (seeded from ``--seed``; their pedestrians
    the social force crowd's, whatever ``--learn``); each step
    labels every vehicle's observation (:func:`vehicle_observations`, the env's) with
    the teacher's command for it, capped behind a leader as the crowd caps it
    (``CrowdSimulation.layer_command``). Who drives is :meth:`collect`'s choice: the
    teacher (its own crowds), or the cloned actor, whose vehicles the crowd then treats
    as learned (DAgger: the teacher labels the states the actor visits). Only vehicles
    still in their episode (not clear of the crosswalk) are recorded; crowds run on
    from one collection to the next, each row restarted from its generator when it ends.
    """

    def __init__(self, teacher: str, kwargs: dict[str, Any], args: argparse.Namespace) -> None:
        self.params = make_params(kwargs["preset"], time_limit=kwargs["time_limit"])
        self.sampler = LayerSpec.of("scenario", kwargs["scenario"]).build(self.params)
        self.teacher = parse_spec_text("vehicle", teacher)
        self.envs, self.seed = args.envs, args.seed
        self.steps = -(-args.imitate_frames // args.envs)
        #: the teacher's crowds (False) and the actor's (True: its vehicles learned), each
        #: started when first driven, with their rows' generators
        self._crowds: dict[bool, tuple[CrowdSimulation, list[np.random.Generator]]] = {}

    def crowd(self, driven: bool) -> CrowdSimulation:
        """The teacher's crowds, or the actor's (``driven``)."""
        if driven not in self._crowds:
            sim = CrowdSimulation.of_scenario(
                self.params,
                self.sampler,
                self.envs,
                vehicle=self.teacher,
                learned_vehicles=range(self.sampler.n_veh) if driven else (),
            )
            self._crowds[driven] = sim, row_generators(self.seed, self.envs)
            self._restart(driven, np.arange(self.envs))
        return self._crowds[driven][0]

    def _restart(self, driven: bool, rows: np.ndarray) -> None:
        sim, generators = self._crowds[driven]
        rngs = [generators[row] for row in rows.tolist()]
        sim.reset(rows, [self.sampler.sample(rng, {}) for rng in rngs], rngs)

    def collect(self, driver: Any = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``--imitate-frames`` steps: ``(N, 39)`` observations, ``(N, 1)`` commands [m/s^2].

        ``driver`` maps ``(B, n_veh, 39)`` observations to ``(B, n_veh, 1)`` actions
        (None: the teacher drives).
        """
        driven = driver is not None
        sim = self.crowd(driven)
        low, high = self.params.u_min, self.params.u_max
        observations, labels = [], []
        for _ in range(self.steps):
            observed = vehicle_observations(sim)
            live = sim.running[:, None] & ~sim.vehicle_done()
            if driven:
                actions = np.asarray(driver(observed), dtype=float)[..., 0]
                sim.set_actions(vehicles=np.clip(actions, low, high))
            sim.step()
            observations.append(observed[live])
            labels.append(np.clip(sim.layer_command, low, high)[live][:, None])
            ended = np.flatnonzero(~sim.running)
            if ended.size:
                self._restart(driven, ended)
        return (
            torch.as_tensor(np.concatenate(observations), dtype=torch.float32),
            torch.as_tensor(np.concatenate(labels), dtype=torch.float32),
        )


def check_teacher(teacher: str, params: Any) -> None:
    """ValueError unless ``teacher`` is a vehicle layer a crowd's vehicles can run."""
    batched_vehicle_layer(teacher_spec(teacher), params, 1, "--imitate")  # names the flag


def learned_crowds(
    models: Sequence[RoleModels], kwargs: dict[str, Any], episodes: int, seed: int
) -> list[dict[str, Any]]:
    """The crowds of ``seed`` driven by the deterministic policy: each row's metrics."""
    env = BatchedCrowdEnv(episodes, autoreset=None, **kwargs)
    observations, _ = env.reset(seed=seed)
    groups = {m.role: [a for a in env.possible_agents if env.index[a][0] == m.role] for m in models}
    while env.sim.running.any():
        data = TensorDict(
            {
                role: {
                    "observation": torch.as_tensor(np.stack([observations[a] for a in agents], 1))
                }
                for role, agents in groups.items()
            },
            batch_size=[episodes],
        )
        data = deterministic_actions(models, data)
        actions = {
            agent: data.get((role, "action"))[:, i].numpy().astype(float)
            for role, agents in groups.items()
            for i, agent in enumerate(agents)
        }
        observations, *_ = env.step(actions)
    return [env.sim.metrics(row) for row in range(episodes)]


def built_in_crowds(kwargs: dict[str, Any], episodes: int, seed: int) -> list[dict[str, Any]]:
    """The same crowds of ``seed`` with the built-in layers alone: each row's metrics."""
    params = make_params(kwargs["preset"], time_limit=kwargs["time_limit"])
    sampler = LayerSpec.of("scenario", kwargs["scenario"]).build(params)
    sim = CrowdSimulation.of_scenario(params, sampler, episodes, vehicle=kwargs["vehicle"])
    rngs = row_generators(seed, episodes)
    sim.reset(np.arange(episodes), [sampler.sample(rng, {}) for rng in rngs], rngs)
    while sim.running.any():
        sim.step()
    return [sim.metrics(row) for row in range(episodes)]


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--learn", choices=list(LEARN), default="vehicles")
    parser.add_argument(
        "--scenario", default="crowd_crossing", help="a crowd scenario, NAME[:KEY=VALUE,...]"
    )
    parser.add_argument(
        "--vehicle",
        default="oac",
        help="the vehicles' layer when they do not learn, and the baseline's",
    )
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--time-limit", type=float, default=20.0, help="episode length [s]")
    add_ppo_flags(
        parser,
        frames=2_097_152,
        frames_per_batch=16_384,
        envs=512,
        epochs=8,
        minibatch_size=2048,
        gamma=0.995,
        hidden="128,128",
    )
    parser.add_argument(
        "--mask-ended",
        action="store_true",
        help="leave out of the policy's loss the steps of agents that had already ended",
    )
    add_imitation_flags(
        parser,
        "first clone this vehicle layer's commands in crowds (behaviour cloning, e.g. oac), "
        "then run PPO from the cloned actor",
    )
    parser.add_argument("--eval-episodes", type=int, default=500, help="crowds of the evaluation")
    parser.add_argument("--eval-seed", type=int, default=1, help="seed of the evaluation's crowds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="results/train-crowd")
    args = parser.parse_args(argv)
    check_run_flags(parser, args, "eval_episodes")
    if args.eval_seed == args.seed:
        parser.error(
            f"--eval-seed = {args.eval_seed}: the training's --seed, so the evaluation would "
            "run the training's first crowds; give another"
        )
    if not (math.isfinite(args.time_limit) and args.time_limit > 0):
        parser.error(f"--time-limit = {args.time_limit}: must be finite and > 0")
    try:
        sampler = LayerSpec.of("scenario", parse_spec_text("scenario", args.scenario)).build(
            make_params(args.preset, time_limit=args.time_limit)
        )
        LayerSpec.of("vehicle", parse_spec_text("vehicle", args.vehicle))
    except ValueError as error:
        parser.error(str(error))
    if not is_crowd(sampler):
        parser.error(
            f"--scenario = {args.scenario!r}: a one-on-one scenario; train it with train_torchrl.py"
        )
    params = make_params(args.preset, time_limit=args.time_limit)
    check_imitation_flags(parser, args, lambda teacher: check_teacher(teacher, params))
    if args.imitate is None and args.critic_warmup:
        parser.error(
            f"--critic-warmup = {args.critic_warmup} needs --imitate: it keeps the cloned "
            "actor while the critic learns (this script has no other starting actor)"
        )
    if args.imitate is not None and "vehicle" not in LEARN[args.learn]:
        parser.error(f"--imitate clones a vehicle layer: --learn vehicles or all, not {args.learn}")
    args.features = ()  # the crowd's observations have no derived inputs
    return args


def train(args: argparse.Namespace) -> dict[str, Any]:
    """Train, write the outputs, evaluate; returns the two summaries."""
    torch.set_num_threads(args.torch_threads)
    torch.manual_seed(args.seed)
    roles = LEARN[args.learn]
    kwargs = env_kwargs(args)
    crowd = CrowdCrossingEnv(args.envs, **kwargs)
    spaces = {role: crowd.base.action_space(agents[0]) for role, agents in crowd.groups.items()}
    env = with_counters(crowd, roles)
    env.set_seed(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        warmup = env.rollout(-(-args.warmup_frames // args.envs), break_when_any_done=False)
        hidden = [int(v) for v in args.hidden.split(",") if v.strip()]
        models = build_roles(roles, spaces, warmup, False, hidden, args)
        after_gae = mask_ended_steps if args.mask_ended else None
        for m in models:  # mask_ended_steps normalises the advantages of the live steps
            m.loss.normalize_advantage = not args.mask_ended
        generator = torch.Generator().manual_seed(args.seed)
        imitation = None
        if args.imitate is not None:
            vehicles = next(m for m in models if m.role == "vehicle")
            source = CrowdDemonstrations(args.imitate, kwargs, args)
            imitation = clone(source, args.imitate, vehicles, spaces["vehicle"], args, generator)
        collector = Collector(
            env,
            TensorDictSequential(*(m.actor for m in models)),
            frames_per_batch=args.frames_per_batch,
            total_frames=args.frames,
            auto_register_policy_transforms=False,
        )
        optimiser = torch.optim.Adam([p for m in models for p in m.loss.parameters()], lr=args.lr)
        rows: list[dict[str, Any]] = []
        frames, start = 0, time.perf_counter()
        with open(out / "metrics.csv", "w", newline="") as handle:
            log = MetricsLog(handle)
            for iteration, data in enumerate(collector, start=1):
                frames += data.numel()
                row: dict[str, Any] = {"iteration": iteration, "frames": frames}
                row.update(episode_returns(data, roles))
                warming = iteration <= args.critic_warmup
                row.update(
                    ppo_update(
                        data, models, optimiser, args, generator, warming, imitation, after_gae
                    )
                )
                imitation_columns(row, imitation, warming, args)
                collector.update_policy_weights_()
                row["wall_time_s"] = time.perf_counter() - start
                rows.append(row)
                log.write(row)
        collector.shutdown()
        save_training_state(out / "training_state.pt", models)
        save_checkpoint(
            out / "final.npz",
            {f"crowd_{m.role}": policy_entry(m, spaces[m.role]) for m in models},
            env=kwargs,
            training={"algorithm": "PPO", "frames": frames, "command": sys.argv},
        )
        panels = [("episode return per agent", [f"return_{r}" for r in roles])]
        panels += [("episode length [steps]", ["episode_length"])]
        learning_curve(rows, panels, out / "learning_curve.png")
    finally:
        if not env.is_closed:
            env.close()
    learned = summarise(learned_crowds(models, kwargs, args.eval_episodes, args.eval_seed))
    built_in = summarise(built_in_crowds(kwargs, args.eval_episodes, args.eval_seed))
    evaluation = {"learned": learned, "built_in": built_in, "args": vars(args)}
    (out / "evaluation.json").write_text(json.dumps(evaluation, indent=2, default=str))
    return evaluation


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: train, then print the evaluation's two summaries side by side."""
    args = parse_args(argv)
    evaluation = train(args)
    learned, built_in = evaluation["learned"], evaluation["built_in"]
    print(f"{args.eval_episodes} crowds of --eval-seed {args.eval_seed}, {args.scenario}")
    shown = [[k, format_value(v), format_value(built_in[k])] for k, v in learned.items()]
    print(table(["metric", f"learned {args.learn}", f"built-in ({args.vehicle})"], shown))
    return 0


if __name__ == "__main__":
    sys.exit(main())
