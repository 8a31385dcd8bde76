"""Env throughput inside TorchRL: the native batched env against the PettingZoo wrapper.

Frames are env steps (one frame = one step of every agent of one episode). The native
env is :class:`vpi_marl.torchrl.CrossingEnv` with B episodes in one ``EnvBase``; the
wrapper path is each crossing in TorchRL's ``PettingZooWrapper``, several of them in
``SerialEnv`` or ``ParallelEnv``. Both run in the training script's collector set-up
(its step and return counters, its untrained actors as the policy, torch on one thread);
each figure is the median of ``--repeats`` timed batches after one warm-up batch. At the
end the native env at the largest B and 6 wrapped envs in ``SerialEnv`` (the training
script's former set-up) collect ``--pairs`` batches each, taking turns, and the ratio is
the median of the batch pairs' ratios: a change in the machine's load falls on both.
Run with ``make bench`` (when the ``rl`` extra is installed) or on its own::

    python benchmarks/torchrl_throughput.py --roles vehicle --infos episode
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from functools import partial
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "examples"))

import train_torchrl
from bench import env_steps_per_second
from torch_threads import TORCH_THREADS, torch_threads
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import MarlGroupMapType

from vpi_marl import crossing_v0
from vpi_marl.torchrl import INFO_LEVELS


def wrapped_env(kwargs: dict, infos: str) -> EnvBase:
    """One crossing in TorchRL's PettingZoo wrapper, each role its own group."""
    with warnings.catch_warnings():
        # The wrapper warns for any PettingZoo other than the one it is tested with.
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        return PettingZooWrapper(
            crossing_v0.parallel_env(infos=infos, **kwargs),
            group_map=MarlGroupMapType.ONE_GROUP_PER_AGENT,
            return_state=False,  # the IPPO set-up of the training script's defaults
            done_on_any=True,
        )


def wrapper_env(kwargs: dict, roles: list[str], n_envs: int, vectorise: str, infos: str) -> EnvBase:
    """``n_envs`` wrapped crossings (in ``SerialEnv`` or ``ParallelEnv``) with the counters."""
    factory = partial(wrapped_env, kwargs, infos)
    if n_envs == 1:
        base = factory()
    elif vectorise == "serial":
        base = SerialEnv(n_envs, factory)
    else:
        base = ParallelEnv(n_envs, factory, mp_start_method="fork")
    env = train_torchrl.with_counters(base, roles)
    env.set_seed(0)
    return env


def wrapper_steps_per_second(kwargs: dict, steps: int, roles: list[str], infos: str) -> float:
    """TorchRL PettingZooWrapper rollout steps/s with random actions (no policy)."""
    env = wrapper_env(kwargs, roles, 1, "serial", infos)
    env.rollout(100, break_when_any_done=False)
    start = time.perf_counter()
    env.rollout(steps, break_when_any_done=False)
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


class TimedCollector:
    """A Collector on the env ``make()`` builds, the training script's actors as the policy."""

    def __init__(
        self, make: Callable[[], EnvBase], kwargs: dict, roles: list[str], frames: int, batches: int
    ) -> None:
        self.env = make()
        args = train_torchrl.parse_args([])
        probe = crossing_v0.parallel_env(**kwargs)
        warmup = self.env.rollout(50, break_when_any_done=False)
        spaces = {role: probe.action_space(role) for role in roles}
        models = train_torchrl.build_roles(roles, spaces, warmup, False, [64, 64], args)
        policy = train_torchrl.TensorDictSequential(*(m.actor for m in models))
        self.frames = frames
        self.collector = Collector(
            self.env,
            policy,
            frames_per_batch=frames,
            total_frames=frames * batches,
            auto_register_policy_transforms=False,
        )
        self.batches = iter(self.collector)

    def rate(self) -> float:
        """Frames/s of the next batch, torch on one thread."""
        # Closing a SerialEnv or ParallelEnv gives torch threads back (one per worker):
        # two threads on two busy cores run several times slower.
        torch.set_num_threads(1)
        start = time.perf_counter()
        next(self.batches)
        return self.frames / (time.perf_counter() - start)

    def close(self) -> None:
        """Shut the collector and the env down."""
        self.collector.shutdown()
        if not self.env.is_closed:
            self.env.close()


def collector_frames_per_second(
    make: Callable[[], EnvBase], kwargs: dict, roles: list[str], frames: int, repeats: int
) -> float:
    """Median Collector frames/s over ``repeats`` batches after a warm-up batch."""
    timed = TimedCollector(make, kwargs, roles, frames, repeats + 1)
    rates = [timed.rate() for _ in range(repeats + 1)][1:]
    timed.close()
    return statistics.median(rates)


def paired_ratio(
    native: TimedCollector, wrapper: TimedCollector, repeats: int
) -> tuple[float, float, float]:
    """Median native and wrapper frames/s and the median of their ratios, batch by batch.

    The two collectors take turns, so that a change in the machine's load falls on both.
    """
    native.rate(), wrapper.rate()  # warm-up
    pairs = [(native.rate(), wrapper.rate()) for _ in range(repeats)]
    ratios = [a / b for a, b in pairs]
    return (
        statistics.median(a for a, _ in pairs),
        statistics.median(b for _, b in pairs),
        statistics.median(ratios),
    )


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
        make = partial(wrapper_env, kwargs, roles, n_envs, "serial", "episode")
        return collector_frames_per_second(make, kwargs, roles, frames, repeats)


def main() -> int:
    """Print the tables of docs/performance.md's TorchRL sections."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--roles", choices=["vehicle", "pedestrian", "both"], default="vehicle")
    parser.add_argument("--infos", choices=list(INFO_LEVELS), default="episode")
    parser.add_argument(
        "--frames", type=int, default=2400, help="frames per timed batch of the wrapper"
    )
    parser.add_argument(
        "--steps", type=int, default=20, help="steps per timed batch of the native env"
    )
    parser.add_argument(
        "--batch-sizes",
        type=lambda text: [int(v) for v in text.split(",")],
        default=[1, 64, 1024],
        help="B of the native env, e.g. 1,64,1024",
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--pairs", type=int, default=5, help="batches of each for the ratio, taking turns"
    )
    parser.add_argument("--quick", action="store_true", help="raw env and wrapper only")
    args = parser.parse_args()
    torch.set_num_threads(TORCH_THREADS)
    warnings.filterwarnings("ignore", message=".* has no batched form")  # said once, here
    roles = ["pedestrian", "vehicle"] if args.roles == "both" else [args.roles]
    kwargs = train_torchrl.env_kwargs(roles, "paper", "oac", {})
    raw = env_steps_per_second(20_000, **kwargs, infos=args.infos)
    print(f"roles {roles}, infos={args.infos!r}, torch threads {TORCH_THREADS}")
    print(f"raw PettingZoo env                       {raw:10,.0f} steps/s")
    wrapped = wrapper_steps_per_second(kwargs, args.frames, roles, args.infos)
    print(f"TorchRL wrapper, random actions          {wrapped:10,.0f} steps/s")
    if args.quick:
        return 0
    for n_envs, vectorise in ((1, "serial"), (4, "serial"), (6, "serial"), (4, "parallel")):
        make = partial(wrapper_env, kwargs, roles, n_envs, vectorise, args.infos)
        rate = collector_frames_per_second(make, kwargs, roles, args.frames, args.repeats)
        label = "1 env" if n_envs == 1 else f"{n_envs} envs, {vectorise.capitalize()}Env"
        print(f"Collector + actor, wrapper, {label:13s}{rate:10,.0f} frames/s")
    for b in args.batch_sizes:
        make = partial(train_torchrl.make_env, kwargs, roles, b, 0, args.infos)
        rate = collector_frames_per_second(make, kwargs, roles, b * args.steps, args.repeats)
        print(f"Collector + actor, CrossingEnv B = {b:<6,d}{rate:10,.0f} frames/s")
    b = args.batch_sizes[-1]
    native = TimedCollector(
        partial(train_torchrl.make_env, kwargs, roles, b, 0, args.infos),
        kwargs,
        roles,
        b * args.steps,
        args.pairs + 1,
    )
    wrapper = TimedCollector(
        partial(wrapper_env, kwargs, roles, 6, "serial", args.infos),
        kwargs,
        roles,
        args.frames,
        args.pairs + 1,
    )
    native_rate, wrapper_rate, ratio = paired_ratio(native, wrapper, args.pairs)
    native.close()
    wrapper.close()
    print(
        f"taking turns, {args.pairs} batches each: CrossingEnv B = {b:,d} {native_rate:,.0f} "
        f"frames/s, wrapper in SerialEnv of 6 {wrapper_rate:,.0f} frames/s; "
        f"ratio {ratio:.1f}x (median of the pairs)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
