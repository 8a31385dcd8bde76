"""Env throughput inside TorchRL: raw env, PettingZoo wrapper, Collector with 1 and 4 envs.

Frames are env steps (one frame = one step of every agent). Each figure is the median of
``--repeats`` timed batches after one warm-up batch, torch on one thread. Run with
``make bench`` (when the ``rl`` extra is installed) or on its own::

    python benchmarks/torchrl_throughput.py --roles vehicle --infos episode
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "examples"))

import train_torchrl
from bench import env_steps_per_second
from torch_threads import TORCH_THREADS, torch_threads
from torchrl.collectors import Collector

from vpi_marl import crossing_v0


def wrapper_steps_per_second(kwargs: dict, steps: int, roles: list[str], infos: str) -> float:
    """TorchRL PettingZooWrapper rollout steps/s with random actions (no policy)."""
    env = train_torchrl.make_env(kwargs, roles, False, 1, "serial", 0, infos)
    env.rollout(100, break_when_any_done=False)
    start = time.perf_counter()
    env.rollout(steps, break_when_any_done=False)
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def collector_frames_per_second(
    kwargs: dict,
    roles: list[str],
    n_envs: int,
    vectorise: str,
    infos: str,
    frames: int,
    repeats: int,
) -> float:
    """Collector frames/s with the training script's (untrained) actors as the policy."""
    env = train_torchrl.make_env(kwargs, roles, False, n_envs, vectorise, 0, infos)
    args = train_torchrl.parse_args([])
    probe = crossing_v0.parallel_env(**kwargs)
    warmup = env.rollout(50, break_when_any_done=False)
    spaces = {role: probe.action_space(role) for role in roles}
    models = train_torchrl.build_roles(roles, spaces, warmup, False, [64, 64], args)
    policy = train_torchrl.TensorDictSequential(*(m.actor for m in models))
    collector = Collector(
        env,
        policy,
        frames_per_batch=frames,
        total_frames=frames * (repeats + 1),
        auto_register_policy_transforms=False,
    )
    times = []
    start = time.perf_counter()
    for _ in collector:
        now = time.perf_counter()
        times.append(now - start)
        start = now
    collector.shutdown()
    if not env.is_closed:
        env.close()
    return frames / statistics.median(times[1:])


def serial_collector_frames_per_second(
    n_envs: int = 6, frames: int = 6_000, repeats: int = 3
) -> float:
    """Today's training collector: frames/s with ``n_envs`` envs in one ``SerialEnv``.

    The training script's defaults (the vehicle learned against the social force
    pedestrian, ``paper``, ``infos="episode"``, its untrained actor as the policy), the
    median of ``repeats`` batches of ``frames`` frames after one warm-up batch, torch on
    :data:`torch_threads.TORCH_THREADS` thread(s).
    """
    for name, value in (("n_envs", n_envs), ("frames", frames), ("repeats", repeats)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an int >= 1, got {value!r}")
    if frames % n_envs:
        raise ValueError(f"frames must be a multiple of n_envs = {n_envs}, got {frames}")
    defaults = train_torchrl.parse_args([])
    roles = ["vehicle"]  # make train's --roles
    kwargs = train_torchrl.env_kwargs(roles, defaults.preset, defaults.vehicle_controller, {})
    with torch_threads():
        return collector_frames_per_second(
            kwargs, roles, n_envs, "serial", "episode", frames, repeats
        )


def main() -> int:
    """Print the table of docs/performance.md's TorchRL section."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--roles", choices=["vehicle", "pedestrian", "both"], default="vehicle")
    parser.add_argument("--infos", choices=list(crossing_v0.INFO_LEVELS), default="episode")
    parser.add_argument("--frames", type=int, default=2000, help="frames per timed batch")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="raw env and wrapper only")
    args = parser.parse_args()
    torch.set_num_threads(TORCH_THREADS)
    roles = ["pedestrian", "vehicle"] if args.roles == "both" else [args.roles]
    kwargs = train_torchrl.env_kwargs(roles, "paper", "oac", {})
    raw = env_steps_per_second(20_000, **kwargs, infos=args.infos)
    print(f"roles {roles}, infos={args.infos!r}, torch threads {TORCH_THREADS}")
    print(f"raw PettingZoo env                 {raw:10,.0f} steps/s")
    wrapped = wrapper_steps_per_second(kwargs, args.frames, roles, args.infos)
    print(f"TorchRL wrapper, random actions    {wrapped:10,.0f} steps/s")
    if args.quick:
        return 0
    for n_envs, vectorise in ((1, "serial"), (4, "serial"), (4, "parallel")):
        rate = collector_frames_per_second(
            kwargs, roles, n_envs, vectorise, args.infos, args.frames, args.repeats
        )
        label = "1 env" if n_envs == 1 else f"{n_envs} envs, {vectorise.capitalize()}Env"
        print(f"Collector + actor, {label:16s}{rate:10,.0f} frames/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
