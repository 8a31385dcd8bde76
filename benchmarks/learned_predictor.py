"""The learned predictor plugin against the built-in predictors: cost per prediction and
the closed-loop MPC episode time.

Run with ``.venv/bin/python benchmarks/learned_predictor.py`` (the plugin
``plugins/vpi-marl-learned-predictor`` installed, as ``make dev`` does). Timings are
wall-clock medians; the figures are recorded in docs/learned-predictor.md.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
import warnings
from typing import Any

import numpy as np

import vpi_marl
from vpi_marl import registry
from vpi_marl.params import make_params
from vpi_marl.predictor_eval import scenarios
from vpi_marl.simulation import Simulation, build_layers

PREDICTORS = ("constant_velocity", "kalman", "learned_mlp")
#: [us] a 30-step learned prediction: at most a third of the median `paper` MPC control
#: step (73 us, docs/performance.md), which it feeds every step.
LEARNED_PREDICT_TARGET_US = 25.0


def tracks(preset: str, episodes: int) -> list[np.ndarray]:
    """Pedestrian tracks of MPC episodes over the grid (constant-velocity predictor)."""
    params = make_params(preset)
    out = []
    for scenario in scenarios(params, episodes, seed=1):
        sim = Simulation(params, build_layers(params, vehicle="mpc"))
        sim.reset(scenario)
        sim.run()
        out.append(sim.track.history[: sim.track.length].copy())
    return out


def predict_us(name: str, preset: str, replay: list[np.ndarray], horizon: int) -> list[float]:
    """Wall time [us] of every call, replaying each track with a growing history."""
    params = make_params(preset)
    predictor = registry.resolve("predictor", name).build(params)
    times = []
    for track in replay:
        predictor.reset()
        for k in range(len(track)):
            history = track[: k + 1]
            start = time.perf_counter()
            predictor.predict(history, horizon, params.dt)
            times.append((time.perf_counter() - start) * 1e6)
    return times


def mpc_episode_ms(name: str, preset: str, episodes: int) -> tuple[float, float]:
    """Mean wall time [ms] of a whole MPC episode over the grid (construction included),
    and of the predictor's calls in it."""
    params = make_params(preset)
    cases = scenarios(params, episodes, seed=2)
    spent = [0.0]
    start = time.perf_counter()
    for scenario in cases:
        layers = build_layers(params, vehicle="mpc", predictor=name)
        predict = layers.predictor.predict

        def timed(history: np.ndarray, horizon: int, dt: float, predict: Any = predict) -> Any:
            begin = time.perf_counter()
            out = predict(history, horizon, dt)
            spent[0] += time.perf_counter() - begin
            return out

        layers.predictor.predict = timed  # type: ignore[method-assign]
        sim = Simulation(params, layers)
        sim.reset(scenario)
        sim.run()
    return (time.perf_counter() - start) / episodes * 1e3, spent[0] / episodes * 1e3


def main() -> None:
    """Print the medians."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=30, help="episodes per measurement")
    args = parser.parse_args()
    missing = [name for name in PREDICTORS if name not in registry.names("predictor")]
    if missing:
        raise SystemExit(
            f"not registered: {missing}; pip install -e plugins/vpi-marl-learned-predictor"
        )
    print(
        f"vpi_marl {vpi_marl.__version__}, Python {platform.python_version()}, "
        f"numpy {np.__version__}"
    )
    print(f"{platform.machine()}, median of {args.repeats} runs, {args.episodes} episodes each\n")
    replay = tracks("paper", 10)
    for horizon in (30, 60):
        print(f"one prediction, {horizon} steps of 0.1 s, growing history (10 replayed tracks):")
        for name in PREDICTORS:
            runs = [
                statistics.median(predict_us(name, "paper", replay, horizon))
                for _ in range(args.repeats)
            ]
            median = statistics.median(runs)
            target = ""
            if name == "learned_mlp" and horizon == 30:
                target = f"; target {LEARNED_PREDICT_TARGET_US:.0f} us: "
                target += f"{LEARNED_PREDICT_TARGET_US / median:.2f}x"
            print(
                f"  {name:18s} {median:6.1f} us (runs {min(runs):.1f} to {max(runs):.1f}){target}"
            )
    for preset in ("paper", "reference"):
        print(
            f"\nwhole social force + MPC episode, {preset} (N = {make_params(preset).mpc_horizon}):"
        )
        for name in PREDICTORS:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # MPC fallback warnings
                pairs = [mpc_episode_ms(name, preset, args.episodes) for _ in range(args.repeats)]
            runs = [episode for episode, _ in pairs]
            predicting = statistics.median(spent for _, spent in pairs)
            print(
                f"  {name:18s} {statistics.median(runs):6.2f} ms "
                f"(runs {min(runs):.2f} to {max(runs):.2f}), of which predicting "
                f"{predicting:.2f} ms"
            )


if __name__ == "__main__":
    main()
