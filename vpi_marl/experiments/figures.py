"""The paper's figures as PNG files (matplotlib, Agg backend; pyplot is not used).

* :func:`quantitative_figures`: the quantitative figure (paper Fig. 5) for every
  d_front,0 in a results table: a 3 x n_speeds grid of minimum distance [m], mean speed
  [m/s] and max |a| [m/s^2] against the pedestrian's tau_gap [s], one marker series per
  condition, collision episodes drawn as separate ``<CONDITION>-C`` series.
* :func:`qualitative_figures`: the paper's example episode (Figs. 3-4) of one condition
  (its layers): scene snapshots with the predicted pedestrian positions, and the time
  evolution of the vehicle's position, speed and control and the pedestrian's crossing
  distance, speed, phase and gap estimate.
* :func:`episode_evolution_figure`: that time evolution for any recorded episode
  (``vpi-marl episode --plot``).

Figures are built on :class:`matplotlib.figure.Figure` with an explicit Agg canvas, so
nothing touches pyplot's global state and the functions are safe in worker processes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from vpi_marl.experiments.config import condition_label, order_conditions
from vpi_marl.kinds import DEFAULT_LAYERS, KIND_NAMES
from vpi_marl.params import Params, make_params
from vpi_marl.phases import Phase
from vpi_marl.rendering import VIEW_X, Renderer
from vpi_marl.runner import EpisodeResult, run_episode
from vpi_marl.scenario import QUALITATIVE_SCENARIO, Scenario
from vpi_marl.simulation import Simulation
from vpi_marl.specs import SpecLike

#: The quantitative figure's rows: (column, axis label).
QUANTITATIVE_METRICS: tuple[tuple[str, str], ...] = (
    ("min_distance", "min distance [m]"),
    ("mean_speed", "mean speed [m/s]"),
    ("max_abs_accel", "max |a| [m/s$^2$]"),
)

#: Default snapshot times of the qualitative scene figure [s].
SNAPSHOT_TIMES: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 4.5, 6.0)

#: The gap estimate is plotted clipped to [GAP_PLOT_MIN, max(GAP_PLOT_MAX, 2 tau_gap)] [s].
GAP_PLOT_MIN = -5.0
GAP_PLOT_MAX = 10.0

_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink")
_MARKERS = ("o", "s", "^", "D", "v", "P")
_DPI = 100


def quantitative_figure_name(d_front: float) -> str:
    """The file name of the quantitative figure of ``d_front`` [m]."""
    return f"quantitative_dfront_{float(d_front):g}.png"


def qualitative_figure_names(preset: str | Params, condition: str) -> tuple[str, str]:
    """The file names of a condition's qualitative (scene, evolution) figures."""
    label = preset if isinstance(preset, str) else "custom"
    return (
        f"qualitative_{label}_{condition}_scene.png",
        f"qualitative_{label}_{condition}_evolution.png",
    )


def _new_figure(width: float, height: float) -> Figure:
    figure = Figure(figsize=(width, height), dpi=_DPI)
    FigureCanvasAgg(figure)
    return figure


def _save(figure: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, format="png", dpi=_DPI)
    return path


def _number(value: Any) -> float | None:
    """``value`` as a finite float, or None (NULL, NaN or infinite)."""
    if value is None or isinstance(value, str):
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def _valid(rows: Iterable[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [row for row in rows if row.get("error") is None]


def quantitative_figures(
    rows: Iterable[Mapping[str, Any]], out_dir: str | Path, order: Sequence[str] = ()
) -> list[Path]:
    """Write the paper's quantitative figure for every d_front,0 in ``rows``.

    Failed episodes (``error`` not NULL) are left out (their number is in the title);
    so are points whose tau_gap or metric is NULL or not finite. The conditions' series
    come in ``order`` (the run's), then as :func:`~vpi_marl.experiments.config.order_conditions`
    puts the others.

    Returns:
        The written files, one per d_front,0 in increasing order
        (:func:`quantitative_figure_name`); empty if no episode succeeded.
    """
    rows = list(rows)
    valid = _valid(rows)
    out = Path(out_dir)
    paths = []
    for d_front in sorted({float(row["d_front"]) for row in valid}):
        cell = [row for row in valid if float(row["d_front"]) == d_front]
        failed = sum(
            1 for row in rows if row.get("error") is not None and float(row["d_front"]) == d_front
        )
        paths.append(_quantitative_figure(d_front, cell, failed, out, order))
    return paths


def _quantitative_figure(
    d_front: float,
    rows: list[Mapping[str, Any]],
    failed: int,
    out_dir: Path,
    order: Sequence[str],
) -> Path:
    speeds = sorted({float(row["speed"]) for row in rows})
    conditions = order_conditions((str(row["condition"]) for row in rows), order)
    figure = _new_figure(3.0 * len(speeds) + 1.0, 8.0)
    axes = figure.subplots(len(QUANTITATIVE_METRICS), len(speeds), squeeze=False, sharex="col")
    handles: dict[str, Any] = {}
    for column, speed in enumerate(speeds):
        at_speed = [row for row in rows if float(row["speed"]) == speed]
        for line, (metric, label) in enumerate(QUANTITATIVE_METRICS):
            ax: Axes = axes[line][column]
            for index, condition in enumerate(conditions):
                colour = _COLOURS[index % len(_COLOURS)]
                name = condition_label(condition)
                ours = [row for row in at_speed if row["condition"] == condition]
                for collided in (False, True):
                    points = [
                        (x, y)
                        for row in ours
                        if bool(row.get("collided")) is collided
                        and (x := _number(row.get("gap_threshold"))) is not None
                        and (y := _number(row.get(metric))) is not None
                    ]
                    if not points:
                        continue
                    xs, ys = zip(*points, strict=True)
                    series = f"{name}-C" if collided else name
                    if collided:
                        handles[series] = ax.scatter(
                            xs,
                            ys,
                            s=42,
                            marker="X",
                            color=colour,
                            edgecolors="red",
                            linewidths=1.0,
                            label=series,
                            zorder=3,
                        )
                    else:
                        handles[series] = ax.scatter(
                            xs,
                            ys,
                            s=10,
                            marker=_MARKERS[index % len(_MARKERS)],
                            color=colour,
                            edgecolors="none",
                            alpha=0.6,
                            label=series,
                            zorder=2,
                        )
            ax.grid(True, alpha=0.3)
            if line == 0:
                ax.set_title(f"speed = {speed:g} m/s")
            if line == len(QUANTITATIVE_METRICS) - 1:
                ax.set_xlabel(r"$\tau_{gap}$ [s]")
            if column == 0:
                ax.set_ylabel(label)
    title = f"$d_{{front,0}}$ = {d_front:g} m: {len(rows)} episodes"
    if failed:
        title += f" ({failed} failed, not shown)"
    figure.suptitle(title)
    if handles:
        order = sorted(handles, key=lambda s: (s.endswith("-C"), list(handles).index(s)))
        figure.legend(
            [handles[s] for s in order], order, loc="lower center", ncol=len(order), frameon=False
        )
    width = 3.0 * len(speeds) + 1.0
    figure.subplots_adjust(
        left=0.8 / width, right=1.0 - 0.15 / width, top=0.91, bottom=0.12, hspace=0.12, wspace=0.25
    )
    return _save(figure, out_dir / quantitative_figure_name(d_front))


@dataclass
class Snapshot:
    """One rendered moment of the qualitative episode."""

    t: float  #: time [s]
    ped_state: str  #: the pedestrian's phase (:attr:`vpi_marl.phases.Phase.label`)
    frame: np.ndarray  #: the uint8 scene (:meth:`Renderer.scene`), predicted positions included
    prediction: np.ndarray  #: ``sim.track.predicted()`` at that moment


@dataclass
class QualitativeEpisode:
    """The simulated example episode: what the qualitative figures draw."""

    params: Params
    layers: dict[str, str]  #: every kind's layer, as the metrics name it (``<kind>_layer``)
    scenario: Scenario
    metrics: dict[str, Any]  #: :meth:`Simulation.metrics`, as in ``run_episode``
    trajectory: list[dict[str, Any]]  #: the per-step rows, as in ``run_episode``
    snapshots: list[Snapshot]
    renderer: Renderer


def simulate_qualitative(
    preset: str | Params,
    layers: Mapping[str, SpecLike] | None = None,
    options: Mapping[str, Any] | None = None,
    *,
    snapshot_times: Sequence[float] = SNAPSHOT_TIMES,
    seed: int | None = 0,
) -> QualitativeEpisode:
    """Run one episode with :func:`vpi_marl.run_episode`, rendering snapshots.

    The episode (``layers`` by kind, the defaults for the kinds not given) is recorded,
    and at each of ``snapshot_times`` (rounded to the nearest step; times after the end
    of the episode are dropped, and a collision adds its final moment) its scene is
    drawn by :meth:`~vpi_marl.rendering.Renderer.scene` together with
    ``sim.track.predicted()`` (the prediction the controller uses in the next step).

    Raises:
        ValueError: for unknown names, bad specs, invalid options, or a layer that takes
            RL actions.
    """
    params = make_params(preset)
    renderer = Renderer(params)
    wanted = {round(t / params.dt) for t in snapshot_times if t >= 0.0}
    snapshots: list[Snapshot] = []

    def snapshot(sim: Simulation) -> None:
        if sim.collided or sim.world.k in wanted:
            prediction = sim.track.predicted().copy()
            frame = renderer.scene(sim.world, prediction)
            snapshots.append(Snapshot(sim.world.t, sim.phase.label, frame, prediction))

    result = run_episode(
        params,
        seed=seed,
        options=dict(QUALITATIVE_SCENARIO if options is None else options),
        record=True,
        on_step=snapshot,
        **dict(layers or {}),
    )
    assert result.trajectory is not None
    m = result.metrics
    scenario = Scenario(
        m["d_front"], m["vehicle_speed"], m["gap_threshold"], m["ped_desired_speed"]
    )
    names = {kind: str(m[f"{kind}_layer"]) for kind in KIND_NAMES}
    return QualitativeEpisode(params, names, scenario, m, result.trajectory, snapshots, renderer)


def qualitative_figures(
    preset: str | Params,
    name: str,
    out_dir: str | Path,
    layers: Mapping[str, SpecLike] | None = None,
    options: Mapping[str, Any] | None = None,
    *,
    overrides: Mapping[str, Any] | None = None,
    snapshot_times: Sequence[float] = SNAPSHOT_TIMES,
    seed: int | None = 0,
) -> list[Path]:
    """Simulate the paper's example episode of a condition and write its two figures.

    The episode is :func:`simulate_qualitative`'s; the figures are (a) the scene at each
    snapshot (vehicle, pedestrian, destination and the predicted positions, as in the
    paper's Fig. 3) and (b) the time evolution (Fig. 4): the vehicle's position, speed
    and control, the pedestrian's crossing distance (y), speed, phase and gap estimate
    (clipped to [:data:`GAP_PLOT_MIN`, max(:data:`GAP_PLOT_MAX`, 2 tau_gap)]). The titles
    name the condition and its layers that are not the defaults.

    Args:
        preset: "paper", "reference", or a :class:`~vpi_marl.params.Params`.
        name: the condition's name (in the titles and the file names).
        out_dir: where the PNG files go (created if needed).
        layers: the condition's layer specs by kind (e.g. ``{"vehicle": "mpc"}``); the
            kinds not given take their defaults.
        options: the scenario (see :func:`vpi_marl.run_episode`); default
            :data:`vpi_marl.scenario.QUALITATIVE_SCENARIO` (d_front,0 = 16.5 m, 10 m/s,
            tau_gap = 4.27 s, v0 = 1.59 m/s).
        overrides: model parameters by name, applied to ``preset``.
        snapshot_times: times of the scene snapshots [s].
        seed: seeds the draw of whatever ``options`` leaves free.

    Returns:
        ``[scene, evolution]`` (file names from :func:`qualitative_figure_names`).

    Raises:
        ValueError: for unknown names, bad specs, invalid options, or a layer that takes
            RL actions.
    """
    episode = simulate_qualitative(
        make_params(preset, **dict(overrides or {})),
        layers,
        options,
        snapshot_times=snapshot_times,
        seed=seed,
    )
    scenario = episode.scenario
    title = _title(
        name,
        scenario.d_front,
        scenario.vehicle_speed,
        scenario.gap_threshold,
        scenario.ped_desired_speed,
    )
    changed = [  # the layers that are not the defaults, unless the name says it
        f"{kind} {label}"
        for kind, label in episode.layers.items()
        if label != DEFAULT_LAYERS[kind] and not (kind == "vehicle" and label == name)
    ]
    if changed:
        title += "\n" + "; ".join(changed)
    out = Path(out_dir)
    scene_name, evolution_name = qualitative_figure_names(preset, name)
    scene = _scene_figure(episode.renderer, episode.snapshots, title, out / scene_name)
    evolution = _evolution_figure(
        episode.trajectory, scenario.gap_threshold, episode.metrics, title, out / evolution_name
    )
    return [scene, evolution]


def _title(name: str, d_front: float, speed: float, gap_threshold: float, v0: float) -> str:
    return (
        f"{condition_label(name)}: $d_{{front,0}}$ = {d_front:g} m, "
        f"speed = {speed:g} m/s, $\\tau_{{gap}}$ = {gap_threshold:.2f} s, "
        f"$v_0$ = {v0:.2f} m/s"
    )


def episode_evolution_figure(result: EpisodeResult, path: str | Path) -> Path:
    """Write the state-evolution figure (the paper's Fig. 4) of a recorded episode.

    The same figure as :func:`qualitative_figures`' second one, for any episode of
    :func:`vpi_marl.run_episode` run with ``record=True`` (any built-in or registered
    controller and pedestrian layer).

    Raises:
        ValueError: if the episode was run without ``record=True``.
    """
    if result.trajectory is None:
        raise ValueError("this episode was run with record=False: no trajectory to plot")
    m = result.metrics
    title = _title(
        str(m["vehicle_layer"]),
        float(m["d_front"]),
        float(m["vehicle_speed"]),
        float(m["gap_threshold"]),
        float(m["ped_desired_speed"]),
    )
    if m.get("pedestrian_layer", "social_force") != "social_force":
        title = f"pedestrian {m['pedestrian_layer']}, vehicle {title}"
    return _evolution_figure(result.trajectory, float(m["gap_threshold"]), m, title, Path(path))


def _scene_figure(renderer: Renderer, snapshots: list[Snapshot], title: str, path: Path) -> Path:
    count = max(len(snapshots), 1)
    aspect = (renderer.y_high - renderer.y_low) / (VIEW_X[1] - VIEW_X[0])
    panel = 8.0 * aspect + 0.45  # inches per snapshot: the image and its title
    header = 0.375 * (title.count("\n") + 2)  # inches: the title's lines and the legend
    height = panel * count + header + 0.35
    figure = _new_figure(9.0, height)
    axes = figure.subplots(count, 1, squeeze=False, sharex=True)
    for ax_row, shot in zip(axes, snapshots, strict=False):
        ax: Axes = ax_row[0]
        ax.imshow(
            shot.frame,
            extent=(VIEW_X[0], VIEW_X[1], renderer.y_low, renderer.y_high),
            interpolation="nearest",
        )
        ax.set_title(f"t = {shot.t:.1f} s, pedestrian: {shot.ped_state}", fontsize=9, pad=3)
        ax.set_ylabel("y [m]", fontsize=8)
        ax.tick_params(labelsize=8)
    axes[-1][0].set_xlabel("x [m]", fontsize=8)
    figure.suptitle(
        f"{title}\nvehicle: yellow box; pedestrian: red circle; destination: blue x; "
        "predicted positions: purple (lighter = later)",
        fontsize=9,
    )
    figure.subplots_adjust(
        left=0.08, right=0.98, top=1.0 - header / height, bottom=0.45 / height, hspace=0.45
    )
    return _save(figure, path)


def _evolution_figure(
    trajectory: list[dict[str, Any]],
    gap_threshold: float,
    metrics: Mapping[str, Any],
    title: str,
    path: Path,
) -> Path:
    t = np.array([row["t"] for row in trajectory], dtype=float)
    ped = np.array([row["ped"] for row in trajectory], dtype=float).reshape(-1, 4)
    veh = np.array([row["veh"] for row in trajectory], dtype=float).reshape(-1, 2)
    u = np.array([row["u"] for row in trajectory], dtype=float)
    labels = [phase.label for phase in Phase]
    states = [labels.index(s) if s in labels else -1 for s in _states(trajectory)]
    gap_high = max(GAP_PLOT_MAX, 2.0 * gap_threshold)
    gap = np.array([row["gap"] for row in trajectory], dtype=float)
    gap = np.clip(gap, GAP_PLOT_MIN, gap_high)
    figure = _new_figure(10.0, 9.0)
    axes = figure.subplots(4, 2, sharex=True)
    panels: list[tuple[Axes, np.ndarray, str]] = [
        (axes[0][0], veh[:, 0], "vehicle: position s [m]"),
        (axes[1][0], veh[:, 1], "vehicle: speed [m/s]"),
        (axes[2][0], u, "vehicle: control u [m/s$^2$]"),
        (axes[0][1], ped[:, 1], "pedestrian: crossing distance y [m]"),
        (axes[1][1], np.hypot(ped[:, 2], ped[:, 3]), "pedestrian: speed [m/s]"),
        (
            axes[3][1],
            gap,
            f"pedestrian: gap estimate $t_{{gap}}$ [s], clipped to "
            f"[{GAP_PLOT_MIN:g}, {gap_high:g}]",
        ),
    ]
    for ax, values, label in panels:
        ax.plot(t, values, color="tab:blue", linewidth=1.2)
        ax.set_title(label, fontsize=9, pad=3)
    state_ax: Axes = axes[2][1]
    state_ax.step(t, states, where="post", color="tab:red", linewidth=1.2)
    state_ax.set_yticks(range(len(labels)), labels)
    state_ax.set_ylim(-0.5, len(labels) - 0.5)
    state_ax.set_title("pedestrian: state", fontsize=9, pad=3)
    gap_ax: Axes = axes[3][1]
    gap_ax.axhline(gap_threshold, color="black", linestyle="--", linewidth=0.8)
    gap_ax.annotate(
        f"$\\tau_{{gap}}$ = {gap_threshold:.2f} s",
        (0.02, gap_threshold),
        xycoords=("axes fraction", "data"),
        fontsize=8,
        va="bottom",
    )
    start = metrics.get("crossing_start_time")
    text_ax: Axes = axes[3][0]
    for ax_row in axes:
        for ax in ax_row:
            if ax is text_ax:
                continue
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=8)
            if start is not None:
                ax.axvline(float(start), color="grey", linestyle=":", linewidth=0.9)
    text_ax.axis("off")
    text_ax.text(
        0.0,
        0.95,
        _summary_text(metrics),
        transform=text_ax.transAxes,
        fontsize=8,
        va="top",
        family="monospace",
    )
    axes[3][1].set_xlabel("t [s]", fontsize=8)
    axes[2][0].set_xlabel("t [s]", fontsize=8)
    axes[2][0].xaxis.set_tick_params(labelbottom=True)
    figure.suptitle(title, fontsize=10)
    top = 0.92 - 0.025 * title.count("\n")  # room for every line of the title
    figure.subplots_adjust(left=0.07, right=0.98, top=top, bottom=0.06, hspace=0.45, wspace=0.2)
    return _save(figure, path)


def _states(trajectory: list[dict[str, Any]]) -> list[str]:
    return [str(row["ped_state"]) for row in trajectory]


def _summary_text(metrics: Mapping[str, Any]) -> str:
    def show(key: str, unit: str) -> str:
        value = metrics.get(key)
        text = "-" if value is None else f"{float(value):.2f}".replace("-0.00", "0.00")
        return f"{key:<20} {text} {unit}"

    lines = [
        f"{'collided':<20} {'yes' if metrics.get('collided') else 'no'}",
        show("crossing_start_time", "s"),
        show("min_distance", "m"),
        show("mean_speed", "m/s"),
        show("max_abs_accel", "m/s^2"),
        show("min_vehicle_speed", "m/s"),
        "",
        "dotted line: the pedestrian starts crossing",
    ]
    return "\n".join(lines)
