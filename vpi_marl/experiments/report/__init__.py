"""The experiment's report, ``report.md``: one module per section, assembled here.

Sections, in order: :mod:`~vpi_marl.experiments.report.configuration` (the run's
settings and each condition's layers), :mod:`~vpi_marl.experiments.report.totals`,
:mod:`~vpi_marl.experiments.report.per_condition` (per grid cell),
:mod:`~vpi_marl.experiments.report.whole_grid`,
:mod:`~vpi_marl.experiments.report.road_users` (crowd conditions' road users),
:mod:`~vpi_marl.experiments.report.findings` (the verdict table of the paper's
findings, per group of conditions: :mod:`~vpi_marl.experiments.report.claims` on the
grid, :mod:`~vpi_marl.experiments.report.example` on the example episode, judged with
:mod:`~vpi_marl.experiments.report.verdicts` and
:mod:`~vpi_marl.experiments.report.intervals`),
:mod:`~vpi_marl.experiments.report.layer_metrics` (what the layers report beyond the
fixed columns), :mod:`~vpi_marl.experiments.report.figures` and, with another run,
:mod:`~vpi_marl.experiments.report.comparison`. Their shared helpers are in
:mod:`~vpi_marl.experiments.report.common`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from vpi_marl.experiments.config import stored_conditions
from vpi_marl.experiments.report import (
    comparison,
    configuration,
    figures,
    findings,
    layer_metrics,
    per_condition,
    road_users,
    totals,
    whole_grid,
)
from vpi_marl.experiments.report.common import Row

__all__ = ["write_report"]


def write_report(
    rows: Iterable[Row],
    config: Mapping[str, Any],
    out_dir: str | Path,
    figure_paths: Sequence[Path] = (),
    *,
    figure_errors: Sequence[str] = (),
    compare: comparison.Run | None = None,
    agents: Sequence[Mapping[str, Any]] = (),
) -> Path:
    """Write ``out_dir/report.md`` and return its path.

    Args:
        rows: the store's episode rows.
        config: the run's configuration as stored (shown as given; its conditions'
            layers, or a 0.1.0 store's controllers, name the conditions; its preset and
            overrides simulate the example episode the findings check).
        out_dir: where ``report.md`` goes (figures are linked relative to it).
        figure_paths: the figures drawn, in the order to show them.
        figure_errors: one line per figure that could not be drawn.
        compare: another run: the rows where its verdicts differ from this run's.
        agents: the store's road users of crowd episodes (its ``agents`` rows).
    """
    rows = list(rows)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    conditions = stored_conditions(config)
    order = list(conditions)
    lines = ["# Baseline experiment report", ""]
    lines += configuration.section(config, conditions)
    lines += totals.section(rows, config)
    lines += per_condition.section(rows, order)
    lines += whole_grid.section(rows, order)
    lines += road_users.section(agents, order)
    lines += findings.section(rows, conditions, figure_paths, out, config)
    lines += layer_metrics.section(rows, order)
    lines += figures.section(figure_paths, out, figure_errors)
    if compare is not None:
        this = comparison.Run(f"this run ({config.get('preset')})", config, rows)
        lines += comparison.section(this, compare)
    report = out / "report.md"
    report.write_text("\n".join(lines).rstrip() + "\n")
    return report
