"""The report's layer-metrics section: what the layers report beyond the fixed columns.

Every metric a layer reports (:class:`~vpi_marl.protocols.EpisodeReporter`) that is not a
fixed column of the store is in the row's ``extra`` JSON. Per condition and metric over
the whole grid, for the episodes that ran: numbers (booleans count as 0/1) as mean,
sample standard deviation and n; text as its values with their counts.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from vpi_marl.experiments.config import condition_label, order_conditions
from vpi_marl.experiments.report.common import Row, fmt, mean, number, std, table, valid_rows
from vpi_marl.experiments.store import extra_metrics

#: Text values listed per metric in the report, the most frequent first.
TEXT_VALUES_SHOWN = 5


def layer_metric_summary(rows: Iterable[Row], order: Sequence[str] = ()) -> list[dict[str, Any]]:
    """One dict per (condition, extra metric), conditions in ``order`` first.

    Keys: condition, metric, n (episodes with a finite number), mean, std (None when
    undefined), missing (episodes that ran without a number for it: not reported,
    null, not finite or text) and text (``{value: count}`` of its text values).
    """
    per_condition: dict[str, list[dict[str, Any]]] = {}
    for row in valid_rows(rows):
        per_condition.setdefault(str(row["condition"]), []).append(extra_metrics(row))
    out = []
    for name in order_conditions(per_condition, order):
        extras = per_condition[name]
        metrics = list(dict.fromkeys(key for extra in extras for key in extra))
        for metric in metrics:
            numbers = [v for extra in extras if (v := number(extra.get(metric))) is not None]
            text: dict[str, int] = {}
            for extra in extras:
                value = extra.get(metric)
                if isinstance(value, str):
                    text[value] = text.get(value, 0) + 1
            out.append(
                {
                    "condition": name,
                    "metric": metric,
                    "n": len(numbers),
                    "mean": mean(numbers),
                    "std": std(numbers),
                    "missing": len(extras) - len(numbers),
                    "text": text,
                }
            )
    return out


def _text(counts: dict[str, int]) -> str:
    ranked = sorted(counts.items(), key=lambda item: (-item[1], item[0]))
    shown = ", ".join(f"{value} ({count})" for value, count in ranked[:TEXT_VALUES_SHOWN])
    more = len(ranked) - TEXT_VALUES_SHOWN
    return shown + (f", {more} more" if more > 0 else "") if ranked else "-"


def section(rows: Sequence[Row], order: Sequence[str] = ()) -> list[str]:
    """Markdown lines: the :func:`layer_metric_summary` table, or that there is none."""
    lines = ["## Layer metrics", ""]
    summary = layer_metric_summary(rows, order)
    if not summary:
        return [*lines, "No layer reported metrics beyond the fixed columns.", ""]
    lines.append(
        "Metrics the layers report beyond the fixed columns (the store's `extra`), per "
        "condition over the episodes that ran: mean ± sample standard deviation over n "
        "episodes; 'without' counts the episodes with no number for it."
    )
    lines.append("")
    lines += table(
        ["condition", "metric", "mean", "std", "n", "without", "text values"],
        [
            [
                condition_label(s["condition"]),
                f"`{s['metric']}`",
                fmt(s["mean"], 3),
                fmt(s["std"], 3),
                s["n"],
                s["missing"],
                _text(s["text"]),
            ]
            for s in summary
        ],
    )
    return [*lines, ""]
