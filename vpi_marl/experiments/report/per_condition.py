"""The report's per-condition section: one row per (d_front,0, speed, condition)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from vpi_marl.experiments.config import condition_label, order_conditions
from vpi_marl.experiments.report.common import (
    Row,
    collided,
    fmt,
    mean,
    pct,
    rate,
    std,
    table,
    valid_rows,
    values,
)

#: The metrics summarised per condition: (column, heading in the report's table).
SUMMARY_METRICS: tuple[tuple[str, str], ...] = (
    ("min_distance", "min distance [m]"),
    ("mean_speed", "mean speed [m/s]"),
    ("efficiency", "efficiency"),
    ("time_over_speed", "over speed [s]"),
    ("max_abs_accel", "max \\|a\\| [m/s^2]"),
    ("waiting_time", "waiting [s]"),
    ("accepted_gap", "accepted gap [s]"),
    ("crossing_duration", "crossing [s]"),
    ("post_encroachment_time", "PET [s]"),
    ("mpc_infeasible_steps", "MPC fallback steps"),
)


def summarise(rows: Iterable[Row], order: Sequence[str] = ()) -> list[dict[str, Any]]:
    """One dict per (d_front, speed, condition), sorted (conditions in ``order`` first).

    Keys: d_front, speed, condition, episodes (stored rows, failures included),
    failures, valid, collisions, collision_rate, yield_pedestrian, yield_vehicle,
    yield_collision, yield_none (shares of the valid episodes that record who yielded;
    None when none does, as in crowds), and for every metric of :data:`SUMMARY_METRICS`
    ``<metric>_mean``, ``<metric>_std`` and ``<metric>_n``.
    """
    groups: dict[tuple[float, float, str], list[Row]] = {}
    for row in rows:
        key = (float(row["d_front"]), float(row["speed"]), str(row["condition"]))
        groups.setdefault(key, []).append(row)
    rank = {name: i for i, name in enumerate(order_conditions((c for _, _, c in groups), order))}
    out = []
    for key in sorted(groups, key=lambda k: (k[0], k[1], rank[k[2]])):
        d_front, speed, condition = key
        group = groups[key]
        valid = valid_rows(group)
        summary: dict[str, Any] = {
            "d_front": d_front,
            "speed": speed,
            "condition": condition,
            "episodes": len(group),
            "failures": len(group) - len(valid),
            "valid": len(valid),
            "collisions": sum(1 for row in valid if collided(row)),
            "collision_rate": rate(valid, collided),
        }
        known = [row for row in valid if row.get("yielded") is not None]  # crowds: none
        for outcome in ("pedestrian", "vehicle", "collision", "none"):
            count = sum(1 for row in known if row["yielded"] == outcome)
            summary[f"yield_{outcome}"] = count / len(known) if known else None
        for column, _ in SUMMARY_METRICS:
            found = values(valid, column)
            summary[f"{column}_mean"] = mean(found)
            summary[f"{column}_std"] = std(found)
            summary[f"{column}_n"] = len(found)
        out.append(summary)
    return out


def spread(summary: Mapping[str, Any], column: str) -> str:
    """``mean ± std`` of a summarised metric (the mean alone for one value, ``-`` for none)."""
    centre, deviation = summary[f"{column}_mean"], summary[f"{column}_std"]
    if centre is None:
        return "-"
    return fmt(centre) if deviation is None else f"{fmt(centre)} ± {fmt(deviation)}"


def section(rows: Sequence[Row], order: Sequence[str] = ()) -> list[str]:
    """Markdown lines: the :func:`summarise` table."""
    lines = ["## Per condition", ""]
    lines.append(
        "Shares and rates are over the episodes that ran; metrics are mean ± sample "
        "standard deviation over the episodes where the metric is defined."
    )
    lines.append("")
    headers = [
        "d_front,0 [m]",
        "speed [m/s]",
        "condition",
        "episodes",
        "failed",
        "collision rate",
        "pedestrian yields",
        "vehicle yields",
        *(heading for _, heading in SUMMARY_METRICS),
    ]
    table_rows = [
        [
            f"{s['d_front']:g}",
            f"{s['speed']:g}",
            condition_label(s["condition"]),
            s["episodes"],
            s["failures"],
            pct(s["collision_rate"]),
            pct(s["yield_pedestrian"]),
            pct(s["yield_vehicle"]),
            *(spread(s, column) for column, _ in SUMMARY_METRICS),
        ]
        for s in summarise(rows, order)
    ]
    lines += table(headers, table_rows) if table_rows else ["No episodes."]
    return [*lines, ""]
