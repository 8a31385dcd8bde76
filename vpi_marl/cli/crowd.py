"""``vpi-marl crowd``: crowd episodes, their per-agent metrics, and a video (docs/crowds.md).

Runs ``--episodes`` crowds of a crowd scenario at once on the crowd engine (episode n
drawn from ``SeedSequence(seed, spawn_key=(n,))``, as row n of
``crowd_crossing_v0.batched_env``), prints the metrics aggregated over the episodes and
their road users, and writes to ``--out`` one CSV row per episode, per pedestrian and
per vehicle; ``--video`` animates the first episode, every road user and parked car.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from vpi_marl.cli.common import add_preset_flag, add_set_flag, format_value, table
from vpi_marl.crowd.engine import CrowdSimulation
from vpi_marl.crowd.env import row_generators
from vpi_marl.crowd.scenario import is_crowd, refuse_road_params
from vpi_marl.crowd.summary import summarise
from vpi_marl.experiments.config import GRID_OPTIONS
from vpi_marl.params import make_params
from vpi_marl.specs import LayerSpec, parse_spec_text
from vpi_marl.video import VideoWriter

#: The columns of the per-agent CSV files beyond ``episode`` and ``agent``.
PEDESTRIAN_COLUMNS = (
    "layer",
    "from_far_side",
    "spawn_time",
    "appearance_time",
    "desired_speed",
    "gap_threshold",
    "waiting_time",
    "lane_line_waiting_time",
    "accepted_gaps",
    "crossing_start_time",
    "finish_time",
    "min_distance",
    "post_encroachment_times",
    "collided",
)
VEHICLE_COLUMNS = (
    "lane",
    "layer",
    "desired_speed",
    "mean_speed",
    "efficiency",
    "time_over_speed",
    "min_speed",
    "max_abs_accel",
    "min_distance",
    "clear_time",
    "collided",
)
EPISODE_COLUMNS = (
    "d_front",
    "vehicle_speed",
    "collided",
    "steps",
    "duration",
    "finished",
    "mean_waiting_time",
    "min_distance",
    "min_post_encroachment_time",
)


def add_parser(sub: Any) -> None:
    """Add the ``crowd`` command to ``sub``."""
    parser = sub.add_parser(
        "crowd",
        help="crowd episodes (several pedestrians and vehicles) and their per-agent metrics",
        description="Run crowd episodes of a crowd scenario on the crowd engine, print the "
        "metrics aggregated over episodes and road users, write them per episode, "
        "pedestrian and vehicle, and optionally a video of the first episode.",
    )
    parser.add_argument(
        "--scenario",
        default="crowd_crossing",
        metavar="SPEC",
        help="a crowd scenario, NAME[:KEY=VALUE,...] (default crowd_crossing; e.g. "
        "crowd_crossing:lanes=3,parked_cars=2)",
    )
    parser.add_argument(
        "--vehicle",
        default="oac",
        metavar="SPEC[;SPEC...]",
        help="every vehicle's controller (default oac), or one per vehicle separated by ';' "
        "(vehicle_0 first), e.g. 'mpc;idm'",
    )
    parser.add_argument(
        "--car-following",
        default="idm",
        metavar="SPEC",
        help="the layer that caps a vehicle behind a leader (default idm; none: no cap)",
    )
    parser.add_argument(
        "--predictor",
        default="constant_velocity",
        metavar="SPEC",
        help="how every vehicle predicts each pedestrian it perceives (default "
        "constant_velocity; kalman: one filter per vehicle and pedestrian, e.g. "
        "kalman:sigma_a=0.5)",
    )
    parser.add_argument(
        "--pedestrian",
        default="social_force",
        metavar="SPEC",
        help="every pedestrian's model (default social_force, the crowd's; or a policy "
        "trained in crowds: crowd_policy:checkpoint=final.npz)",
    )
    parser.add_argument("--episodes", type=int, default=100, help="crowds to run (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    parser.add_argument(
        "--time-limit", type=float, default=20.0, help="episode length [s] (default 20)"
    )
    add_preset_flag(parser)
    add_set_flag(parser)
    parser.add_argument("--out", default="results/crowd", help="output directory")
    parser.add_argument(
        "--video",
        metavar="PATH",
        help="animate the first episode (.gif, or .mp4 with the video extra)",
    )
    parser.add_argument("--fps", type=float, help="frames per second of --video (default 1/dt)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument(
        "--grid",
        action="store_true",
        help="the paper's grid: --episodes crowds per cell of the preset's d_front,0 x speed "
        "grid (every lane's first vehicle, every vehicle's speed), a summary per cell",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the crowds, print the summary, write the CSV files (and the video)."""
    if isinstance(args.episodes, bool) or args.episodes < 1:
        raise ValueError(f"--episodes {args.episodes}: expected an integer >= 1")
    if args.fps is not None and args.video is None:
        raise ValueError(f"--fps {args.fps:g} without --video: the frame rate is the video's")
    try:
        refuse_road_params(dict(args.set))
    except ValueError as error:
        raise ValueError(f"--set {error}") from None
    params = make_params(args.preset, time_limit=args.time_limit, **dict(args.set))
    scenario = LayerSpec.of("scenario", parse_spec_text("scenario", args.scenario))
    sampler = scenario.build(params)
    if not is_crowd(sampler):
        takes_grid = all(key in sampler.option_keys for key in GRID_OPTIONS)
        raise ValueError(
            f"--scenario {args.scenario!r} is a one-on-one scenario: run it with vpi-marl "
            + (
                "episode or vpi-marl baseline"
                if takes_grid
                else "episode (vpi-marl baseline needs a scenario taking the options "
                f"{list(GRID_OPTIONS)}; the Euro NCAP tests run with vpi-marl ncap)"
            )
        )
    cells = grid_cells(params, sampler) if args.grid else [{}]
    count = len(cells) * args.episodes
    sim = CrowdSimulation.of_scenario(
        params,
        sampler,
        count,
        vehicle=vehicle_arg(args.vehicle),
        car_following=parse_spec_text("vehicle", args.car_following),
        predictor=parse_spec_text("predictor", args.predictor),
        pedestrian=parse_spec_text("pedestrian", args.pedestrian),
    )
    rngs = row_generators(args.seed, count)
    options = [cell for cell in cells for _ in range(args.episodes)]
    sim.reset(np.arange(count), [sampler.sample(rngs[n], options[n]) for n in range(count)], rngs)
    written = []
    if args.video is None:
        while sim.running.any():
            sim.step()
    else:
        from vpi_marl.crowd_crossing_v0 import crowd_frame, crowd_renderer

        renderer = crowd_renderer(sim, 0)
        fps = 1.0 / params.dt if args.fps is None else args.fps
        with VideoWriter(args.video, fps) as writer:
            writer.append(crowd_frame(renderer, sim, 0))
            while sim.running.any():
                filming = bool(sim.running[0])
                sim.step()
                if filming:
                    writer.append(crowd_frame(renderer, sim, 0))
        written.append(f"video written to {args.video} ({writer.frames} frames, {fps:g} fps)")
    episodes = [{**options[n], **sim.metrics(n)} for n in range(count)]
    out = Path(args.out)
    write_tables(out, episodes)
    written.append(f"episodes.csv, pedestrians.csv and vehicles.csv written to {out}")
    summary = summarise(episodes)
    if args.grid:
        summary["cells"] = [
            {**cell, **summarise(episodes[n * args.episodes : (n + 1) * args.episodes])}
            for n, cell in enumerate(cells)
        ]
    per_cell = f" in each of {len(cells)} cells of the grid" if args.grid else ""
    header = (
        f"{args.episodes} crowds{per_cell} of {scenario.label} ({sampler.n_ped} pedestrians, "
        f"{sampler.n_veh} vehicles), vehicle {sim.vehicle_label}, car following "
        f"{'none' if sim.following_spec is None else sim.following_spec.label}, predictor "
        f"{sim.predictor_spec.label}, pedestrian {sim.pedestrian_spec.label}, preset "
        f"{args.preset}, seed {args.seed}"
    )
    if args.json:
        print(json.dumps({"run": header, **summary}, indent=2))
    else:
        print(header)
        shown = [[k, format_value(v)] for k, v in summary.items() if k != "cells"]
        print(table(["metric", "value"], shown))
        if args.grid:
            print(grid_table(summary["cells"]))
        for line in written:
            print(line)
    return 0


def vehicle_arg(text: str) -> Any:
    """``--vehicle``'s spec, or the list of one per vehicle (``;``-separated).

    Raises:
        ValueError: for a spec that does not parse, naming the vehicle it is for.
    """
    parts = [part.strip() for part in text.split(";")]
    if len(parts) == 1:
        return parse_spec_text("vehicle", parts[0])
    specs = []
    for j, part in enumerate(parts):
        try:
            specs.append(parse_spec_text("vehicle", part))
        except ValueError as error:
            raise ValueError(f"--vehicle {text!r}: vehicle_{j}'s spec {part!r}: {error}") from None
    return specs


#: The columns of ``--grid``'s table: (header, summary key).
GRID_COLUMNS = (
    ("d_front [m]", "d_front"),
    ("speed [m/s]", "vehicle_speed"),
    ("collisions", "episodes with a collision"),
    ("across [%]", "pedestrians across [%]"),
    ("waiting [s]", "waiting time, mean [s]"),
    ("PET [s]", "PET, median [s]"),
    ("PET < 1 s [%]", "PET under 1 s [%]"),
    ("vehicle speed [m/s]", "vehicle mean speed, mean [m/s]"),
)


def grid_cells(params: Any, sampler: Any) -> list[dict[str, float]]:
    """The paper's grid as ``options``: every d_front,0 with every speed of the preset.

    Raises:
        ValueError: for a crowd scenario that cannot fix them.
    """
    missing = [key for key in ("d_front", "vehicle_speed") if key not in sampler.option_keys]
    if missing:
        raise ValueError(
            f"--grid: the scenario's options {list(sampler.option_keys)} lack {missing}: it "
            "cannot be set to the grid's cells"
        )
    return [
        {"d_front": float(d), "vehicle_speed": float(v)}
        for d in params.d_front_grid
        for v in params.speed_grid
    ]


def grid_table(cells: list[dict[str, Any]]) -> str:
    """One row per cell of the grid (:data:`GRID_COLUMNS`)."""
    rows = [[format_value(cell[key]) for _, key in GRID_COLUMNS] for cell in cells]
    return table([header for header, _ in GRID_COLUMNS], rows)


def write_tables(out: Path, episodes: list[dict[str, Any]]) -> None:
    """``episodes.csv``, ``pedestrians.csv`` and ``vehicles.csv`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "episodes.csv", "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["episode", *EPISODE_COLUMNS])
        for n, episode in enumerate(episodes):
            writer.writerow([n, *(episode.get(key) for key in EPISODE_COLUMNS)])
    for name, key, columns in (
        ("pedestrians.csv", "pedestrians", PEDESTRIAN_COLUMNS),
        ("vehicles.csv", "vehicles", VEHICLE_COLUMNS),
    ):
        with open(out / name, "w", newline="") as file:
            writer = csv.writer(file)
            writer.writerow(["episode", "agent", *columns])
            for n, episode in enumerate(episodes):
                for i, agent in enumerate(episode[key]):
                    cells = [
                        json.dumps(agent[c]) if isinstance(agent[c], list) else agent[c]
                        for c in columns
                    ]
                    writer.writerow([n, f"{key[:-1]}_{i}", *cells])
