"""Simulated episodes as tracks in the VCI datasets' layout: fixtures and the model's side.

:func:`simulate` runs seeded episodes (:func:`vpi_marl.runner.run_episode`) and returns
them as a :class:`vpi_marl.vci.Dataset`, one clip per episode (so that no statistic pairs
road users of different episodes), named as DUT's crosswalk clips
(``intersection_001`` ...), with the road they share (:func:`simulated_road`). The
simulator's states, every dt, are resampled to the video frame rate ``fps`` by linear
interpolation: pedestrian ``x, y, vx, vy`` until it has crossed the road; vehicle ``x,
y, psi, vel`` with the position at the contour's centre (as the datasets give it), psi =
0. :func:`write` writes them
as a clone-like directory that :func:`vpi_marl.vci.read_dataset` reads.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from vpi_marl.crossings import Road
from vpi_marl.params import Params, make_params
from vpi_marl.runner import run_episode
from vpi_marl.scenario import checked_seed
from vpi_marl.settings import check_episodes
from vpi_marl.simulation import Simulation
from vpi_marl.specs import SpecLike
from vpi_marl.vci import LAYOUTS, Clip, Dataset, Track, check_fps, write_clip
from vpi_marl.world import CROSSING_X

#: The frame rate of the tracks by default [1/s]: DUT's.
DEFAULT_FPS = LAYOUTS["dut"].fps
#: The clips' names: DUT's crosswalk clips, numbered from 1.
CLIP_NAME = "intersection_{:03d}"


@dataclass(frozen=True)
class SimulatedTracks:
    """Simulated episodes as a dataset, the road they share and each episode's setup."""

    dataset: Dataset
    road: Road
    #: Per clip (episode): its seed (for :func:`~vpi_marl.runner.run_episode`) and
    #: metrics, the initial conditions among them.
    metrics: tuple[dict[str, Any], ...]


def simulated_road(params: Params) -> Road:
    """The simulator's road as :func:`vpi_marl.crossings.infer_road` finds it from tracks.

    The vehicle's lane (the road's near lane, 0 <= y <= W_lane): axis at its centre,
    along +x, the kerbs at its edges, the crossing at x = 0.
    """
    return Road((CROSSING_X, params.lane_centre_y), (1.0, 0.0), 0.5 * params.lane_width, 0.0)


def simulate(
    preset: str | Path | Params = "paper",
    *,
    episodes: int,
    seed: int,
    vehicle_speeds: Sequence[float] | None = None,
    fps: float = DEFAULT_FPS,
    layers: Mapping[str, SpecLike] | None = None,
    **overrides: Any,
) -> SimulatedTracks:
    """Run ``episodes`` seeded episodes and return them as tracks at ``fps``.

    Args:
        preset: a preset's name, a preset file or a :class:`~vpi_marl.params.Params`.
        episodes: how many episodes (clips), >= 1.
        seed: seeds the one generator that draws each episode's vehicle speed and seed.
        vehicle_speeds: each episode's initial and desired vehicle speed [m/s] is drawn
            uniformly from these (a list of values, or a sample of a distribution such
            as the speeds seen in a dataset); None: the preset's ``speed_grid``.
        fps: the tracks' frame rate [1/s].
        layers: the layers by kind (as :func:`~vpi_marl.runner.run_episode` takes them).
        **overrides: parameter overrides by name (``time_limit=30.0``).

    Raises:
        ValueError: for episodes < 1, a seed that is not an integer >= 0, a bad fps, an
            empty speed list or a speed outside [v_min, v_max], and whatever the preset,
            overrides or layers get wrong.
    """
    check_episodes(episodes)
    checked_seed(seed, optional=False)
    check_fps(fps)
    params = make_params(preset, **overrides)
    speeds = np.array(params.speed_grid if vehicle_speeds is None else vehicle_speeds, float)
    if not len(speeds):
        raise ValueError("vehicle_speeds = []: expected at least one speed [m/s]")
    bad = speeds[~((speeds >= params.v_min) & (speeds <= params.v_max))]
    if len(bad):
        raise ValueError(
            f"vehicle_speeds: {float(bad[0])!r} lies outside [v_min, v_max] = "
            f"[{params.v_min}, {params.v_max}] m/s"
        )
    rng = np.random.default_rng(seed)
    clips, metrics = [], []
    for k in range(episodes):
        speed = float(speeds[rng.integers(len(speeds))])
        states: list[list[float]] = []
        episode_seed = int(rng.integers(2**63))
        result = run_episode(
            params,
            seed=episode_seed,
            options={"vehicle_speed": speed},
            on_step=partial(_append_state, states),
            **dict(layers or {}),
        )
        pedestrian, vehicle = _resample(np.array(states), fps, k, params.road_width)
        clips.append(Clip(CLIP_NAME.format(k + 1), "crosswalk", (pedestrian,), (vehicle,)))
        metrics.append({"seed": episode_seed, **result.metrics})
    dataset = Dataset("dut", float(fps), tuple(clips))
    return SimulatedTracks(dataset, simulated_road(params), tuple(metrics))


def _append_state(rows: list[list[float]], sim: Simulation) -> None:
    """Append ``t``, the pedestrian's ``x, y, vx, vy``, the vehicle's centre and v to ``rows``."""
    w, p = sim.world, sim.params
    centre = w.veh_s + 0.5 * p.vehicle_length - p.rear_overhang
    rows.append([w.t, w.ped_x, w.ped_y, w.ped_vx, w.ped_vy, centre, p.lane_centre_y, w.veh_v])


def _resample(states: np.ndarray, fps: float, k: int, far_edge: float) -> tuple[Track, Track]:
    """Episode ``k``'s states (rows of :func:`_append_state`) as tracks at ``fps``, id ``k``.

    The pedestrian's track ends at its first frame past the road's far edge (y >=
    ``far_edge``), as a recorded one ends where the pedestrian leaves the view; the
    step that detects a collision repeats the time of the one before: dropped.
    """
    keep = np.concatenate([[True], np.diff(states[:, 0]) > 0])
    states = states[keep]
    t = states[:, 0]
    frames = np.arange(math.floor(t[-1] * fps + 1e-9) + 1)
    times = frames / fps
    columns = [np.interp(times, t, states[:, i]) for i in range(1, 8)]
    ped = np.column_stack(columns[:4])
    veh = np.column_stack([columns[4], columns[5], np.zeros(len(times)), columns[6]])
    past = np.flatnonzero(ped[:, 1] >= far_edge)
    end = int(past[0]) + 1 if len(past) else len(times)
    return Track(k, frames[:end] + 1, ped[:end]), Track(k, frames + 1, veh)


def write(directory: str | Path, tracks: SimulatedTracks) -> list[Path]:
    """Write ``tracks`` as a clone of the VCI layout under ``directory``; the files."""
    written = []
    for clip in tracks.dataset.clips:
        written += write_clip(directory, clip.name, clip.pedestrians, clip.vehicles)
    return written
