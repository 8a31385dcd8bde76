"""The crowd engine's figures: a crowd step against the one-on-one step at the same B.

The anchor is the batched engine's step with the default layers (the social force
pedestrian, OAC), measured in the same run; the crowd steps with OAC on every vehicle
and IDM behind a leader. Both are timed from the same state of their episodes (after
:data:`WARM_UP_STEPS`), everyone running, no resets. The curve is the step's cost for
1 to 50 pedestrians with the 4 vehicles, and its cost per added pedestrian; then the
ratio at each B of :data:`RATIO_BATCH_SIZES` (20 pedestrians); then the step of 20
pedestrians with each vehicle's Kalman filter per pedestrian
(``predictor="kalman"``) against the constant-velocity one. Called by bench.py; on its
own: ``python benchmarks/crowd_engine.py [--quick]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from vpi_marl.batched.engine import BatchedSimulation
from vpi_marl.crowd.engine import CrowdSimulation
from vpi_marl.crowd.scenario import SLOT_ROWS, SLOT_SPACING, CrowdCrossing, CrowdSettings
from vpi_marl.params import Params, make_params
from vpi_marl.simulation import build_layers

#: The issue's figure: 20 pedestrians and 4 vehicles at most 10x the one-on-one step.
CROWD_RATIO_TARGET = 10.0
NUM_ENVS = 1_024
WARM_UP_STEPS = 5
CURVE = (1, 2, 5, 10, 20, 30, 40, 50)
#: The batch sizes of the ratio's curve over B (20 pedestrians, 4 vehicles).
RATIO_BATCH_SIZES = (1, 16, 64, 256, 1_024, 4_096)
#: Two lanes, two-way, two vehicles in each.
VEHICLES_PER_LANE = 2


def _params() -> Params:
    return make_params("paper", time_limit=20.0)


def one_on_one_step_ms(num_envs: int, steps: int) -> float:
    """ms per step of the batched engine, default layers, paper preset."""
    params = _params()
    layers = build_layers(params)
    sim = BatchedSimulation(params, layers, num_envs)
    rngs = [np.random.default_rng(n) for n in range(num_envs)]
    sim.reset(np.arange(num_envs), [layers.scenario.sample(r, {}) for r in rngs], rngs)
    return _timed(sim.step, steps)


def crowd_settings(n_ped: int) -> CrowdSettings:
    """``n_ped`` pedestrians, half from each kerb, on a crosswalk wide enough for them."""
    near = (n_ped + 1) // 2
    columns = -(-near // SLOT_ROWS)
    return CrowdSettings(
        pedestrians_near=near,
        pedestrians_far=n_ped - near,
        vehicles_per_lane=VEHICLES_PER_LANE,
        crosswalk_width=max(4.0, columns * SLOT_SPACING + 0.01),
    )


def crowd_step_ms(
    n_ped: int, num_envs: int, steps: int, predictor: str = "constant_velocity"
) -> float:
    """ms per step of the crowd engine with ``n_ped`` pedestrians and 4 vehicles."""
    params = _params()
    sampler = CrowdCrossing(params, crowd_settings(n_ped))
    sim = CrowdSimulation(
        params, sampler.road, sampler.veh_lane, sampler.n_ped, num_envs, predictor=predictor
    )
    scenarios = [sampler.sample(np.random.default_rng(n), {}) for n in range(num_envs)]
    sim.reset(np.arange(num_envs), scenarios)
    return _timed(sim.step, steps)


def _timed(step: object, steps: int) -> float:
    for _ in range(WARM_UP_STEPS):
        step()  # type: ignore[operator]
    start = time.perf_counter()
    for _ in range(steps):
        step()  # type: ignore[operator]
    return (time.perf_counter() - start) / steps * 1e3


def crowd_figures(repeats: int, quick: bool) -> None:
    """Print the crowd step against the one-on-one step, then the curve over n_ped."""
    steps = 10 if quick else 40
    anchor = statistics.median(one_on_one_step_ms(NUM_ENVS, steps) for _ in range(repeats))
    print(
        f"\nCrowd engine, B = {NUM_ENVS:,}, paper preset, OAC and IDM, two-way two lanes "
        f"x {VEHICLES_PER_LANE} vehicles; one-on-one step (batched engine, social force + "
        f"OAC): {anchor:.2f} ms"
    )
    costs = {}
    for n_ped in CURVE if not quick else (1, 10, 20):
        values = [crowd_step_ms(n_ped, NUM_ENVS, steps) for _ in range(repeats)]
        costs[n_ped] = statistics.median(values)
        line = (
            f"crowd step, {n_ped} pedestrians, 4 vehicles: {costs[n_ped]:.2f} ms (min "
            f"{min(values):.2f}, max {max(values):.2f}); {costs[n_ped] / anchor:.1f}x the "
            "one-on-one step"
        )
        if n_ped == 20:
            line += f" (target at most {CROWD_RATIO_TARGET:.0f}x)"
        print(line)
    counts = np.array(list(costs))
    slope, intercept = np.polyfit(counts, np.array(list(costs.values())), 1)
    print(
        f"crowd step, linear fit over {counts.min()}-{counts.max()} pedestrians: "
        f"{intercept:.2f} ms + {slope:.2f} ms per pedestrian"
    )
    for num_envs in RATIO_BATCH_SIZES if not quick else (64, NUM_ENVS):
        one = statistics.median(one_on_one_step_ms(num_envs, steps) for _ in range(repeats))
        crowd = statistics.median(crowd_step_ms(20, num_envs, steps) for _ in range(repeats))
        print(
            f"B = {num_envs:,}: crowd step, 20 pedestrians, 4 vehicles, {crowd:.2f} ms; "
            f"one-on-one step {one:.3f} ms; {crowd / one:.1f}x (target at most "
            f"{CROWD_RATIO_TARGET:.0f}x)"
        )
    values = [crowd_step_ms(20, NUM_ENVS, steps, "kalman") for _ in range(repeats)]
    kalman = statistics.median(values)
    print(
        f"crowd step, 20 pedestrians, 4 vehicles, predictor kalman: {kalman:.2f} ms (min "
        f"{min(values):.2f}, max {max(values):.2f}); {kalman / costs[20]:.1f}x the "
        "constant-velocity step"
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    crowd_figures(args.repeats, args.quick)
