"""From a run directory's store to its exports, figures and report."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vpi_marl.experiments import store


def build_outputs(out: str | Path, extra_config: dict[str, Any] | None = None) -> dict[str, Any]:
    """Export the stored episodes, draw the figures and write ``report.md``.

    CSV always, Parquet when pyarrow is installed. Returns the paths written.

    Raises:
        ValueError: if ``out`` holds no results.
    """
    from vpi_marl.experiments.figures import qualitative_figures, quantitative_figures
    from vpi_marl.experiments.report import write_report

    directory = Path(out)
    if not (directory / store.DATABASE).exists():
        raise ValueError(f"{directory} holds no results ({store.DATABASE} not found)")
    connection = store.connect(directory)
    try:
        config = store.load_config(connection)
        rows = list(store.read_rows(connection))
    finally:
        connection.close()
    if not rows:
        raise ValueError(f"{directory} holds no episodes yet")
    config.update(extra_config or {})
    csv_path = directory / "results.csv"
    store.export_csv(rows, csv_path)
    parquet_path = directory / "results.parquet"
    parquet = store.export_parquet(rows, parquet_path)
    figures_dir = directory / "figures"
    figures = quantitative_figures(rows, figures_dir)
    for controller in config["controllers"]:
        figures += qualitative_figures(config["preset"], controller, figures_dir)
    report = write_report(rows, config, directory, figures)
    return {
        "csv": csv_path,
        "parquet": parquet_path if parquet else None,
        "figures": figures,
        "report": report,
    }
