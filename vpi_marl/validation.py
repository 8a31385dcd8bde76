"""The model against a VCI dataset: the same crossing statistics on recorded and simulated tracks.

:func:`validate` reads a clone (:func:`vpi_marl.vci.read_dataset`), measures its crossing
scenes (:data:`CROSSING_SCENES`) with :mod:`vpi_marl.crossings`, simulates a preset on
the vehicle speeds seen there (:func:`vpi_marl.simulated_tracks.simulate`), measures
the simulated tracks with the same code and compares each statistic (sample sizes,
mean, quantiles, two-sample Kolmogorov-Smirnov distance). :func:`write_report` writes
the comparison as ``validation.md`` with PNG figures (matplotlib, Agg backend).
"""

from __future__ import annotations

import math
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from vpi_marl import crossings
from vpi_marl.crossings import Road
from vpi_marl.params import PRESETS, Params, make_params
from vpi_marl.scenario import checked_seed
from vpi_marl.settings import check_episodes
from vpi_marl.simulated_tracks import SimulatedTracks, simulate
from vpi_marl.vci import Dataset, read_dataset, walking_speeds

#: The scenes of each dataset where pedestrians cross a vehicle's path: DUT's crosswalk,
#: CITR's clips of the golf cart driving across the pedestrians' way. (DUT's shared
#: space has no road; in CITR's other clips the cart follows or meets the pedestrians
#: head-on, or there is none.)
CROSSING_SCENES: dict[str, tuple[str, ...]] = {
    "dut": ("crosswalk",),
    "citr": ("vci_lat_bi", "vci_lat_uni"),
}
#: A statistic with fewer values than this on either side is not compared.
MIN_SAMPLES = 5
#: The quantiles of each statistic in the report.
QUANTILES: tuple[float, ...] = (0.1, 0.25, 0.5, 0.75, 0.9)
#: A simulated episode lasts until the slowest vehicle has driven this long past the
#: farthest start [s], so that a pedestrian who lets it pass can still cross.
TIME_AFTER_PASSING = 10.0
#: The statistics compared: (key, title, unit). ``accepted_gap_in_view`` is derived:
#: the simulated accepted gaps of vehicles no farther than the data's farthest gap
#: (:attr:`Validation.view`), against all of the data's.
STATISTICS: tuple[tuple[str, str, str], ...] = (
    ("walking_speed", "walking speed (each track's median, tracks >= 2 s)", "m/s"),
    ("waiting_time", "waiting time at the kerb (every crossing pedestrian)", "s"),
    ("waiting_time_stood", "waiting time at the kerb (those who stood)", "s"),
    ("accepted_gap", "accepted gap t_gap (a vehicle approaching)", "s"),
    ("accepted_gap_distance", "accepted gap: the vehicle's d_front", "m"),
    ("accepted_gap_in_view", "accepted gap t_gap, vehicle within the data's view", "s"),
    ("rejected_gap", "rejected gap t_gap", "s"),
    (
        "post_encroachment_time",
        "post-encroachment time (vehicle's width as the conflict area)",
        "s",
    ),
    ("vehicle_speed", "vehicle speed entering the road, through the crossing", "m/s"),
)
#: What :func:`measure` measures (the statistics but the derived one, and the rejected
#: gaps' distances).
MEASURED: tuple[str, ...] = (
    *(key for key, _, _ in STATISTICS if key != "accepted_gap_in_view"),
    "rejected_gap_distance",
)


@dataclass(frozen=True)
class Measurements:
    """The crossing statistics of a dataset's crossing scenes, pooled over its clips."""

    values: dict[str, np.ndarray]  #: by key (:data:`MEASURED`)
    clips: int  #: clips measured
    pedestrians: int  #: pedestrian tracks read in those clips
    crossing: int  #: of them, pedestrians that crossed the road
    #: Clips whose road could not be inferred, with the reason (their walking speeds
    #: still count).
    skipped: tuple[str, ...] = ()


@dataclass(frozen=True)
class Validation:
    """A comparison of a preset with a dataset, ready to write."""

    dataset: str
    path: str
    commit: str | None  #: the clone's git commit, if it is a git clone
    preset: str
    episodes: int
    seed: int
    real: Measurements
    simulated: Measurements
    speed_grid: tuple[float, ...]  #: the preset's grid of vehicle speeds [m/s]
    d_front_grid: tuple[float, ...]  #: the preset's grid of initial distances [m]
    #: The farthest d_front of a gap in the data [m] (None without gaps): how far along
    #: the road its view reaches.
    view: float | None
    #: What the comparison covers and cannot tell, in sentences.
    notes: tuple[str, ...] = ()


def measure(
    dataset: Dataset, scenes: Sequence[str] | None = None, road: Road | None = None
) -> Measurements:
    """The crossing statistics of the clips of ``scenes`` (None: every clip).

    Each clip's road is ``road`` if given (simulated tracks), else inferred from it
    (:func:`vpi_marl.crossings.infer_road`); a clip whose road cannot be inferred is
    skipped for the crossing statistics and listed in :attr:`Measurements.skipped`.
    """
    chosen = [c for c in dataset.clips if scenes is None or c.scene in scenes]
    values: dict[str, list[float]] = {key: [] for key in MEASURED}
    speeds = walking_speeds(Dataset(dataset.name, dataset.fps, tuple(chosen)))
    values["walking_speed"] = [v for scene in speeds.values() for v in scene]
    skipped, crossing = [], 0
    fps = dataset.fps
    for clip in chosen:
        try:
            clip_road = road if road is not None else crossings.infer_road(clip)
        except ValueError as error:
            skipped.append(str(error))
            continue
        waits = crossings.waiting_times(clip, clip_road, fps)
        crossing += len(waits)
        values["waiting_time"] += waits.tolist()
        values["waiting_time_stood"] += waits[waits > 0].tolist()
        for decision in crossings.gap_decisions(clip, clip_road, fps):
            kind = "accepted_gap" if decision.accepted else "rejected_gap"
            values[kind].append(decision.gap)
            values[f"{kind}_distance"].append(decision.distance)
        values["post_encroachment_time"] += crossings.post_encroachment_times(
            clip, clip_road, fps
        ).tolist()
        values["vehicle_speed"] += crossings.vehicle_speeds(clip, clip_road).tolist()
    return Measurements(
        {key: np.array(v, dtype=float) for key, v in values.items()},
        len(chosen),
        sum(len(c.pedestrians) for c in chosen),
        crossing,
        tuple(skipped),
    )


def ks_distance(a: np.ndarray, b: np.ndarray) -> float:
    """The two-sample Kolmogorov-Smirnov distance: the largest gap between the samples' CDFs."""
    a, b = np.sort(a), np.sort(b)
    points = np.concatenate([a, b])
    cdf_a = np.searchsorted(a, points, side="right") / len(a)
    cdf_b = np.searchsorted(b, points, side="right") / len(b)
    return float(np.max(np.abs(cdf_a - cdf_b)))


def describe(values: np.ndarray) -> dict[str, float | int | None]:
    """``n``, ``mean`` and the :data:`QUANTILES` (``q10`` ...) of ``values``; None if empty."""
    out: dict[str, float | int | None] = {"n": len(values)}
    out["mean"] = float(values.mean()) if len(values) else None
    for q in QUANTILES:
        out[f"q{round(100 * q)}"] = float(np.quantile(values, q)) if len(values) else None
    return out


def validate(
    dataset: str,
    path: str | Path,
    *,
    preset: str = "paper",
    episodes: int = 200,
    seed: int = 0,
    fps: float | None = None,
) -> Validation:
    """Compare ``preset`` with the crossing scenes of the clone of ``dataset`` at ``path``.

    The simulated vehicles' speeds are drawn from the initial speeds of the vehicles
    that drive through the data's crossings (:func:`vpi_marl.crossings.vehicle_speeds`);
    the episodes last until the slowest of them has driven past the farthest start
    (plus :data:`TIME_AFTER_PASSING`). ``fps`` replaces the dataset's frame rate.

    Raises:
        ValueError: for an unknown dataset, episodes < 1, a seed that is not an integer
            >= 0, a bad path or clone, a clone
            without clips of the crossing scenes, or data without a vehicle through a
            crossing; each names what is wrong.
    """
    if dataset not in CROSSING_SCENES:
        raise ValueError(f"dataset = {dataset!r}: expected one of {sorted(CROSSING_SCENES)}")
    check_episodes(episodes)
    checked_seed(seed, optional=False)
    params = make_params(preset)
    data = read_dataset(dataset, path, fps=fps)
    scenes = CROSSING_SCENES[dataset]
    if not any(clip.scene in scenes for clip in data.clips):
        raise ValueError(
            f"path = {str(path)!r}: no clip of the scenes {list(scenes)}, where the "
            f"{dataset} pedestrians cross a vehicle's path; the crossing statistics "
            "need them"
        )
    real = measure(data, scenes)
    speeds = real.values["vehicle_speed"]
    if not len(speeds):
        raise ValueError(
            f"path = {str(path)!r}: no vehicle drives through a crossing faster than "
            f"{crossings.MOVING_SPEED} m/s; the simulation has no vehicle speed to match"
        )
    tracks, time_limit = simulate_crossings(params, speeds, data.fps, episodes, seed)
    simulated = measure(tracks.dataset, road=tracks.road)
    distances = np.concatenate(
        [real.values["accepted_gap_distance"], real.values["rejected_gap_distance"]]
    )
    result = Validation(
        dataset,
        str(path),
        _git_commit(Path(path)),
        str(preset),
        episodes,
        seed,
        real,
        simulated,
        tuple(params.speed_grid),
        tuple(params.d_front_grid),
        float(distances.max()) if len(distances) else None,
    )
    return replace(result, notes=tuple(_notes(result, time_limit)))


def simulate_crossings(
    params: Params, vehicle_speeds: np.ndarray, fps: float, episodes: int, seed: int
) -> tuple[SimulatedTracks, float]:
    """The preset's crossings on the data's vehicle speeds, as tracks, and their time limit [s].

    The speeds (clipped to [v_min, v_max]) are drawn per episode; the episodes last
    until the slowest vehicle has driven past the farthest start, plus
    :data:`TIME_AFTER_PASSING` (at least the preset's ``time_limit``).
    """
    speeds = np.clip(vehicle_speeds, params.v_min, params.v_max)
    passing = math.ceil(max(params.d_front_grid) / speeds.min() + TIME_AFTER_PASSING)
    time_limit = float(max(passing, params.time_limit))
    tracks = simulate(
        params,
        episodes=episodes,
        seed=seed,
        vehicle_speeds=speeds.tolist(),
        fps=fps,
        time_limit=time_limit,
    )
    return tracks, time_limit


def _git_commit(path: Path) -> str | None:
    """The commit of the git clone at ``path`` (short hash), or None if it is not one."""
    if not (path / ".git").exists():
        return None
    try:
        done = subprocess.run(
            ["git", "-C", str(path), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            timeout=30,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() or None


def covered_speeds(grid: Sequence[float], speeds: np.ndarray) -> list[float]:
    """The values of ``grid`` within the range of the data's ``speeds``: the speeds it checks.

    A grid speed counts as covered when it lies in [min(speeds), max(speeds)]: data at 5
    to 9 m/s covers 6 and 8 of 2, 4, ..., 10 m/s, not 2 or 4.
    """
    if not len(speeds):
        return []
    low, high = float(np.min(speeds)), float(np.max(speeds))
    return [v for v in grid if low <= v <= high]


def _notes(result: Validation, time_limit: float) -> list[str]:
    """What the comparison covers and cannot tell, in sentences."""
    speeds = result.real.values["vehicle_speed"]
    grid = result.speed_grid
    covered = covered_speeds(grid, speeds)
    missed = [v for v in grid if v not in covered]
    notes = [
        f"The data's vehicles drive through the crossings at {speeds.min():.2f} to "
        f"{speeds.max():.2f} m/s (median {np.median(speeds):.2f}, {len(speeds)} vehicles); "
        f"the simulated vehicles' speeds are drawn from these. Of the preset's grid of "
        f"speeds ({_speeds(grid)} m/s) the data's range covers "
        + (
            "all of it."
            if not missed
            else (
                f"only {_speeds(covered)} m/s: the model is not checked at {_speeds(missed)} m/s."
                if covered
                else "none: no grid speed lies within it."
            )
        ),
        f"Simulated episodes last {time_limit:g} s (the slowest vehicle from the farthest "
        f"start, plus {TIME_AFTER_PASSING:g} s), with the preset's d_front,0 grid, "
        "tau_gap and v0 distributions and its default layers (OAC drives).",
    ]
    if result.view is not None:
        notes.append(
            f"The data sees a vehicle at most {result.view:.1f} m before a pedestrian's "
            "crossing line when it measures a gap (the drone's view); the simulated "
            f"vehicles start {min(result.d_front_grid):g} to {max(result.d_front_grid):g} m "
            "away (the preset's d_front,0 grid), so their gaps can be longer. The row "
            "'within the data's view' keeps the simulated accepted gaps of vehicles at "
            f"most {result.view:.1f} m away."
        )
    for key, title, _ in STATISTICS:
        real, sim = sides(result, key)
        n_real, n_sim = len(real), len(sim)
        if min(n_real, n_sim) < MIN_SAMPLES:
            side = "data" if n_real < MIN_SAMPLES else "simulation"
            notes.append(
                f"{title}: too few values to compare (data {n_real}, simulation {n_sim}; "
                f"at least {MIN_SAMPLES} each): the {side} cannot measure it."
            )
    waits = result.real.values["waiting_time"]
    if len(waits):
        notes.append(
            f"{np.mean(waits > 0):.0%} of the data's crossing pedestrians stood at the kerb "
            f"before crossing, {np.mean(result.simulated.values['waiting_time'] > 0):.0%} "
            "of the simulated ones."
        )
    return notes


def _speeds(values: Sequence[float]) -> str:
    return ", ".join(f"{v:g}" for v in values)


def sides(result: Validation, key: str) -> tuple[np.ndarray, np.ndarray]:
    """The data's and the simulation's values of the statistic ``key``."""
    if key != "accepted_gap_in_view":
        return result.real.values[key], result.simulated.values[key]
    sim = result.simulated.values
    near = sim["accepted_gap_distance"] <= (result.view if result.view is not None else -1.0)
    return result.real.values["accepted_gap"], sim["accepted_gap"][near]


def comparison_rows(result: Validation) -> list[list[object]]:
    """One row per statistic: title, unit, then per side n, mean, median, q10, q90; KS."""
    rows: list[list[object]] = []
    for key, title, unit in STATISTICS:
        real, sim = sides(result, key)
        a, b = describe(real), describe(sim)
        comparable = min(len(real), len(sim)) >= MIN_SAMPLES
        ks = ks_distance(real, sim) if comparable else None
        rows.append([title, unit, a["n"], b["n"], a["mean"], b["mean"], a["q50"], b["q50"]])
        rows[-1] += [a["q10"], b["q10"], a["q90"], b["q90"], ks]
    return rows


#: The headers of :func:`comparison_rows`.
COMPARISON_HEADERS: tuple[str, ...] = (
    "statistic",
    "unit",
    "n data",
    "n sim",
    "mean data",
    "mean sim",
    "median data",
    "median sim",
    "q10 data",
    "q10 sim",
    "q90 data",
    "q90 sim",
    "KS distance",
)


def out_problem(out: str | Path) -> str | None:
    """Why :func:`write_report` cannot make ``out`` a directory, or None if it can.

    It can when ``out`` and its parents are directories or do not exist yet; a file in
    their place is the problem (a caller checks before simulating, not after).
    """
    directory = Path(out)
    for path in (directory, *directory.parents):
        if path.exists() and not path.is_dir():
            return f"{str(path)!r} is a file; expected a directory (existing or not) to write in"
    return None


def write_report(result: Validation, out: str | Path) -> list[Path]:
    """Write ``out/validation.md`` and its figures; returns the files written.

    Raises:
        ValueError: when ``out`` or one of its parents is a file (:func:`out_problem`).
    """
    problem = out_problem(out)
    if problem is not None:
        raise ValueError(f"out = {str(out)!r}: {problem}")
    directory = Path(out)
    directory.mkdir(parents=True, exist_ok=True)
    figures = [
        _figure(result, directory / f"{key}.png", key, title, unit)
        for key, title, unit in STATISTICS
    ]
    report = directory / "validation.md"
    report.write_text(_markdown(result, [f.name for f in figures]))
    return [report, *figures]


def _figure(result: Validation, file: Path, key: str, title: str, unit: str) -> Path:
    """Both sides' histograms of one statistic (densities, shared bins) in one figure."""
    figure = Figure(figsize=(6.4, 4.0))
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    real, sim = sides(result, key)
    both = np.concatenate([real, sim])
    if len(both):
        low, high = float(both.min()), float(both.max())
        bins = np.linspace(low, high if high > low else low + 1.0, 31).tolist()
        for values, label, colour in (
            (real, "data", "tab:blue"),
            (sim, "simulation", "tab:orange"),
        ):
            if len(values):
                axes.hist(
                    values,
                    bins=bins,
                    density=True,
                    alpha=0.5,
                    color=colour,
                    label=f"{label} (n = {len(values)})",
                )
        axes.legend()
    else:
        axes.text(
            0.5, 0.5, "no values on either side", ha="center", va="center", transform=axes.transAxes
        )
    axes.set_xlabel(f"{title} [{unit}]")
    axes.set_ylabel("density")
    axes.set_title(f"{result.dataset} vs {result.preset}")
    figure.tight_layout()
    figure.savefig(file, dpi=100)
    return file


def _cell(value: object) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.2f}"
    return str(value)


def _markdown(result: Validation, figures: Sequence[str]) -> str:
    real = result.real
    preset = result.preset if result.preset in PRESETS else f"the preset file {result.preset}"
    lines = [
        f"# {result.dataset.upper()} vs the model ({result.preset})",
        "",
        f"- Data: the {result.dataset} dataset (arXiv 1902.00487, not redistributed) at "
        f"`{result.path}`"
        + (f", git commit `{result.commit}`" if result.commit else ", not a git clone")
        + ".",
        f"- Scenes measured: {', '.join(CROSSING_SCENES[result.dataset])}: {real.clips} clips, "
        f"{real.pedestrians} pedestrian tracks, {real.crossing} of them crossing a road.",
        f"- Model: {preset}, {result.episodes} episodes, seed {result.seed}: "
        f"{result.simulated.crossing} simulated pedestrians crossed.",
        "- The same code measures both sides (vpi_marl.crossings; definitions in the "
        "project's docs/validation.md).",
        "",
        "| " + " | ".join(COMPARISON_HEADERS) + " |",
        "|" + "---|" * len(COMPARISON_HEADERS),
    ]
    rows = comparison_rows(result)
    lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in rows]
    if any(row[-1] is None for row in rows):
        lines += ["", f"KS distance -: fewer than {MIN_SAMPLES} values on a side (see the notes)."]
    lines += ["", "## Notes", ""]
    lines += [f"- {note}" for note in result.notes]
    if real.skipped:
        lines += ["", "Clips without a road (their walking speeds still count):", ""]
        lines += [f"- {reason}" for reason in real.skipped]
    lines += ["", "## Figures", ""]
    lines += [f"![{name}]({name})" for name in figures]
    return "\n".join(lines) + "\n"
