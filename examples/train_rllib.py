"""Multi-agent PPO on crossing_v0 with RLlib: one RLModule per learned role.

Every learned role of the env is an agent and gets its own module (the policy mapping is
the agent id: "pedestrian" -> "pedestrian", "vehicle" -> "vehicle"); a role given a
built-in layer (``--vehicle mpc``) is simulated inside the env. The layers are layer
specs as everywhere (``--vehicle mpc``, ``--predictor kalman:sigma_a=0.5``, ``--layer
KIND=SPEC``); the env's defaults learn both interaction layers. RLlib's new API stack,
through its PettingZoo wrapper ``ParallelPettingZooEnv``. Needs the ``rllib`` extra
(``pip install 'vpi-marl[rllib]'``).

Runs on this machine with no remote env runners by default, and scales by
configuration: ``--num-env-runners`` sampling actors (``--num-envs-per-env-runner``
envs each), ``--num-learners`` learner actors, and ``--address`` to join a running Ray
cluster (``ray start --head`` on the head node, ``--address auto`` there). Writes
``metrics.csv`` (one row per training iteration) and the final checkpoint
(``Algorithm.from_checkpoint(path)`` restores it) to ``--out``::

    python examples/train_rllib.py --iterations 20
    python examples/train_rllib.py --vehicle mpc --iterations 50      # the pedestrian
    python examples/train_rllib.py --address auto --num-env-runners 32 --iterations 500
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import ray
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.connectors.env_to_module import MeanStdFilter
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

from vpi_marl import crossing_v0
from vpi_marl.cli.common import add_layer_flags, add_preset_flag, add_set_flag, layer_specs

ENV_NAME = "vpi_marl_crossing_v0"


def make_env(config: Mapping[str, Any]) -> ParallelPettingZooEnv:
    """The RLlib env: crossing_v0 with ``config`` as its keyword arguments."""
    return ParallelPettingZooEnv(crossing_v0.parallel_env(**config))


def positive(text: str) -> int:
    """An argparse type: an integer >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not >= 1")
    return value


def non_negative(text: str) -> int:
    """An argparse type: an integer >= 0."""
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is not >= 0")
    return value


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    env = parser.add_argument_group("environment")
    add_preset_flag(env)
    add_set_flag(env)
    add_layer_flags(parser, crossing_v0.DEFAULT_ENV_LAYERS)
    scale = parser.add_argument_group("scale")
    scale.add_argument("--address", default=None, help="Ray cluster address ('auto')")
    scale.add_argument("--num-env-runners", type=non_negative, default=0)
    scale.add_argument("--num-envs-per-env-runner", type=positive, default=1)
    scale.add_argument("--num-learners", type=non_negative, default=0)
    scale.add_argument(
        "--torch-threads",
        type=positive,
        default=1,
        help="torch threads in this process (its local env runner and learner); the "
        "small default networks run fastest on one (Ray gives remote actors one each)",
    )
    train = parser.add_argument_group("training")
    train.add_argument("--iterations", type=positive, default=10)
    train.add_argument(
        "--frames-per-batch",
        type=positive,
        default=4000,
        help="env steps per training iteration (per learner with --num-learners > 1)",
    )
    train.add_argument("--minibatch-size", type=positive, default=500, help="env steps")
    train.add_argument("--epochs", type=positive, default=10, help="PPO passes over each batch")
    train.add_argument("--lr", type=float, default=3e-4)
    train.add_argument("--gamma", type=float, default=0.99)
    train.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/rllib"))
    args = parser.parse_args(argv)
    if args.minibatch_size > args.frames_per_batch:
        parser.error(
            f"--minibatch-size {args.minibatch_size} exceeds --frames-per-batch "
            f"{args.frames_per_batch}"
        )
    return args


def build_config(args: argparse.Namespace) -> PPOConfig:
    """Multi-agent PPO, one module per learned role of the env.

    Raises:
        ValueError: for a layer spec or an env argument the env refuses.
    """
    env_config = {"preset": args.preset, **layer_specs(args), **dict(args.set)}
    roles = crossing_v0.parallel_env(**env_config).possible_agents  # validates the arguments
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .env_runners(
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=args.num_envs_per_env_runner,
            # positions, speeds and gaps differ by orders of magnitude
            env_to_module_connector=lambda env, spaces, device: MeanStdFilter(multi_agent=True),
        )
        .learners(num_learners=args.num_learners)
        .multi_agent(
            policies=set(roles),
            policy_mapping_fn=lambda agent_id, episode, **kwargs: agent_id,
        )
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(rl_module_specs={r: RLModuleSpec() for r in roles})
        )
        .training(
            train_batch_size_per_learner=args.frames_per_batch,
            minibatch_size=args.minibatch_size,
            num_epochs=args.epochs,
            lr=args.lr,
            gamma=args.gamma,
        )
        .debugging(seed=args.seed)
    )


def _get(result: Mapping[str, Any], *keys: str) -> Any:
    """``result[k1][k2]...`` or NaN if a level is missing (no episode finished yet)."""
    value: Any = result
    for key in keys:
        if not isinstance(value, Mapping) or key not in value:
            return math.nan
        value = value[key]
    return value


def metrics_row(iteration: int, result: Mapping[str, Any], roles: Sequence[str]) -> dict[str, Any]:
    """One CSV row: sampling progress, returns and each module's PPO losses."""
    row = {
        "iteration": iteration,
        "env_steps": _get(result, "num_env_steps_sampled_lifetime"),
        "episodes": _get(result, "env_runners", "num_episodes_lifetime"),
        "episode_return_mean": _get(result, "env_runners", "episode_return_mean"),
        "episode_len_mean": _get(result, "env_runners", "episode_len_mean"),
        "time_s": _get(result, "time_this_iter_s"),
    }
    for role in roles:
        row[f"{role}_return_mean"] = _get(
            result, "env_runners", "module_episode_returns_mean", role
        )
        for loss in ("policy_loss", "vf_loss", "entropy"):
            row[f"{role}_{loss}"] = _get(result, "learners", role, loss)
    return row


def train(args: argparse.Namespace, config: PPOConfig) -> Path:
    """Train, write ``metrics.csv`` and the checkpoint; returns the checkpoint path."""
    register_env(ENV_NAME, make_env)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "args.json").write_text(json.dumps(vars(args), default=str, indent=2) + "\n")
    roles = sorted(config.policies)
    algo = config.build_algo()
    try:
        with open(args.out / "metrics.csv", "w", newline="") as file:
            writer: csv.DictWriter[str] | None = None
            for iteration in range(1, args.iterations + 1):
                start = time.perf_counter()
                row = metrics_row(iteration, algo.train(), roles)
                if writer is None:
                    writer = csv.DictWriter(file, fieldnames=list(row))
                    writer.writeheader()
                writer.writerow(row)
                file.flush()
                print(
                    f"iteration {iteration}: {row['env_steps']:.0f} env steps, mean return "
                    f"{row['episode_return_mean']:.3f}, {time.perf_counter() - start:.1f} s",
                    flush=True,
                )
        checkpoint = Path(algo.save_to_path((args.out / "checkpoint").resolve()))
    finally:
        algo.stop()
    print(f"checkpoint: {checkpoint}\nmetrics: {args.out / 'metrics.csv'}")
    return checkpoint


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    args = parse_args(argv)
    try:
        config = build_config(args)
    except ValueError as error:  # an invalid env argument, before Ray starts
        print(f"error: {error}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.torch_threads)
    ray.init(address=args.address, include_dashboard=False)
    try:
        train(args, config)
    finally:
        ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
