"""The VMAS anchor of the batched engine's figures: ``simple_spread`` env-steps/s on the CPU.

VMAS (the ``bench`` extra) steps ``num_envs`` copies of its scenario at once as torch
tensors; an env-step is one step of one copy, so a batched step counts ``num_envs``. The
scenario has its default number of agents (3), continuous actions drawn uniformly in
[-1, 1] beforehand from one seeded generator, no episode end (VMAS's default
``max_steps=None``), torch on :data:`torch_threads.TORCH_THREADS` thread(s). Run on its
own::

    python benchmarks/vmas_anchor.py --steps 200
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import time

from torch_threads import TORCH_THREADS, torch_threads

SCENARIO = "simple_spread"
BATCH_SIZES = (1, 64, 1_024, 4_096)
WARMUP_STEPS = 5  # untimed steps after the reset, before the timed ones


def vmas_missing() -> str | None:
    """Why the VMAS anchor cannot run here (a note naming the extra), or None."""
    missing = [name for name in ("torch", "vmas") if importlib.util.find_spec(name) is None]
    if not missing:
        return None
    return f"{' and '.join(missing)} not installed (pip install -e '.[bench]', or make bench)"


def vmas_steps_per_second(num_envs: int, steps: int) -> float:
    """VMAS ``simple_spread`` env-steps/s: ``num_envs * steps`` over the wall time of ``steps``."""
    for name, value in (("num_envs", num_envs), ("steps", steps)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an int >= 1, got {value!r}")
    import torch
    import vmas

    with torch_threads():
        env = vmas.make_env(SCENARIO, num_envs=num_envs, device="cpu", seed=0)
        generator = torch.Generator().manual_seed(0)
        shapes = [(num_envs, *env.get_agent_action_space(agent).shape) for agent in env.agents]
        actions = [
            [torch.rand(shape, generator=generator) * 2 - 1 for shape in shapes]
            for _ in range(WARMUP_STEPS + steps)
        ]
        env.reset()
        for action in actions[:WARMUP_STEPS]:
            env.step(action)
        start = time.perf_counter()
        for action in actions[WARMUP_STEPS:]:
            env.step(action)
        return num_envs * steps / (time.perf_counter() - start)


def main() -> None:
    """Print the median env-steps/s at each batch size."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="timed batched steps per run")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    note = vmas_missing()
    if note is not None:
        raise SystemExit(f"VMAS anchor: skipped, {note}")
    print(f"VMAS {SCENARIO}, CPU, torch threads {TORCH_THREADS}, median of {args.repeats}")
    for num_envs in BATCH_SIZES:
        values = [vmas_steps_per_second(num_envs, args.steps) for _ in range(args.repeats)]
        print(
            f"num_envs {num_envs:5,d}: {statistics.median(values):12,.0f} env-steps/s "
            f"(min {min(values):,.0f}, max {max(values):,.0f})"
        )


if __name__ == "__main__":
    main()
