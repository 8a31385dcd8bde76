"""The VCI pedestrian-vehicle datasets (DUT and CITR) in their published layout.

The datasets of Yang et al., "Top-view Trajectories: A Pedestrian Dataset of
Vehicle-Crowd Interaction from Controlled Experiments and Crowded Campus" (IV 2019,
arXiv 1902.00487), are public on GitHub (``dongfang-steven-yang/vci-dataset-dut`` and
``-citr``) without a licence: the project never ships them; users clone them and point
:func:`read_dataset` at the clone.

Layout, per clip, under ``data/trajectories_filtered/`` (CITR: one folder per scene
type): ``<clip>_traj_ped_filtered.csv`` with the columns :data:`PEDESTRIAN_COLUMNS`
and ``<clip>_traj_veh_filtered.csv`` with :data:`VEHICLE_COLUMNS`, in metres, one row
per object and video frame (vx, vy [m/s]; psi [rad]; vel [m/s], longitudinal). A clip
without vehicles (CITR's pedestrian-only scenes) has no vehicle file; a clip with a
vehicle file but no pedestrian file is read and reported in :attr:`Dataset.missing`
(some snapshots of DUT lack two large shared-space files).
:func:`write_clip` writes tracks in the same layout (the tests' fixtures).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: The filtered pedestrian files' columns, in order.
PEDESTRIAN_COLUMNS: tuple[str, ...] = ("id", "frame", "label", "x_est", "y_est", "vx_est", "vy_est")
#: The filtered vehicle files' columns, in order.
VEHICLE_COLUMNS: tuple[str, ...] = ("id", "frame", "label", "x_est", "y_est", "psi_est", "vel_est")
#: Where a clone keeps the filtered tracks.
TRACKS_DIR = Path("data") / "trajectories_filtered"
PEDESTRIAN_SUFFIX = "_traj_ped_filtered.csv"
VEHICLE_SUFFIX = "_traj_veh_filtered.csv"
#: Tracks shorter than this [s] are left out of the walking speeds (the rule of the
#: statistics quoted for the datasets: each track's median speed).
MIN_TRACK_DURATION = 2.0


@dataclass(frozen=True)
class Layout:
    """A dataset's published facts: its video frame rate and how a clip names its scene."""

    fps: float
    #: Clip-name prefix -> scene type (DUT); empty: the clip's folder is its scene (CITR).
    scenes: Mapping[str, str] = field(default_factory=dict)


#: The datasets by name: DUT at 23.98 fps (its README), CITR at 29.97 fps (its paper;
#: the filtered velocities agree with the positions' differences at that rate).
LAYOUTS: dict[str, Layout] = {
    "dut": Layout(23.98, {"intersection": "crosswalk", "roundabout": "shared space"}),
    "citr": Layout(29.97),
}


@dataclass(frozen=True)
class Track:
    """One object's filtered track: ``frames`` and ``states`` rows (x, y, and two more).

    A pedestrian's states are ``x, y, vx, vy``; a vehicle's ``x, y, psi, vel``.
    """

    id: int
    frames: np.ndarray
    states: np.ndarray


@dataclass(frozen=True)
class Clip:
    """One recorded clip: its name, scene type and tracks."""

    name: str
    scene: str
    pedestrians: tuple[Track, ...]
    vehicles: tuple[Track, ...]


@dataclass(frozen=True)
class Dataset:
    """A dataset as read: its clips, frame rate [1/s] and the files it lacks."""

    name: str
    fps: float
    clips: tuple[Clip, ...]
    #: Pedestrian files a clip should have but the clone lacks (relative to the clone).
    missing: tuple[str, ...] = ()


def check_fps(fps: float) -> None:
    """Raise ValueError, naming ``fps``, unless it is a finite frame rate > 0 [1/s]."""
    if isinstance(fps, bool) or not (
        isinstance(fps, int | float) and math.isfinite(fps) and fps > 0
    ):
        raise ValueError(f"fps = {fps!r}: expected a frame rate > 0 [1/s]")


def read_dataset(name: str, path: str | Path, fps: float | None = None) -> Dataset:
    """Read the filtered tracks of the clone at ``path`` of dataset ``name``.

    ``fps`` replaces the dataset's published frame rate (:data:`LAYOUTS`).

    Raises:
        ValueError: for an unknown dataset, a path that is not a directory, a clone
            without filtered tracks, a file without the layout's columns or with a
            value that is not a number; each names the file and what is expected.
    """
    if name not in LAYOUTS:
        raise ValueError(f"dataset = {name!r}: expected one of {sorted(LAYOUTS)}")
    layout = LAYOUTS[name]
    rate = layout.fps if fps is None else fps
    check_fps(rate)
    root = Path(path)
    if not root.is_dir():
        raise ValueError(f"path = {str(root)!r}: no such directory (a clone of the {name} dataset)")
    tracks = root / TRACKS_DIR
    files = sorted(tracks.rglob(f"*{PEDESTRIAN_SUFFIX}")) + sorted(
        tracks.rglob(f"*{VEHICLE_SUFFIX}")
    )
    if not files:
        raise ValueError(
            f"path = {str(root)!r}: no *{PEDESTRIAN_SUFFIX} or *{VEHICLE_SUFFIX} files under "
            f"{TRACKS_DIR}/: not the layout of the VCI datasets (clone "
            f"github.com/dongfang-steven-yang/vci-dataset-{name})"
        )
    by_clip: dict[Path, dict[str, Path]] = {}
    for file in files:
        role = "pedestrian" if file.name.endswith(PEDESTRIAN_SUFFIX) else "vehicle"
        suffix = PEDESTRIAN_SUFFIX if role == "pedestrian" else VEHICLE_SUFFIX
        by_clip.setdefault(file.parent / file.name[: -len(suffix)], {})[role] = file
    clips, missing = [], []
    for stem, found in sorted(by_clip.items()):
        if "pedestrian" not in found:  # a clip without vehicles has no vehicle file
            missing.append(str((stem.parent / (stem.name + PEDESTRIAN_SUFFIX)).relative_to(root)))
        clips.append(
            Clip(
                stem.name,
                _scene(layout, stem, tracks),
                _read_tracks(found["pedestrian"], PEDESTRIAN_COLUMNS)
                if "pedestrian" in found
                else (),
                _read_tracks(found["vehicle"], VEHICLE_COLUMNS) if "vehicle" in found else (),
            )
        )
    return Dataset(name, float(rate), tuple(clips), tuple(missing))


def _scene(layout: Layout, stem: Path, tracks: Path) -> str:
    if not layout.scenes:
        folder = stem.parent.relative_to(tracks)
        return str(folder) if str(folder) != "." else "other"
    prefix = stem.name.rsplit("_", 1)[0]
    return layout.scenes.get(prefix, "other")


def _read_tracks(file: Path, columns: tuple[str, ...]) -> tuple[Track, ...]:
    """The tracks of one filtered file, by id, rows in frame order.

    Raises:
        ValueError: naming the file (and the line, column and value) for an empty file,
            text that is not UTF-8, missing columns, or a value that is not a finite
            number (an integer for ``id`` and ``frame``).
    """
    try:
        with file.open(newline="", encoding="utf-8-sig") as handle:
            reader = csv.reader(handle)
            header = [name.strip() for name in next(reader, [])]
            if not header:
                raise ValueError(f"{file}: empty file; expected the header {list(columns)}")
            absent = [name for name in columns if name not in header]
            if absent:
                raise ValueError(
                    f"{file}: columns {header}; expected {list(columns)} (missing {absent})"
                )
            numeric = [name for name in columns if name != "label"]
            index = [header.index(name) for name in numeric]
            rows = [
                _numbers(file, number, row, numeric, index)
                for number, row in enumerate(reader, start=2)
                if row
            ]
    except UnicodeDecodeError as error:
        raise ValueError(f"{file}: not UTF-8 text ({error.reason} at byte {error.start})") from None
    table = np.array(rows, dtype=float).reshape(-1, len(index))
    out = []
    for track_id in np.unique(table[:, 0]):
        mine = table[table[:, 0] == track_id]
        mine = mine[np.argsort(mine[:, 1], kind="stable")]
        out.append(Track(int(track_id), mine[:, 1].astype(int), mine[:, 2:]))
    return tuple(out)


def _numbers(
    file: Path, number: int, row: list[str], names: list[str], index: list[int]
) -> list[float]:
    """One row's values of the columns ``names`` (at ``index``), checked."""
    out = []
    for name, i in zip(names, index, strict=True):
        text = row[i] if i < len(row) else ""
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        whole = name in ("id", "frame")
        if not math.isfinite(value) or (whole and not value.is_integer()):
            what = "an integer" if whole else "a finite number"
            raise ValueError(f"{file}, line {number}: {name} = {text!r}: expected {what}")
        out.append(value)
    return out


def walking_speeds(
    dataset: Dataset, min_duration: float = MIN_TRACK_DURATION
) -> dict[str, np.ndarray]:
    """Each pedestrian track's median speed [m/s], by scene type.

    Tracks shorter than ``min_duration`` [s] are left out: the statistic quoted for the
    datasets (the datasets' own script averages every sample's speed instead).
    """
    out: dict[str, list[float]] = {}
    for clip in dataset.clips:
        for track in clip.pedestrians:
            if (track.frames[-1] - track.frames[0]) / dataset.fps < min_duration:
                continue
            speed = np.hypot(track.states[:, 2], track.states[:, 3])
            out.setdefault(clip.scene, []).append(float(np.median(speed)))
    return {scene: np.array(values) for scene, values in sorted(out.items())}


def summary(dataset: Dataset) -> dict[str, Any]:
    """Clips, pedestrian and vehicle tracks and walking speeds, overall and per scene.

    ``walking_speed`` is the mean and sample standard deviation of the tracks' median
    speeds (:func:`walking_speeds`), with ``tracks``, their number.
    """

    def speed_stats(values: np.ndarray) -> dict[str, float | int | None]:
        n = len(values)
        return {
            "mean": float(values.mean()) if n else None,
            "std": float(values.std(ddof=1)) if n > 1 else None,
            "tracks": n,
        }

    speeds = walking_speeds(dataset)
    scenes: dict[str, Any] = {}
    for clip in dataset.clips:
        entry = scenes.setdefault(clip.scene, {"clips": 0, "pedestrians": 0, "vehicles": 0})
        entry["clips"] += 1
        entry["pedestrians"] += len(clip.pedestrians)
        entry["vehicles"] += len(clip.vehicles)
    for scene, entry in scenes.items():
        entry["walking_speed"] = speed_stats(speeds.get(scene, np.zeros(0)))
    every = np.concatenate(list(speeds.values())) if speeds else np.zeros(0)
    return {
        "dataset": dataset.name,
        "fps": dataset.fps,
        "clips": len(dataset.clips),
        "pedestrians": sum(entry["pedestrians"] for entry in scenes.values()),
        "vehicles": sum(entry["vehicles"] for entry in scenes.values()),
        "walking_speed": speed_stats(every),
        "scenes": dict(sorted(scenes.items())),
        "missing": list(dataset.missing),
    }


def write_clip(
    directory: str | Path,
    clip: str,
    pedestrians: Iterable[Track] = (),
    vehicles: Iterable[Track] = (),
) -> list[Path]:
    """Write tracks as a clip of the VCI layout under ``directory`` (a clone's root).

    ``clip`` may hold a folder (``vci_front/front_interaction_01``, the CITR form). A
    role without tracks gets no file. Returns the files written.
    """
    stem = Path(directory) / TRACKS_DIR / clip
    stem.parent.mkdir(parents=True, exist_ok=True)
    written = []
    for tracks, columns, suffix, label in (
        (list(pedestrians), PEDESTRIAN_COLUMNS, PEDESTRIAN_SUFFIX, "ped"),
        (list(vehicles), VEHICLE_COLUMNS, VEHICLE_SUFFIX, "veh"),
    ):
        if not tracks:
            continue
        file = stem.parent / (stem.name + suffix)
        with file.open("w", newline="") as handle:
            writer = csv.writer(handle, lineterminator="\n")  # as the published files
            writer.writerow(columns)
            for track in tracks:
                for frame, state in zip(track.frames, track.states, strict=True):
                    writer.writerow([track.id, int(frame), label, *(repr(float(v)) for v in state)])
        written.append(file)
    return written
