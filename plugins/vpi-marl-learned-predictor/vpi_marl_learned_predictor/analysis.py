"""Where the learned predictor wins and loses: ``python -m vpi_marl_learned_predictor.analysis``.

Two tables on the scenarios of ``vpi-marl predictors`` (same preset, episodes, seed):

* open loop: ADE/FDE over the MPC horizon split by the pedestrian's phase (approach,
  wait, cross, finish) when the prediction is made, on the same tracks (MPC with the
  constant-velocity predictor);
* closed loop with the MPC: who went first (``yielded``), collisions, and the mean
  time at which the vehicle first brakes harder than 1 m/s^2.
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from vpi_marl import registry
from vpi_marl.params import PRESETS, Params, make_params
from vpi_marl.phases import Phase
from vpi_marl.predictor_eval import TRACK_PREDICTOR, displacement_errors, scenarios
from vpi_marl.scenario import Scenario
from vpi_marl.simulation import Simulation, build_layers

PREDICTORS = ("constant_velocity", "kalman", "learned_mlp")
#: The phases the tables split by, in order (their labels, as in trajectories).
PHASES = tuple(phase.label for phase in Phase)
#: "Brakes" means u below this [m/s^2].
BRAKING = -1.0


def _run(params: Params, scenario: Scenario, predictor: str) -> Simulation:
    sim = Simulation(params, build_layers(params, vehicle="mpc", predictor=predictor), record=True)
    sim.reset(scenario)
    sim.run()
    return sim


def by_phase(params: Params, cases: list[Scenario]) -> dict[str, dict[str, tuple[float, float]]]:
    """``{predictor: {phase: (ADE, FDE)}}`` [m] over the MPC horizon."""
    runs = [_run(params, scenario, TRACK_PREDICTOR) for scenario in cases]
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for name in PREDICTORS:
        predictor = registry.resolve("predictor", name).build(params)
        errors: dict[str, list[np.ndarray]] = {phase: [] for phase in PHASES}
        for sim in runs:
            track = sim.track.history[: sim.track.length]
            distances = displacement_errors(params, name, predictor, track)
            for k, row in enumerate(distances):
                errors[sim.trajectory[k]["ped_state"]].append(row)
        out[name] = {
            phase: (float(np.mean(rows)), float(np.mean(np.array(rows)[:, -1])))
            for phase, rows in errors.items()
            if rows
        }
    return out


def closed_loop(params: Params, cases: list[Scenario]) -> dict[str, dict[str, float]]:
    """``{predictor: {outcome: share, "first_brake_s": mean time of first braking}}``."""
    out = {}
    for name in PREDICTORS:
        outcomes: Counter[str] = Counter()
        brakes = []
        for scenario in cases:
            sim = _run(params, scenario, name)
            outcomes[sim.metrics()["yielded"]] += 1
            times = [row["t"] for row in sim.trajectory if row["u"] < BRAKING]
            if times:
                brakes.append(times[0])
        row = {key: outcomes[key] / len(cases) for key in ("pedestrian", "vehicle", "none")}
        row["collision"] = outcomes["collision"] / len(cases)
        row["braked"] = len(brakes) / len(cases)
        row["first_brake_s"] = float(np.mean(brakes)) if brakes else float("nan")
        out[name] = row
    return out


def main(argv: list[str] | None = None) -> int:
    """Print both tables."""
    parser = argparse.ArgumentParser(
        prog="python -m vpi_marl_learned_predictor.analysis", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--preset", default="paper", choices=list(PRESETS))
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    params = make_params(args.preset)
    cases = scenarios(params, args.episodes, args.seed)
    print(f"preset {args.preset!r}, {args.episodes} episodes, seed {args.seed}")
    print(f"\nopen loop, ADE / FDE [m] over {params.mpc_horizon} steps, by phase:")
    table = by_phase(params, cases)
    print(f"  {'predictor':18s}" + "".join(f"{phase:>16s}" for phase in PHASES))
    for name, phases in table.items():
        cells = "".join(
            f"{f'{phases[p][0]:.3f} / {phases[p][1]:.3f}':>16s}" if p in phases else f"{'-':>16s}"
            for p in PHASES
        )
        print(f"  {name:18s}{cells}")
    print("\nclosed loop with the MPC: yielded (share of episodes), first braking < -1 m/s^2:")
    columns = ("pedestrian", "vehicle", "none", "collision", "braked", "first_brake_s")
    print(f"  {'predictor':18s}" + "".join(f"{c:>14s}" for c in columns))
    for name, row in closed_loop(params, cases).items():
        print(f"  {name:18s}" + "".join(f"{row[c]:>14.3f}" for c in columns))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
