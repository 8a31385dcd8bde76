"""The batched engine's figures: env-steps/s at each B, and memory at B = 4,096.

Each figure is printed with its ratio to an anchor measured in the same run: the single
parallel env's steps/s (both roles learned), VMAS's ``simple_spread`` at the same B, and
the budget of 300 MiB. Called by bench.py; on its own: ``python benchmarks/batched_engine.py``.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from peak_rss import peak_rss_mib

from vpi_marl import crossing_v0

#: The batch sizes of the figures (those of the VMAS anchor).
BATCH_SIZES = (1, 64, 1_024, 4_096)
#: The layers of the two figures: both roles learned, and the vehicle learned against
#: the social force pedestrian.
CASES = {
    "both roles learned": {},
    "vehicle learned, social force pedestrian": {
        "pedestrian": "social_force",
        "vehicle": "learned",
    },
}
#: The issue's targets: 100x the single env at B = 1,024; ahead of VMAS from B = 64.
SINGLE_ENV_RATIO_TARGET = 100.0
MEMORY_BUDGET_MIB = 300.0

MEMORY = """
import numpy as np
from vpi_marl import crossing_v0
env = crossing_v0.batched_env(4096)
env.reset(seed=0)
actions = {a: np.zeros((4096, *env.action_space(a).shape)) for a in env.possible_agents}
for _ in range(250):
    env.step(actions)
"""


#: Steps before the timing starts: an episode's length, so that the timed steps reset the
#: episodes that end in them as a long run does (the first episodes all start together
#: and end together, about 100 steps later).
WARM_UP_STEPS = 100


def batched_steps_per_second(num_envs: int, steps: int, **layers: str) -> float:
    """Env-steps/s (B x steps / wall time) of ``crossing_v0.batched_env``, random actions.

    Timed after :data:`WARM_UP_STEPS` steps, in the steady state of automatic resets.
    """
    env = crossing_v0.batched_env(num_envs, preset="paper", **layers)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    spaces = {agent: env.action_space(agent) for agent in env.possible_agents}

    def draw(count: int) -> list[dict[str, np.ndarray]]:
        return [
            {
                agent: rng.uniform(space.low, space.high, (num_envs, *space.shape))
                for agent, space in spaces.items()
            }
            for _ in range(count)
        ]

    for step in draw(WARM_UP_STEPS):
        env.step(step)
    actions = draw(steps)
    start = time.perf_counter()
    for step in actions:
        env.step(step)
    return num_envs * steps / (time.perf_counter() - start)


def batched_figures(single_env: float, vmas: dict[int, float], repeats: int, quick: bool) -> None:
    """Print env-steps/s per case and B with the ratios, then the memory at B = 4,096."""
    print(
        "\nBatched engine (crossing_v0.batched_env, paper preset, autoreset next_step, "
        f"timed after {WARM_UP_STEPS} steps)"
    )
    for case, layers in CASES.items():
        medians = {}
        for num_envs in BATCH_SIZES:
            steps = max(20, (2_000 if quick else 20_000) // num_envs)
            values = [batched_steps_per_second(num_envs, steps, **layers) for _ in range(repeats)]
            median = medians[num_envs] = statistics.median(values)
            line = (
                f"{case}, B = {num_envs:,}: {median:,.0f} env-steps/s (min {min(values):,.0f}, "
                f"max {max(values):,.0f}); {median / single_env:.1f}x the single env"
            )
            if num_envs == 1_024:
                line += f" (target {SINGLE_ENV_RATIO_TARGET:.0f}x)"
            if num_envs in vmas:
                line += f"; {median / vmas[num_envs]:.2f}x VMAS simple_spread"
            print(line)
        print(step_cost_model(case, medians, single_env))
    memory = peak_rss_mib(MEMORY)
    print(
        f"peak RSS, B = 4,096 both roles learned, 250 steps: {memory:.0f} MiB; budget "
        f"{MEMORY_BUDGET_MIB:.0f} MiB: {MEMORY_BUDGET_MIB / memory:.2f}x"
    )


def step_cost_model(case: str, rates: dict[int, float], single_env: float) -> str:
    """The step's cost as a fixed part and a part per episode, fitted from B >= 64.

    Said against what 100x the single env at B = 1,024 would need: a step of
    ``1024 / (100 x single env steps/s)``.
    """
    sizes = np.array([b for b in rates if b >= 64], dtype=float)
    seconds = np.array([b / rates[int(b)] for b in sizes])
    per_episode, fixed = np.polyfit(sizes, seconds, 1)
    needed = 1_024 / (SINGLE_ENV_RATIO_TARGET * single_env)
    return (
        f"{case}: a step costs about {fixed * 1e6:,.0f} us + {per_episode * 1e9:,.0f} ns per "
        f"episode (fit over B >= 64); {SINGLE_ENV_RATIO_TARGET:.0f}x the single env at "
        f"B = 1,024 needs a step of {needed * 1e6:,.0f} us"
    )


if __name__ == "__main__":
    from bench import env_steps_per_second

    batched_figures(env_steps_per_second(20_000), {}, 3, quick=False)
