"""The report's road-user section: crowd conditions' per-agent metrics, aggregated.

A crowd episode stores one ``agents`` row per pedestrian and vehicle
(:data:`vpi_marl.experiments.store.AGENT_COLUMNS`). This section aggregates them per
condition over the whole grid, every road user counting once
(:func:`vpi_marl.crowd.summary.summarise_agents`: waiting times, accepted gaps per
lane, PETs, distances, the vehicles' speeds and efficiency), then a few of them per
grid cell. Road users of failed episodes are not stored, so none is counted.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from vpi_marl.crowd.summary import summarise_agents
from vpi_marl.experiments.config import condition_label, order_conditions
from vpi_marl.experiments.report.common import fmt, table

#: The per-cell table's metrics: (summary key, heading).
CELL_METRICS: tuple[tuple[str, str], ...] = (
    ("pedestrians across [%]", "across [%]"),
    ("waiting time, mean [s]", "waiting [s]"),
    ("waited on a lane line [%]", "waited on a lane line [%]"),
    ("PET, median [s]", "PET, median [s]"),
    ("PET under 1 s [%]", "PET < 1 s [%]"),
    ("vehicle efficiency, mean", "vehicle efficiency"),
)


def _summaries(agents: Sequence[Mapping[str, Any]], key: Any) -> dict[Any, dict[str, Any]]:
    """:func:`summarise_agents` per value of ``key(agent)``."""
    groups: dict[Any, tuple[list[Mapping[str, Any]], list[Mapping[str, Any]]]] = {}
    for agent in agents:
        pedestrians, vehicles = groups.setdefault(key(agent), ([], []))
        (pedestrians if agent["role"] == "pedestrian" else vehicles).append(agent)
    return {group: summarise_agents(*found) for group, found in groups.items()}


def _shown(value: Any) -> str:
    return str(value) if isinstance(value, int) else fmt(value)


def section(agents: Sequence[Mapping[str, Any]], order: Sequence[str] = ()) -> list[str]:
    """Markdown lines (none when no episode stored road users)."""
    if not agents:
        return []
    by_condition = _summaries(agents, lambda a: str(a["condition"]))
    names = order_conditions(by_condition, order)
    lines = ["## Road users (crowd conditions)", ""]
    lines.append(
        "Each pedestrian and vehicle of the crowd episodes that ran counts once, over the "
        "whole grid (the store's `agents` table, `agents.csv`): the share of pedestrians "
        "that got across, waiting times (at the kerb and on lane lines), the median gap "
        "accepted in each lane from the pedestrian's kerb, the post-encroachment time of "
        "every pedestrian-vehicle pair that met, and the vehicles' speeds. `vpi-marl crowd "
        "--video` animates a crowd."
    )
    lines.append("")
    metrics = list(dict.fromkeys(key for name in names for key in by_condition[name]))
    rows = [
        [metric, *(_shown(by_condition[name].get(metric)) for name in names)] for metric in metrics
    ]
    lines += table(["metric", *map(condition_label, names)], rows)
    lines += ["", "### Per grid cell", ""]
    by_cell = _summaries(
        agents, lambda a: (float(a["d_front"]), float(a["speed"]), str(a["condition"]))
    )
    rank = {name: i for i, name in enumerate(names)}
    cells = sorted(by_cell, key=lambda k: (k[0], k[1], rank[k[2]]))
    rows = [
        [
            f"{d_front:g}",
            f"{speed:g}",
            condition_label(name),
            *(fmt(by_cell[(d_front, speed, name)][key]) for key, _ in CELL_METRICS),
        ]
        for d_front, speed, name in cells
    ]
    headers = ["d_front,0 [m]", "speed [m/s]", "condition", *(h for _, h in CELL_METRICS)]
    lines += table(headers, rows)
    return [*lines, ""]
