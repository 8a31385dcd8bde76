"""From a run directory's store to its exports, figures and report.

The store is only read (:func:`vpi_marl.experiments.store.read_run`), whichever version
wrote it; the exports, figures and ``report.md`` are written next to it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vpi_marl.experiments import store
from vpi_marl.experiments.config import stored_conditions, stored_parameters
from vpi_marl.experiments.crowds import runs_crowds
from vpi_marl.failures import layer_failure
from vpi_marl.params import make_params


def build_outputs(
    out: str | Path,
    extra_config: dict[str, Any] | None = None,
    compare: str | Path | None = None,
) -> dict[str, Any]:
    """Export the stored episodes, draw the figures and write ``report.md``.

    CSV always (``results.csv``, and ``agents.csv`` for the road users of crowd
    episodes), Parquet (``results.parquet``, ``agents.parquet``) when pyarrow is
    installed. The paper's figures are drawn for every condition but those that run
    crowds (they plot one pedestrian and one vehicle): the quantitative ones from the
    rows, the qualitative ones with each condition's layers; one that cannot be drawn
    (a layer that fails) is listed in the report. With ``compare`` (another run
    directory, typically the other preset's), the report ends with both runs' verdicts
    on the paper's findings, disagreements marked. ``extra_config`` adds to the
    configuration the report shows. Returns the paths written.

    Raises:
        ValueError: if ``out`` (or ``compare``) holds no results.
    """
    from vpi_marl.experiments.figures import qualitative_figures, quantitative_figures
    from vpi_marl.experiments.report import write_report
    from vpi_marl.experiments.report.comparison import Run

    directory = Path(out)
    config, rows = store.read_run(directory)
    if not rows:
        raise ValueError(f"{directory} holds no episodes yet")
    other = None
    if compare is not None:
        other_config, other_rows = store.read_run(compare)
        other = Run(f"{compare} ({other_config.get('preset')})", other_config, other_rows)
    config.update(extra_config or {})
    csv_path = directory / "results.csv"
    store.export_csv(rows, csv_path)
    agents = store.read_run_agents(directory)
    agents_path = directory / "agents.csv"
    parquet_path = directory / "results.parquet"
    parquet = store.export_parquet(rows, parquet_path)
    if agents:
        store.export_csv(agents, agents_path, store.AGENT_COLUMN_NAMES)
        store.export_parquet(agents, directory / "agents.parquet")
    figures_dir = directory / "figures"
    conditions = stored_conditions(config)
    crowds = _crowd_conditions(config, conditions)
    one_on_one = [row for row in rows if row["condition"] not in crowds]
    figures = quantitative_figures(one_on_one, figures_dir, list(conditions))
    figure_errors = []
    for name, layers in conditions.items():
        if name in crowds:  # the paper's figures are of one pedestrian and one vehicle
            continue
        try:
            figures += qualitative_figures(
                config["preset"],
                name,
                figures_dir,
                layers,
                overrides=stored_parameters(config),  # the verdict's example's too
            )
        except Exception as error:  # a plugin that fails must not cost the report
            failure = layer_failure(error) or f"{type(error).__name__}: {error}"
            figure_errors.append(f"{name}: {failure}")
    report = write_report(
        rows, config, directory, figures, figure_errors=figure_errors, compare=other, agents=agents
    )
    return {
        "csv": csv_path,
        "agents_csv": agents_path if agents else None,
        "parquet": parquet_path if parquet else None,
        "figures": figures,
        "report": report,
    }


def _crowd_conditions(config: dict[str, Any], conditions: dict[str, Any]) -> set[str]:
    """The conditions that run crowds (one whose scenario cannot be built counts as not)."""
    try:
        params = make_params(config["preset"], **stored_parameters(config))
    except Exception:  # a preset file gone: the figures' loop reports it
        return set()
    found = set()
    for name, layers in conditions.items():
        try:
            if runs_crowds(layers, params):
                found.add(name)
        except Exception:  # a scenario plugin gone or broken: the figures' loop reports it
            continue
    return found
