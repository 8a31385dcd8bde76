"""Overlaps at appearance: how close each pedestrian comes to the others when it appears.

Runs crowd episodes of a crowd scenario on the crowd engine (episode n drawn from
``SeedSequence(seed, spawn_key=(n,))``, as ``vpi-marl crowd`` draws them) and, at every
appearance (a pedestrian present after a step and not before), measures the distance
between its centre and every pedestrian present before, and to every vehicle's contour,
from the positions at the start of that step (where it appeared). An overlap is a
distance under 2 R_p to a pedestrian, or under R_p to a vehicle. On its own:
``python benchmarks/crowd_spawns.py [--episodes 64] [--scenario SPEC]``.
"""

from __future__ import annotations

import argparse

import numpy as np

from vpi_marl.crowd.engine import CrowdSimulation
from vpi_marl.crowd.env import row_generators
from vpi_marl.params import make_params
from vpi_marl.specs import LayerSpec, parse_spec_text


def appearance_overlaps(scenario: str, episodes: int, seed: int) -> dict[str, float | int]:
    """The appearances, the overlaps among them and the closest distances [m]."""
    params = make_params("paper", time_limit=20.0)
    sampler = LayerSpec.of("scenario", parse_spec_text("scenario", scenario)).build(params)
    sim = CrowdSimulation.of_scenario(params, sampler, episodes)
    rngs = row_generators(seed, episodes)
    sim.reset(np.arange(episodes), [sampler.sample(rng, {}) for rng in rngs], rngs)
    r = sim.params.ped_radius
    count = ped_overlaps = veh_overlaps = 0
    closest_ped = closest_veh = np.inf
    while sim.running.any():
        w = sim.world
        x, y, before = w.ped_x.copy(), w.ped_y.copy(), sim.present.copy()
        boxes = [side.copy() for side in sim.frames.boxes(w.veh_s)]
        sim.step()
        b, i = np.nonzero(sim.present & ~before)
        count += b.size
        if not b.size:
            continue
        apart = np.hypot(x[b] - x[b, i][:, None], y[b] - y[b, i][:, None])
        apart = np.where(before[b], apart, np.inf).min(axis=1)
        ped_overlaps += int((apart < 2.0 * r).sum())
        closest_ped = min(closest_ped, float(apart.min()))
        if sim.n_veh:
            x_min, x_max, y_min, y_max = (side[b] for side in boxes)
            dx = np.maximum(np.maximum(x_min - x[b, i][:, None], x[b, i][:, None] - x_max), 0.0)
            dy = np.maximum(np.maximum(y_min - y[b, i][:, None], y[b, i][:, None] - y_max), 0.0)
            to_vehicle = np.hypot(dx, dy).min(axis=1)
            veh_overlaps += int((to_vehicle < r).sum())
            closest_veh = min(closest_veh, float(to_vehicle.min()))
    absent = int((~sim.present).sum())
    return {
        "appearances": count,
        "overlapping a pedestrian": ped_overlaps,
        "closest pedestrian [m]": closest_ped,
        "overlapping a vehicle": veh_overlaps,
        "closest vehicle [m]": closest_veh,
        "never appeared": absent,
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenario", default="crowd_crossing")
    args = parser.parse_args()
    figures = appearance_overlaps(args.scenario, args.episodes, args.seed)
    print(f"{args.scenario}, {args.episodes} episodes, seed {args.seed}:")
    for name, value in figures.items():
        print(f"  {name}: {value:.3f}" if isinstance(value, float) else f"  {name}: {value}")
