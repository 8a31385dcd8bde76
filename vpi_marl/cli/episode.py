"""``vpi-marl episode``: one episode, its metrics, and optionally its video and plots."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vpi_marl.cli.common import (
    add_layer_flags,
    add_preset_flag,
    add_set_flag,
    check_output_file,
    format_value,
    layer_specs,
)
from vpi_marl.params import make_params
from vpi_marl.runner import EpisodeResult, run_episode
from vpi_marl.simulation import Simulation


def add_parser(sub: Any) -> None:
    """Add the ``episode`` command to ``sub``."""
    parser = sub.add_parser("episode", help="run one episode and print its metrics")
    add_preset_flag(parser)
    add_layer_flags(parser)
    parser.add_argument("--d-front", type=float, help="front bumper to crossing line [m]")
    parser.add_argument("--speed", type=float, help="initial and desired vehicle speed [m/s]")
    parser.add_argument("--gap-threshold", type=float, help="accepted gap tau_gap [s]")
    parser.add_argument("--ped-speed", type=float, help="desired walking speed v0 [m/s]")
    parser.add_argument("--seed", type=int, help="seed for whatever is not fixed")
    add_set_flag(parser)
    parser.add_argument("--trajectory", metavar="PATH", help="write per-step rows as JSON")
    parser.add_argument(
        "--video", metavar="PATH", help="write an animation (.gif, or .mp4 with the video extra)"
    )
    parser.add_argument(
        "--fps", type=float, help="frames per second of --video (default 1/dt: real time)"
    )
    parser.add_argument("--plot", metavar="PATH", help="write the state-evolution figure (.png)")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run one episode and print its metrics."""
    options = {
        key: value
        for key, value in (
            ("d_front", args.d_front),
            ("vehicle_speed", args.speed),
            ("gap_threshold", args.gap_threshold),
            ("ped_desired_speed", args.ped_speed),
        )
        if value is not None
    }
    params = make_params(args.preset, **dict(args.set))
    specs = layer_specs(args)
    if args.fps is not None and args.video is None:
        raise ValueError(f"--fps {args.fps:g} without --video: the frame rate is the video's")
    if args.plot is not None and Path(args.plot).suffix.lower() != ".png":
        raise ValueError(f"--plot {args.plot!r}: expected a .png file")
    outputs = [
        check_output_file(flag, path)
        for flag, path in (
            ("--video", args.video),
            ("--trajectory", args.trajectory),
            ("--plot", args.plot),
        )
        if path is not None
    ]
    for output in outputs:  # every path checked first: nothing is written for a bad one
        output.parent.mkdir(parents=True, exist_ok=True)
    record = args.trajectory is not None or args.plot is not None

    def episode(on_step: Callable[[Simulation], None] | None) -> EpisodeResult:
        return run_episode(
            params, seed=args.seed, options=options, record=record, on_step=on_step, **specs
        )

    written = []
    if args.video is None:
        result = episode(None)
    else:
        from vpi_marl.rendering import Renderer
        from vpi_marl.video import VideoWriter

        renderer = Renderer(params)
        fps = 1.0 / params.dt if args.fps is None else args.fps
        with VideoWriter(args.video, fps) as writer:
            result = episode(lambda sim: writer.append(renderer.frame(sim)))
        written.append(
            f"video written to {args.video} ({writer.frames} frames, {writer.fps:g} fps)"
        )
    if args.trajectory is not None:
        result.write_trajectory(args.trajectory)
        written.append(f"trajectory written to {args.trajectory}")
    if args.plot is not None:
        from vpi_marl.experiments.figures import episode_evolution_figure

        episode_evolution_figure(result, args.plot)
        written.append(f"plot written to {args.plot}")
    if args.json:
        print(json.dumps(result.metrics, indent=2))
    else:
        width = max(len(k) for k in result.metrics)
        for key, value in result.metrics.items():
            print(f"{key.ljust(width)}  {format_value(value)}")
        for line in written:
            print(line)
    return 0
