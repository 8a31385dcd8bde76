"""The Euro NCAP report: a table per test, the scores, and a chart per test.

Scores are an approximation of the protocol's (:mod:`vpi_marl.ncap.protocol`): the
mean colour factor over a test's speeds, and over the tests.
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Sequence
from pathlib import Path

from vpi_marl.ncap.protocol import PROTOCOL_NAMES
from vpi_marl.ncap.run import TestPoint

#: Matplotlib colours of the bands.
BAND_COLOURS = {
    "green": "#2e9d3a",
    "yellow": "#f2d024",
    "orange": "#f28e1c",
    "brown": "#8c5a2b",
    "red": "#d62728",
    "failed": "#7f7f7f",
}
APPROXIMATION = (
    "Scores approximate the protocol's: a point scores 1 (avoided, green), 0.75 (speed "
    "reduction >= 75 %, yellow), 0.5 (>= 50 %, orange), 0.25 (>= 25 %, brown) or 0 (red); "
    "a test's score is the mean over its speeds, uniform weights (the VRU assessment "
    "protocol's per-speed points are not applied)."
)


def test_names(points: Sequence[TestPoint]) -> list[str]:
    """The tests of ``points``, in order of first appearance."""
    return list(dict.fromkeys(point.test for point in points))


def avoided(points: Sequence[TestPoint]) -> int:
    """How many of ``points`` ran and did not collide."""
    return sum(not point.collided and point.error is None for point in points)


def scores(points: Sequence[TestPoint]) -> dict[str, float]:
    """Each test's score (mean factor over its points; NaN if one failed) and ``"all"``."""
    out = {}
    for name in test_names(points):
        values = [point.score for point in points if point.test == name]
        out[name] = math.fsum(values) / len(values)
    out["all"] = math.fsum(out.values()) / len(out) if out else math.nan
    return out


def markdown(points: Sequence[TestPoint], vehicle: str, protocol: str) -> str:
    """The report: the scores, then one table per test."""
    summary = scores(points)
    lines = [
        f"# Euro NCAP pedestrian tests: vehicle {vehicle}",
        "",
        f"An approximation of the {PROTOCOL_NAMES[protocol]}. {APPROXIMATION}",
        "",
        "| test | points | avoided | score |",
        "|---|---|---|---|",
    ]
    for name in test_names(points):
        mine = [point for point in points if point.test == name]
        lines.append(f"| {name} | {len(mine)} | {avoided(mine)} | {summary[name]:.2f} |")
    lines += [f"| all | {len(points)} | | {summary['all']:.2f} |", ""]
    for name in test_names(points):
        lines += [
            f"## {name}",
            "",
            "| speed [km/h] | outcome | impact speed [km/h] | speed reduction [km/h] | colour "
            "| min distance [m] | max \\|a\\| [m/s^2] |",
            "|---|---|---|---|---|---|---|",
        ]
        for point in (point for point in points if point.test == name):
            outcome = (
                f"failed: {point.error}"
                if point.error
                else ("impact" if point.collided else "avoided")
            )
            lines.append(
                f"| {point.speed_kmh:g} | {outcome} | {point.impact_speed_kmh:.1f} | "
                f"{point.speed_reduction_kmh:.1f} | {point.colour} | {point.min_distance:.2f} | "
                f"{point.max_abs_accel:.2f} |"
            )
        lines.append("")
    return "\n".join(lines)


def write_csv(points: Sequence[TestPoint], path: Path) -> None:
    """One row per test point."""
    rows = [point.as_row() for point in points]
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(TestPoint.__dataclass_fields__))
        writer.writeheader()
        writer.writerows(rows)


def charts(points: Sequence[TestPoint], out: Path, vehicle: str) -> list[Path]:
    """One chart per test: the impact speed at each test speed, coloured by band.

    Avoided points stand at 0 with a green marker; the diagonal is no braking at all.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for name in test_names(points):
        mine = [point for point in points if point.test == name]
        speeds = [point.speed_kmh for point in mine]
        impacts = [0.0 if math.isnan(p.impact_speed_kmh) else p.impact_speed_kmh for p in mine]
        figure, axes = plt.subplots(figsize=(6.0, 3.6))
        width = 0.8 * min((b - a for a, b in itertools.pairwise(speeds)), default=5.0)
        axes.bar(speeds, impacts, width=width, color=[BAND_COLOURS[p.colour] for p in mine])
        avoided_speeds = [p.speed_kmh for p in mine if not p.collided and p.error is None]
        axes.scatter(avoided_speeds, [0.0] * len(avoided_speeds), marker="^", s=60, zorder=3,
                     color=BAND_COLOURS["green"], label="avoided")  # fmt: skip
        top = max(*speeds, *impacts) + 5.0  # an accelerating vehicle hits faster
        axes.plot([0.0, top], [0.0, top], color="0.6", linestyle="--", label="no braking")
        axes.set(
            xlim=(0.0, top),
            ylim=(0.0, top),
            xlabel="test speed [km/h]",
            ylabel="impact speed [km/h]",
            title=f"{name}: vehicle {vehicle}",
        )
        axes.legend(loc="upper left", fontsize=8)
        figure.tight_layout()
        path = out / f"ncap_{name}.png"
        figure.savefig(path, dpi=110)
        plt.close(figure)
        paths.append(path)
    return paths
