"""The report's totals section: episodes, failures and their errors, collisions, wall time."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from vpi_marl.experiments.report.common import Row, collided, failed_rows, number, valid_rows

#: Keys of the configuration read as the run's wall time [s], in this order.
WALL_TIME_KEYS: tuple[str, ...] = (
    "wall_time",
    "wall_time_s",
    "wall_seconds",
    "elapsed",
    "elapsed_s",
)


def wall_time(config: Mapping[str, Any]) -> float | None:
    """The run's wall time [s] as the configuration records it, or None."""
    for key in WALL_TIME_KEYS:
        value = number(config.get(key))
        if value is not None:
            return value
    return None


def section(rows: Sequence[Row], config: Mapping[str, Any]) -> list[str]:
    """Markdown lines: episodes stored, completed and failed (errors grouped), collisions."""
    valid = valid_rows(rows)
    failed = failed_rows(rows)
    lines = ["## Totals", ""]
    collisions = sum(1 for row in valid if collided(row))
    lines.append(f"- Episodes stored: {len(rows)} ({len(valid)} completed, {len(failed)} failed)")
    lines.append(f"- Collisions: {collisions} of the {len(valid)} completed episodes")
    wall = wall_time(config)
    if wall is not None:
        lines.append(f"- Wall time: {wall:.1f} s")
    if failed:
        errors: dict[str, int] = {}
        for row in failed:
            last = (str(row["error"]).strip().splitlines() or [""])[-1]
            errors[last] = errors.get(last, 0) + 1
        lines.append("- Failed episodes are left out of every statistic. Their errors:")
        for message, count in sorted(errors.items(), key=lambda item: -item[1]):
            quoted = message.replace("`", "'")
            lines.append(f"  - {count} x `{quoted}`")
    return [*lines, ""]
