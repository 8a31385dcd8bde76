"""The whole baseline experiment on the single and on the batched engine, in the same run.

:func:`baseline_wall_times` runs the default experiment (the paper's grid x VKC, OAC and
MPC x 200 replicates = 18,000 episodes) once per engine, each in a fresh process, one
after the other, then both again without the MPC condition (what of each run is not the
MPC's). Run by hand with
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
import json, resource, sys, tempfile
from vpi_marl.experiments.baseline import run_experiment
from vpi_marl.experiments.config import ExperimentConfig, controller_conditions
preset, workers, episodes, engine = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
controllers = sys.argv[5].split(",")
with tempfile.TemporaryDirectory() as out:
    config = ExperimentConfig(
        preset=preset, episodes=episodes, conditions=controller_conditions(controllers)
    )
    summary = run_experiment(config, out, workers=workers, engine=engine)
usage = [resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
cpu = sum(u.ru_utime + u.ru_stime for u in usage)
print(json.dumps({"wall": summary.wall_time, "cpu": cpu, "ran": summary.ran,
                  "failed": summary.failed}))
"""


def experiment_run(
    engine: str, preset: str, workers: int, episodes: int, controllers: str = "vkc,oac,mpc"
) -> dict[str, Any]:
    """One whole experiment in a fresh process: wall time [s], CPU time [s] of the process
    and its workers (imports included), episodes run, failed."""
    command = [sys.executable, "-c", RUN, preset, str(workers), str(episodes), engine]
    result = subprocess.run([*command, controllers], capture_output=True, text=True, check=True)
    return dict(json.loads(result.stdout.strip().splitlines()[-1]))


def baseline_wall_times(
    preset: str = "paper", workers: int = 2, episodes: int = 200
) -> dict[str, Any]:
    """The experiment's wall and CPU time [s] on each engine, their ratio, the MPC's share.

    ``single`` and ``batched`` are the whole experiment's runs, ``*_without_mpc`` the runs
    of VKC and OAC alone, so ``mpc_share`` is the part of the batched run that is the MPC
    condition's: ``1 - batched_without_mpc / batched`` (wall times). CPU times depend
    less on what else the machine runs than wall times do.
    """
    runs = {
        name: experiment_run(engine, preset, workers, episodes, controllers)
        for name, engine, controllers in (
            ("single", "single", "vkc,oac,mpc"),
            ("batched", "batched", "vkc,oac,mpc"),
            ("batched_without_mpc", "batched", "vkc,oac"),
            ("single_without_mpc", "single", "vkc,oac"),
        )
    }
    times: dict[str, Any] = {"preset": preset, "workers": workers}
    times["episodes"] = runs["batched"]["ran"]
    for name, run in runs.items():
        times[f"{name}_s"], times[f"{name}_cpu_s"] = run["wall"], run["cpu"]
    times["ratio"] = runs["batched"]["wall"] / runs["single"]["wall"]
    times["cpu_ratio"] = runs["batched"]["cpu"] / runs["single"]["cpu"]
    times["target_ratio"] = TARGET_RATIO
    times["mpc_share"] = 1.0 - runs["batched_without_mpc"]["wall"] / runs["batched"]["wall"]
    times["failed"] = sum(run["failed"] for run in runs.values())
    return times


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
        f"workers: single engine {times['single_s']:.1f} s ({times['single_cpu_s']:.1f} s "
        f"CPU), batched {times['batched_s']:.1f} s ({times['batched_cpu_s']:.1f} s CPU): "
        f"{times['ratio']:.2f}x in wall time ({verdict} the target of {TARGET_RATIO}x), "
        f"{times['cpu_ratio']:.2f}x in CPU time"
    )
    print(
        f"without the MPC condition: single {times['single_without_mpc_s']:.1f} s "
        f"({times['single_without_mpc_cpu_s']:.1f} s CPU), batched "
        f"{times['batched_without_mpc_s']:.1f} s ({times['batched_without_mpc_cpu_s']:.1f} s "
        f"CPU); the MPC condition is {times['mpc_share']:.0%} of the batched run"
    )


if __name__ == "__main__":
    main()
