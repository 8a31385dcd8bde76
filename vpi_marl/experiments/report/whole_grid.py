"""The report's whole-grid section: one row per condition over every episode of the grid."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from vpi_marl.experiments.config import condition_label, order_conditions
from vpi_marl.experiments.report.common import (
    Row,
    collided,
    fmt,
    metric_mean,
    pct,
    rate,
    table,
    valid_rows,
)

#: The keys of :func:`overall_summary` with their headings, in order (the report's table
#: and ``vpi-marl evaluate``'s).
OVERALL_COLUMNS: tuple[tuple[str, str], ...] = (
    ("condition", "condition"),
    ("episodes", "episodes"),
    ("collision_rate", "collision rate"),
    ("mean_speed", "mean speed [m/s]"),
    ("efficiency", "efficiency"),
    ("max_abs_accel", "max |a| [m/s^2]"),
    ("waiting_time", "waiting [s]"),
    ("accepted_gap", "accepted gap [s]"),
)


def overall_summary(rows: Iterable[Row], order: Sequence[str] = ()) -> list[dict[str, Any]]:
    """One dict per condition over the whole grid (conditions in ``order`` first).

    Keys: condition, episodes (that ran), collision_rate, and the means of mean_speed,
    efficiency, max_abs_accel, waiting_time and accepted_gap (None where undefined).
    """
    valid = valid_rows(rows)
    out = []
    for name in order_conditions((str(row["condition"]) for row in valid), order):
        ours = [row for row in valid if row["condition"] == name]
        out.append(
            {
                "condition": name,
                "episodes": len(ours),
                "collision_rate": rate(ours, collided),
                "mean_speed": metric_mean(ours, "mean_speed"),
                "efficiency": metric_mean(ours, "efficiency"),
                "max_abs_accel": metric_mean(ours, "max_abs_accel"),
                "waiting_time": metric_mean(ours, "waiting_time"),
                "accepted_gap": metric_mean(ours, "accepted_gap"),
            }
        )
    return out


def section(rows: Sequence[Row], order: Sequence[str] = ()) -> list[str]:
    """Markdown lines: the :func:`overall_summary` table."""
    lines = ["## Per condition, whole grid", ""]
    lines += table(
        [heading.replace("|", "\\|") for _, heading in OVERALL_COLUMNS],
        [
            [
                condition_label(s["condition"]),
                s["episodes"],
                pct(s["collision_rate"]),
                fmt(s["mean_speed"]),
                fmt(s["efficiency"]),
                fmt(s["max_abs_accel"]),
                fmt(s["waiting_time"]),
                fmt(s["accepted_gap"]),
            ]
            for s in overall_summary(rows, order)
        ],
    )
    return [*lines, ""]
