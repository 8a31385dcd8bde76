"""The whole baseline experiment on the single and on the batched engine, in the same run.

:func:`baseline_wall_times` runs the default experiment (the paper's grid x VKC, OAC and
MPC x 200 replicates = 18,000 episodes) once per engine, each in a fresh process, one
after the other, and once more on the batched engine without the MPC condition (what of
the batched run is not the MPC's). Run by hand with
``.venv/bin/python benchmarks/baseline_engines.py``; the figures are recorded in
docs/performance.md ("The experiment on the batched engine").
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from typing import Any

#: The issue's target: the batched run at most this fraction of the single engine's time.
TARGET_RATIO = 0.6

RUN = """
import json, sys, tempfile
from vpi_marl.experiments.baseline import run_experiment
from vpi_marl.experiments.config import ExperimentConfig, controller_conditions
preset, workers, episodes, engine = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
controllers = sys.argv[5].split(",")
with tempfile.TemporaryDirectory() as out:
    config = ExperimentConfig(
        preset=preset, episodes=episodes, conditions=controller_conditions(controllers)
    )
    summary = run_experiment(config, out, workers=workers, engine=engine)
print(json.dumps({"wall": summary.wall_time, "ran": summary.ran, "failed": summary.failed}))
"""


def experiment_run(
    engine: str, preset: str, workers: int, episodes: int, controllers: str = "vkc,oac,mpc"
) -> dict[str, Any]:
    """One whole experiment in a fresh process: wall time [s], episodes run, failed."""
    command = [sys.executable, "-c", RUN, preset, str(workers), str(episodes), engine]
    result = subprocess.run([*command, controllers], capture_output=True, text=True, check=True)
    return dict(json.loads(result.stdout.strip().splitlines()[-1]))


def baseline_wall_times(
    preset: str = "paper", workers: int = 2, episodes: int = 200
) -> dict[str, Any]:
    """The experiment's wall time [s] on each engine, their ratio and the MPC's share.

    ``single`` and ``batched`` are the whole experiment's runs; ``batched_without_mpc``
    the batched run of VKC and OAC alone, so ``mpc_share`` is the part of the batched
    run that is the MPC's condition: ``1 - batched_without_mpc / batched``.
    """
    single = experiment_run("single", preset, workers, episodes)
    batched = experiment_run("batched", preset, workers, episodes)
    without_mpc = experiment_run("batched", preset, workers, episodes, "vkc,oac")
    return {
        "preset": preset,
        "workers": workers,
        "episodes": batched["ran"],
        "single_s": single["wall"],
        "batched_s": batched["wall"],
        "ratio": batched["wall"] / single["wall"],
        "target_ratio": TARGET_RATIO,
        "batched_without_mpc_s": without_mpc["wall"],
        "mpc_share": 1.0 - without_mpc["wall"] / batched["wall"],
        "failed": single["failed"] + batched["failed"] + without_mpc["failed"],
    }


def main() -> None:
    """Print the comparison."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=200, help="replicates per cell")
    args = parser.parse_args()
    times = baseline_wall_times(args.preset, args.workers, args.episodes)
    verdict = "within" if times["ratio"] <= TARGET_RATIO else "OVER"
    print(
        f"baseline, {times['preset']}, {times['episodes']:,} episodes, {times['workers']} "
        f"workers: single engine {times['single_s']:.1f} s, batched {times['batched_s']:.1f} s "
        f"({times['ratio']:.2f}x, {verdict} the target of {TARGET_RATIO}x); batched without "
        f"the MPC condition {times['batched_without_mpc_s']:.1f} s (the MPC: "
        f"{times['mpc_share']:.0%} of the batched run)"
    )


if __name__ == "__main__":
    main()
