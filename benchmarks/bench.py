"""Speed benchmarks: medians over repeated runs, with the targets as ratios.

Run with ``make bench``. Timings are wall-clock medians; the figures and the machine they
were measured on are recorded in docs/performance.md.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np

import vpi_marl
from vpi_marl import crossing_v0, run_episode
from vpi_marl.cli import QUALITATIVE_SCENARIO

ENV_STEPS_TARGET = 50_000.0  # [steps/s], parallel env with both roles learned
OAC_EPISODE_TARGET_MS = 2.0  # [ms], a whole 100-step social force + OAC episode


def median_of(repeats: int, run: Callable[[], float]) -> tuple[float, list[float]]:
    """Run ``run`` ``repeats`` times (after one warm-up); its values and their median."""
    run()
    values = [run() for _ in range(repeats)]
    return statistics.median(values), values


def env_steps_per_second(steps: int) -> float:
    """Parallel env steps per second, both roles learned, actions drawn beforehand."""
    env = crossing_v0.parallel_env(preset="paper")
    rng = np.random.default_rng(0)
    ped = rng.uniform(-1.0, 2.5, size=(steps, 2)).astype(np.float32)
    veh = rng.uniform(-3.0, 3.0, size=(steps, 1)).astype(np.float32)
    actions = [{"pedestrian": ped[i], "vehicle": veh[i]} for i in range(steps)]
    env.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        env.step(action)
        if not env.agents:
            env.reset()
    return steps / (time.perf_counter() - start)


def oac_episode_ms(episodes: int, preset: str) -> float:
    """Mean wall time [ms] of one whole run_episode call (construction included)."""
    start = time.perf_counter()
    for seed in range(episodes):
        run_episode(preset, vehicle="oac", seed=seed, options=QUALITATIVE_SCENARIO)
    return (time.perf_counter() - start) / episodes * 1e3


def main() -> None:
    """Print every benchmark's median and its ratio to the target."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--quick", action="store_true", help="fewer steps, for a smoke run")
    args = parser.parse_args()
    steps = 5_000 if args.quick else 50_000
    episodes = 50 if args.quick else 500

    versions = f"Python {platform.python_version()}, numpy {np.__version__}"
    print(f"vpi_marl {vpi_marl.__version__}, {versions}")
    print(f"{platform.machine()} {platform.processor() or ''}, median of {args.repeats} runs\n")

    median, values = median_of(args.repeats, lambda: env_steps_per_second(steps))
    print(
        f"parallel env, both roles learned: {median:,.0f} steps/s "
        f"(min {min(values):,.0f}, max {max(values):,.0f}); "
        f"target {ENV_STEPS_TARGET:,.0f}: {median / ENV_STEPS_TARGET:.2f}x"
    )
    for preset in ("paper", "reference"):
        median, values = median_of(args.repeats, lambda p=preset: oac_episode_ms(episodes, p))
        print(
            f"run_episode, social force + OAC, {preset}: {median:.3f} ms per 100-step episode "
            f"= {100 / median * 1e3:,.0f} steps/s (min {min(values):.3f}, max "
            f"{max(values):.3f}); target {OAC_EPISODE_TARGET_MS} ms: "
            f"{OAC_EPISODE_TARGET_MS / median:.2f}x"
        )


if __name__ == "__main__":
    main()
