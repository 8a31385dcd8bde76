"""What the report's sections share: rows, statistics and markdown.

Rows are the results store's episode dicts (:data:`vpi_marl.experiments.store.COLUMNS`).
A row whose ``error`` is not NULL is a failed episode: it is counted as a failure and
left out of every statistic. Metric values that are NULL or not finite are left out of
that metric's statistics only. Standard deviations are sample standard deviations
(ddof = 1), None for fewer than two values.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

#: A results-store row.
Row = Mapping[str, Any]


def number(value: Any) -> float | None:
    """``value`` as a finite float; None for NULL, text and non-finite numbers."""
    if value is None or isinstance(value, str):
        return None
    result = float(value)
    return result if math.isfinite(result) else None


def mean(values: Sequence[float]) -> float | None:
    """The mean; None for no values."""
    return math.fsum(values) / len(values) if values else None


def std(values: Sequence[float]) -> float | None:
    """The sample standard deviation (ddof = 1); None for fewer than two values."""
    if len(values) < 2:
        return None
    centre = math.fsum(values) / len(values)
    return math.sqrt(math.fsum((v - centre) ** 2 for v in values) / (len(values) - 1))


def values(rows: Iterable[Row], column: str) -> list[float]:
    """The finite numbers of ``column`` in ``rows``."""
    return [v for row in rows if (v := number(row.get(column))) is not None]


def metric_mean(rows: Iterable[Row], column: str) -> float | None:
    """The mean of ``column`` over the rows where it is a finite number."""
    return mean(values(rows, column))


def collided(row: Row) -> bool:
    """Whether the episode ended in a collision."""
    return bool(row.get("collided"))


def rate(rows: Sequence[Row], test: Callable[[Row], bool]) -> float | None:
    """The share of ``rows`` that pass ``test``; None for no rows."""
    return sum(1 for row in rows if test(row)) / len(rows) if rows else None


def valid_rows(rows: Iterable[Row]) -> list[Row]:
    """The rows of episodes that ran (``error`` is NULL)."""
    return [row for row in rows if row.get("error") is None]


def failed_rows(rows: Iterable[Row]) -> list[Row]:
    """The rows of failed episodes (``error`` is not NULL)."""
    return [row for row in rows if row.get("error") is not None]


def fmt(value: float | None, digits: int = 2) -> str:
    """A number with ``digits`` decimals (``-`` for None, no ``-0.00``)."""
    if value is None:
        return "-"
    text = f"{value:.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def pct(value: float | None) -> str:
    """A share as a whole percentage (``-`` for None)."""
    return "-" if value is None else f"{100.0 * value:.0f}%"


def cell(text: Any) -> str:
    """A markdown table cell: pipes escaped, newlines flattened."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def table(headers: Sequence[str], lines: Iterable[Sequence[Any]]) -> list[str]:
    """A markdown table (headers are written as they are; cells are escaped)."""
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(cell(value) for value in line) + " |" for line in lines]
    return out


def link(path: Path, out_dir: Path) -> str:
    """``path`` relative to the report's directory, with forward slashes."""
    return Path(os.path.relpath(path, out_dir)).as_posix()
