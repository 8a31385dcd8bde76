"""Speed benchmarks: medians over repeated runs, with the targets as ratios.

Run with ``make bench``. Timings are wall-clock medians; the figures and the machine they
were measured on are recorded in docs/performance.md. Next to them, the env step's cost
in instructions (``valgrind --tool=callgrind`` on benchmarks/env_instructions.py), which
does not depend on the machine's load, against its anchor measured in the same run: the
same count for vpi_marl 0.1.0 (its package extracted from git), which the step may
exceed by at most 5 % (skipped, with a note, where valgrind or the history is missing).
Then the anchors the batched engine's figures are ratios to, in the same run (section
"Batched engine anchors"): VMAS ``simple_spread`` env-steps/s at each batch size, today's
TorchRL collector with 6 envs in ``SerialEnv``, and one env's peak RSS (skipped, with a
note, where vmas or torchrl is missing: ``make bench`` installs both, the ``bench`` extra).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import importlib.util
import io
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from baseline_engines import TARGET_RATIO as ENGINE_RATIO_TARGET
from baseline_engines import experiment_run
from batched_engine import batched_figures
from crowd_engine import crowd_figures
from peak_rss import VM_HWM_SOURCE, peak_rss_mib
from reference_mpc import solve_reference_qp
from torch_threads import TORCH_THREADS
from vmas_anchor import BATCH_SIZES, SCENARIO, vmas_missing, vmas_steps_per_second

import vpi_marl
from vpi_marl import crossing_v0, ncap, run_episode
from vpi_marl.obstruction import ObstructionTest
from vpi_marl.params import make_params
from vpi_marl.percepts import VehiclePercept
from vpi_marl.predictor_eval import scenarios
from vpi_marl.scenario import QUALITATIVE_SCENARIO
from vpi_marl.simulation import Simulation, build_layers

BASELINE_TARGET_S = {"paper": 60.0, "reference": 120.0}  # [s], 18,000 episodes, 2 workers
ENV_STEPS_TARGET = 50_000.0  # [steps/s], parallel env with both roles learned
OAC_EPISODE_TARGET_MS = 2.0  # [ms], a whole 100-step social force + OAC episode
MPC_STEP_TARGET_US = {"paper": 120.0, "reference": 300.0}  # [us], median control step
MPC_EPISODE_TARGET_MS = 15.0  # [ms], a whole 100-step MPC episode, paper preset
NCAP_GRID_BUDGET_S = 60.0  # [s], vpi-marl ncap's whole v4.5.1 grid for OAC on 2 cores
#: The anchor of the instruction count: the last commit of vpi_marl 0.1.0. Its package is
#: extracted with ``git archive`` and counted in the same run; the step may cost at most
#: ENV_STEP_INSTRUCTIONS_LIMIT times as much.
ANCHOR_COMMIT = "08e447a"
ENV_STEP_INSTRUCTIONS_LIMIT = 1.05
#: Env steps counted; the count of 0 steps (imports, construction, reset) is subtracted.
#: With 3,000, the start-up's own variation showed in the per-step figure: runs of the
#: same code differed by a few per cent.
INSTRUCTION_STEPS = 20_000
#: The counting runs' environment: fixed string hashing and no installed plugins (and,
#: with ``setarch -R``, fixed addresses), so that runs of the same code agree.
INSTRUCTION_ENV = {"PYTHONHASHSEED": "0", "VPI_MARL_DISABLE_PLUGIN_AUTOLOAD": "1"}
ENV_INSTRUCTIONS = Path(__file__).with_name("env_instructions.py")
REPOSITORY = Path(__file__).resolve().parent.parent


def median_of(repeats: int, run: Callable[[], float]) -> tuple[float, list[float]]:
    """Run ``run`` ``repeats`` times (after one warm-up); its values and their median."""
    run()
    values = [run() for _ in range(repeats)]
    return statistics.median(values), values


def env_steps_per_second(steps: int, **env_kwargs) -> float:
    """Parallel env steps per second (default: both roles learned), actions drawn beforehand."""
    env = crossing_v0.parallel_env(**{"preset": "paper", **env_kwargs})
    for agent in env.possible_agents:
        env.action_space(agent).seed(0)
    actions = [{a: env.action_space(a).sample() for a in env.possible_agents} for _ in range(steps)]
    env.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        env.step(action)
        if not env.agents:
            env.reset()
    return steps / (time.perf_counter() - start)


def render_ms(frames: int) -> float:
    """Mean wall time [ms] of ``render()`` (rgb_array, captioned), one call after each step."""
    env = crossing_v0.parallel_env(preset="paper", render_mode="rgb_array", vehicle="oac")
    action = {"pedestrian": np.array([0.0, 1.4], dtype=np.float32)}
    env.reset(seed=0)
    spent = 0.0
    for _ in range(frames):
        env.step(action)
        start = time.perf_counter()
        env.render()
        spent += time.perf_counter() - start
        if not env.agents:
            env.reset()
    return spent / frames * 1e3


def oac_episode_ms(episodes: int, preset: str) -> float:
    """Mean wall time [ms] of one whole run_episode call (construction included)."""
    start = time.perf_counter()
    for seed in range(episodes):
        run_episode(preset, vehicle="oac", seed=seed, options=QUALITATIVE_SCENARIO)
    return (time.perf_counter() - start) / episodes * 1e3


def mpc_steps(preset: str, episodes: int) -> tuple[list[float], list[tuple[Any, ...]]]:
    """Wall time [us] of every MPC control step (prediction, vector update, solve) over
    ``episodes`` grid episodes, and the state each step saw."""
    params = make_params(preset)
    obstruction = ObstructionTest(params)
    times: list[float] = []
    states: list[tuple[Any, ...]] = []
    for scenario in scenarios(params, episodes, seed=0):
        layers = build_layers(params, vehicle="mpc")
        controller, command = layers.vehicle, layers.vehicle.command

        def timed(percept: VehiclePercept, command: Any = command) -> float:
            start = time.perf_counter()
            u = command(percept)
            times.append((time.perf_counter() - start) * 1e6)
            targets = obstructs = None
            if percept.front < percept.pedestrian.x:
                predicted = percept.pedestrian.predicted()[: params.mpc_horizon]
                targets, obstructs = obstruction.targets(predicted), obstruction.mask(predicted)
            states.append(
                (percept.s, percept.v, percept.u, percept.desired_speed, targets, obstructs)
            )
            return float(u)

        controller.command = timed  # before the simulation binds it
        sim = Simulation(params, layers)
        sim.reset(scenario)
        sim.run()
    return times, states


def reference_step_us(preset: str, states: list[tuple[Any, ...]], samples: int) -> list[float]:
    """Wall time [us] of the same QPs built and solved the reference code's way."""
    params = make_params(preset)
    chosen = np.random.default_rng(0).choice(len(states), size=samples, replace=False)
    times = []
    for index in chosen:
        start = time.perf_counter()
        solve_reference_qp(params, *states[index], solver="SCS")
        times.append((time.perf_counter() - start) * 1e6)
    return times


def mpc_episode_ms(episodes: int) -> float:
    """Mean wall time [ms] of one whole 100-step MPC run_episode call, paper preset."""
    start = time.perf_counter()
    for seed in range(episodes):
        run_episode("paper", vehicle="mpc", seed=seed, options=QUALITATIVE_SCENARIO)
    return (time.perf_counter() - start) / episodes * 1e3


def ncap_grid_s(vehicle: str) -> tuple[float, int]:
    """Wall time [s] of the Euro NCAP v4.5.1 grid for ``vehicle``, and its test points."""
    start = time.perf_counter()
    points = ncap.run_tests(ncap.tests_of("v4.5.1"), "v4.5.1", layers={"vehicle": vehicle})
    return time.perf_counter() - start, len(points)


def callgrind_instructions(steps: int, package_root: Path) -> int:
    """Instructions callgrind counts for benchmarks/env_instructions.py with ``steps`` steps.

    ``package_root`` is the directory holding the ``vpi_marl`` package to count.
    """
    with tempfile.TemporaryDirectory() as directory:
        out = Path(directory) / "callgrind.out"
        command = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}"]
        command += [sys.executable, str(ENV_INSTRUCTIONS), str(steps)]
        if shutil.which("setarch") is not None:
            # Without address-space randomisation: where objects land changes how many
            # instructions the hashing of the same objects takes.
            command = ["setarch", platform.machine(), "-R", *command]
        env = {**os.environ, **INSTRUCTION_ENV, "PYTHONPATH": str(package_root)}
        subprocess.run(command, capture_output=True, check=True, env=env)
        summary = re.search(r"^summary: (\d+)", out.read_text(), flags=re.MULTILINE)
    if summary is None:
        raise RuntimeError(f"no summary line in callgrind's output for {steps} steps")
    return int(summary.group(1))


def env_step_instructions(package_root: Path, steps: int = INSTRUCTION_STEPS) -> float:
    """The env step's cost in instructions (``steps`` steps minus 0, over ``steps``)."""
    counts = [callgrind_instructions(n, package_root) for n in (steps, 0)]
    return (counts[0] - counts[1]) / steps


@contextlib.contextmanager
def anchor_package(commit: str = ANCHOR_COMMIT) -> Iterator[Path | None]:
    """A directory holding the ``vpi_marl`` package of ``commit``; None without git history."""
    with tempfile.TemporaryDirectory() as directory:
        archive = subprocess.run(
            ["git", "-C", str(REPOSITORY), "archive", commit, "vpi_marl"],
            capture_output=True,
            check=False,
        )
        if archive.returncode != 0:
            yield None
            return
        with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
            tar.extractall(directory, filter="data")
        yield Path(directory)


#: Wall-clock figures of one version, in a process of their own (the APIs 0.1.0 has too):
#: env steps/s with both roles learned, and one run_episode with OAC [ms].
VERSION_TIMING = """
import json, sys, time
from vpi_marl import crossing_v0, run_episode
steps, episodes = int(sys.argv[1]), int(sys.argv[2])
env = crossing_v0.parallel_env(preset="paper")
for agent in env.possible_agents:
    env.action_space(agent).seed(0)
actions = [{a: env.action_space(a).sample() for a in env.possible_agents} for _ in range(steps)]
env.reset(seed=0)
start = time.perf_counter()
for action in actions:
    env.step(action)
    if not env.agents:
        env.reset()
env_rate = steps / (time.perf_counter() - start)
options = {"d_front": 16.5, "vehicle_speed": 10.0, "gap_threshold": 4.27, "ped_desired_speed": 1.59}
start = time.perf_counter()
for seed in range(episodes):
    run_episode("paper", vehicle="oac", seed=seed, options=options)
oac_ms = (time.perf_counter() - start) / episodes * 1e3
print(json.dumps({"env": env_rate, "oac": oac_ms}))
"""


def version_timing(package_root: Path, steps: int, episodes: int) -> dict[str, float]:
    """:data:`VERSION_TIMING` for the ``vpi_marl`` package in ``package_root``."""
    env = {**os.environ, "PYTHONPATH": str(package_root), "VPI_MARL_DISABLE_PLUGIN_AUTOLOAD": "1"}
    command = [sys.executable, "-c", VERSION_TIMING, str(steps), str(episodes)]
    result = subprocess.run(command, capture_output=True, text=True, check=True, env=env)
    return dict(json.loads(result.stdout.strip().splitlines()[-1]))


def against_anchor_lines(repeats: int, steps: int, episodes: int) -> list[str]:
    """This version's env and OAC episode timings against 0.1.0's, in the same run.

    The two versions run alternately, ``repeats`` times each, so that both see the same
    machine; the medians and their ratio are printed.
    """
    with anchor_package() as anchor_root:
        if anchor_root is None:
            return [f"against 0.1.0: skipped, commit {ANCHOR_COMMIT} is not in the history"]
        runs: dict[str, list[dict[str, float]]] = {"ours": [], "0.1.0": []}
        for _ in range(repeats):
            runs["ours"].append(version_timing(REPOSITORY, steps, episodes))
            runs["0.1.0"].append(version_timing(anchor_root, steps, episodes))
    medians = {
        version: {key: statistics.median(run[key] for run in timings) for key in ("env", "oac")}
        for version, timings in runs.items()
    }
    ours, anchor = medians["ours"], medians["0.1.0"]
    return [
        f"against 0.1.0 ({ANCHOR_COMMIT}) in this run, alternating, median of {repeats}: "
        f"parallel env {ours['env']:,.0f} steps/s vs {anchor['env']:,.0f}: "
        f"{ours['env'] / anchor['env']:.2f}x",
        f"against 0.1.0 in this run: run_episode with OAC {ours['oac']:.3f} ms vs "
        f"{anchor['oac']:.3f} ms per episode: {anchor['oac'] / ours['oac']:.2f}x as fast",
    ]


def instructions_line() -> str:
    """The env step's instruction count against its anchor (0.1.0, this run), in one line."""
    if shutil.which("valgrind") is None:
        return (
            "env step in instructions: skipped, valgrind is not installed (apt-get install "
            "valgrind); docs/performance.md has the figures"
        )
    with anchor_package() as anchor_root:
        if anchor_root is None:
            return (
                f"env step in instructions: skipped, commit {ANCHOR_COMMIT} (0.1.0, the "
                "anchor) is not in this checkout's history"
            )
        anchor = env_step_instructions(anchor_root)
    ours = env_step_instructions(REPOSITORY)
    ratio = ours / anchor
    verdict = "within" if ratio <= ENV_STEP_INSTRUCTIONS_LIMIT else "OVER"
    return (
        f"env step in instructions (callgrind, {INSTRUCTION_STEPS:,} steps minus 0): "
        f"{ours:,.0f}; 0.1.0 ({ANCHOR_COMMIT}) in this run: {anchor:,.0f}; ratio "
        f"{ratio:.3f} ({ratio - 1:+.1%}), {verdict} the limit of "
        f"{ENV_STEP_INSTRUCTIONS_LIMIT:.2f}x"
    )


#: The baseline in a child; its peak RSS is the larger of its own VmHWM and its workers'
#: ``ru_maxrss`` (its own ``ru_maxrss`` would carry this process's peak across exec).
BASELINE_RUN = (
    VM_HWM_SOURCE
    + """
import json, resource, sys, tempfile
from vpi_marl.experiments.baseline import ExperimentConfig, run_experiment
preset, workers, episodes = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
with tempfile.TemporaryDirectory() as out:
    config = ExperimentConfig(preset=preset, episodes=episodes)
    summary = run_experiment(config, out, workers=workers)
peak = max(vm_hwm_kib(), resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
print(json.dumps({"wall": summary.wall_time, "ran": summary.ran, "failed": summary.failed,
                  "peak_mib": peak / 1024}))
"""
)


def baseline_run(preset: str, workers: int, episodes: int) -> dict[str, Any]:
    """One whole baseline run in a fresh process: wall time [s], episodes, peak RSS [MiB]."""
    command = [sys.executable, "-c", BASELINE_RUN, preset, str(workers), str(episodes)]
    result = subprocess.run(command, capture_output=True, text=True, check=True)
    return dict(json.loads(result.stdout.strip().splitlines()[-1]))


#: Timed batched steps per VMAS run (each run at every batch size of BATCH_SIZES).
VMAS_STEPS = 200
#: Today's training collector, the native TorchRL env's anchor: 6 envs in one SerialEnv.
SERIAL_COLLECTOR_ENVS = 6
#: The memory figure's budget at B = 4,096 [MiB], and its floor: a fresh process that
#: steps one parallel env (both roles learned) through episodes and resets.
MEMORY_BUDGET_MIB = 300.0
SINGLE_ENV_MEMORY = """
from vpi_marl import crossing_v0
env = crossing_v0.parallel_env(preset="paper")
env.reset(seed=0)
for agent in env.possible_agents:
    env.action_space(agent).seed(0)
for _ in range(1_000):
    env.step({a: env.action_space(a).sample() for a in env.agents})
    if not env.agents:
        env.reset()
"""


@dataclass(frozen=True)
class Anchors:
    """The medians the batched engine's figures are ratios to, measured in this run."""

    vmas: dict[int, float]  # VMAS env-steps/s per num_envs; empty without vmas
    serial_collector: float | None  # today's collector [frames/s]; None without torchrl
    single_env_mib: float  # peak RSS of one env's process [MiB]


def batched_anchors(repeats: int, quick: bool) -> Anchors:
    """Measure the batched engine's anchors, printing them (the section of that name)."""
    print("\nBatched engine anchors (the batched engine's figures are ratios to these)")
    vmas: dict[int, float] = {}
    note = vmas_missing()
    if note is not None:
        print(f"VMAS {SCENARIO}: skipped, {note}")
    else:
        steps = VMAS_STEPS // 4 if quick else VMAS_STEPS
        version = importlib.metadata.version("vmas")
        for num_envs in BATCH_SIZES:
            median, values = median_of(repeats, lambda n=num_envs: vmas_steps_per_second(n, steps))
            vmas[num_envs] = median
            print(
                f"VMAS {SCENARIO} ({version}, CPU, torch threads {TORCH_THREADS}), num_envs "
                f"{num_envs:,}: {median:,.0f} env-steps/s (min {min(values):,.0f}, max "
                f"{max(values):,.0f}; {steps} steps a run)"
            )
    collector = None
    if importlib.util.find_spec("torchrl") is None:
        print("TorchRL collector: skipped, torchrl not installed (the rl or bench extra)")
    else:
        from torchrl_throughput import serial_collector_frames_per_second

        frames = 100 * SERIAL_COLLECTOR_ENVS if quick else 1_000 * SERIAL_COLLECTOR_ENVS
        collector = serial_collector_frames_per_second(SERIAL_COLLECTOR_ENVS, frames, repeats)
        print(
            f"TorchRL collector today, {SERIAL_COLLECTOR_ENVS} envs in SerialEnv with the "
            f"training script's untrained actor: {collector:,.0f} frames/s (median of "
            f"{repeats} batches of {frames:,} frames)"
        )
    single = peak_rss_mib(SINGLE_ENV_MEMORY)
    print(
        f"peak RSS of a process stepping one env 1,000 times: {single:.0f} MiB; the budget "
        f"at B = 4,096: {MEMORY_BUDGET_MIB:.0f} MiB"
    )
    return Anchors(vmas, collector, single)


def main() -> None:
    """Print every benchmark's median and its ratio to the target."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--quick", action="store_true", help="fewer steps, for a smoke run")
    parser.add_argument(
        "--skip-baseline", action="store_true", help="leave out the 18,000-episode runs"
    )
    parser.add_argument(
        "--skip-instructions",
        action="store_true",
        help="leave out the instruction count (four runs under valgrind, this version "
        "and 0.1.0, about four minutes; "
        "--quick leaves it out too)",
    )
    args = parser.parse_args()
    steps = 5_000 if args.quick else 50_000
    episodes = 50 if args.quick else 500
    frames = 300 if args.quick else 2_000
    mpc_episodes = 10 if args.quick else 60
    reference_samples = 5 if args.quick else 40

    versions = f"Python {platform.python_version()}, numpy {np.__version__}"
    print(f"vpi_marl {vpi_marl.__version__}, {versions}")
    print(f"{platform.machine()} {platform.processor() or ''}, median of {args.repeats} runs\n")

    median, values = median_of(args.repeats, lambda: env_steps_per_second(steps))
    single_env = median
    print(
        f"parallel env, both roles learned: {median:,.0f} steps/s "
        f"(min {min(values):,.0f}, max {max(values):,.0f}); "
        f"target {ENV_STEPS_TARGET:,.0f}: {median / ENV_STEPS_TARGET:.2f}x"
    )
    for line in against_anchor_lines(args.repeats, steps // 2, episodes // 2):
        print(line)
    if args.quick or args.skip_instructions:
        print("env step in instructions: left out (--quick or --skip-instructions)")
    else:
        print(instructions_line())
    median, values = median_of(args.repeats, lambda: render_ms(frames))
    print(
        f"render(), rgb_array with the caption: {median:.3f} ms per frame = "
        f"{1e3 / median:,.0f} frames/s (min {min(values):.3f}, max {max(values):.3f})"
    )
    for preset in ("paper", "reference"):
        median, values = median_of(args.repeats, lambda p=preset: oac_episode_ms(episodes, p))
        print(
            f"run_episode, social force + OAC, {preset}: {median:.3f} ms per 100-step episode "
            f"= {100 / median * 1e3:,.0f} steps/s (min {min(values):.3f}, max "
            f"{max(values):.3f}); target {OAC_EPISODE_TARGET_MS} ms: "
            f"{OAC_EPISODE_TARGET_MS / median:.2f}x"
        )
    for preset in ("paper", "reference"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # fallback warnings
            ours, states = mpc_steps(preset, mpc_episodes)
        ours_median = statistics.median(ours)
        reference = statistics.median(reference_step_us(preset, states, reference_samples))
        target = MPC_STEP_TARGET_US[preset]
        print(
            f"MPC control step, {preset} (N = {make_params(preset).mpc_horizon}): "
            f"{ours_median:.0f} us median over {len(ours)} steps (p90 "
            f"{np.percentile(ours, 90):.0f} us); target {target:.0f} us: "
            f"{target / ours_median:.2f}x; the reference way (CVXPY + SCS, rebuilt each "
            f"step): {reference / 1e3:.1f} ms median of {reference_samples}, "
            f"{reference / ours_median:,.0f}x slower"
        )
    median, values = median_of(args.repeats, lambda: mpc_episode_ms(mpc_episodes))
    print(
        f"run_episode, social force + MPC, paper: {median:.2f} ms per 100-step episode (min "
        f"{min(values):.2f}, max {max(values):.2f}); target {MPC_EPISODE_TARGET_MS} ms: "
        f"{MPC_EPISODE_TARGET_MS / median:.2f}x"
    )

    for vehicle in ("oac", "mpc"):
        points = ncap_grid_s(vehicle)[1]
        median, values = median_of(args.repeats, lambda v=vehicle: ncap_grid_s(v)[0])
        print(
            f"vpi-marl ncap's grid, {vehicle.upper()}, v4.5.1 ({points} test points): "
            f"{median:.2f} s (min {min(values):.2f}, max {max(values):.2f}); budget "
            f"{NCAP_GRID_BUDGET_S:.0f} s: {NCAP_GRID_BUDGET_S / median:.0f}x"
        )

    anchors = batched_anchors(args.repeats, args.quick)
    batched_figures(single_env, anchors.vmas, args.repeats, args.quick)
    crowd_figures(args.repeats, args.quick)

    if args.skip_baseline:
        return
    episodes_per_condition = 20 if args.quick else 200
    runs = {
        (preset, workers): baseline_run(preset, workers, episodes_per_condition)
        for preset, workers in (("paper", 1), ("paper", 2), ("reference", 2))
    }
    for (preset, workers), run in runs.items():
        line = (
            f"baseline, {preset}, {run['ran']:,} episodes, {workers} worker(s): "
            f"{run['wall']:.1f} s, {run['ran'] / run['wall']:,.0f} episodes/s, peak RSS "
            f"{run['peak_mib']:.0f} MiB per process, {run['failed']} failed"
        )
        if workers == 2 and not args.quick:
            target = BASELINE_TARGET_S[preset]
            line += f"; target {target:.0f} s: {target / run['wall']:.2f}x"
        print(line)
    speedup = runs[("paper", 1)]["wall"] / runs[("paper", 2)]["wall"]
    print(f"baseline speedup from 1 to 2 workers (paper): {speedup:.2f}x")
    engines = {
        engine: experiment_run(engine, "paper", 2, episodes_per_condition)
        for engine in ("single", "batched")
    }
    ratio = engines["batched"]["wall"] / engines["single"]["wall"]
    cpu_ratio = engines["batched"]["cpu"] / engines["single"]["cpu"]
    print(
        f"baseline, paper, {engines['batched']['ran']:,} episodes, 2 workers, batched engine "
        f"{engines['batched']['wall']:.1f} s / single engine {engines['single']['wall']:.1f} s"
        f" = {ratio:.2f}x (CPU {cpu_ratio:.2f}x); target {ENGINE_RATIO_TARGET}x: "
        f"{'met' if ratio <= ENGINE_RATIO_TARGET else 'NOT met'}"
    )


if __name__ == "__main__":
    main()
