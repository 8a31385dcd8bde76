"""From a run directory's store to its exports, figures and report."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vpi_marl.experiments import store


def _load(directory: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    if not (directory / store.DATABASE).exists():
        raise ValueError(f"{directory} holds no results ({store.DATABASE} not found)")
    connection = store.connect(directory)
    try:
        return store.load_config(connection), list(store.read_rows(connection))
    finally:
        connection.close()


def comparison_section(
    name: str, rows: list[dict[str, Any]], other_name: str, other_rows: list[dict[str, Any]]
) -> list[str]:
    """Markdown lines: the findings' verdicts in two runs, disagreements marked."""
    from vpi_marl.experiments.report import check_findings, verdict

    lines = [f"## Compared with {other_name}", ""]
    lines += [f"| finding | {name} | {other_name} | |", "|---|---|---|---|"]
    for mine, theirs in zip(check_findings(rows), check_findings(other_rows), strict=True):
        differ = "**disagree**" if mine.supported != theirs.supported else ""
        statement = mine.statement.replace("|", "\\|")
        lines.append(f"| {statement} | {verdict(mine)} | {verdict(theirs)} | {differ} |")
    return [*lines, ""]


def build_outputs(
    out: str | Path,
    extra_config: dict[str, Any] | None = None,
    compare: str | Path | None = None,
) -> dict[str, Any]:
    """Export the stored episodes, draw the figures and write ``report.md``.

    CSV always, Parquet when pyarrow is installed. With ``compare`` (another run
    directory, typically the other preset's), the report ends with both runs' verdicts
    on the paper's findings, disagreements marked. Returns the paths written.

    Raises:
        ValueError: if ``out`` holds no results.
    """
    from vpi_marl.experiments.figures import qualitative_figures, quantitative_figures
    from vpi_marl.experiments.report import write_report

    directory = Path(out)
    config, rows = _load(directory)
    if not rows:
        raise ValueError(f"{directory} holds no episodes yet")
    config.update(extra_config or {})
    csv_path = directory / "results.csv"
    store.export_csv(rows, csv_path)
    parquet_path = directory / "results.parquet"
    parquet = store.export_parquet(rows, parquet_path)
    figures_dir = directory / "figures"
    figures = quantitative_figures(rows, figures_dir)
    figure_errors = []
    for controller in config["controllers"]:
        try:
            figures += qualitative_figures(
                config["preset"], controller, figures_dir, predictor=config["predictor"]
            )
        except Exception as error:  # a plugin that fails must not cost the report
            figure_errors.append(f"{controller}: {type(error).__name__}: {error}")
    report = write_report(rows, config, directory, figures)
    if figure_errors:
        with open(report, "a") as handle:
            handle.write("\n## Figures that could not be drawn\n\n")
            handle.writelines(f"- {line}\n" for line in figure_errors)
    if compare is not None:
        other_config, other_rows = _load(Path(compare))
        section = comparison_section(
            f"this run ({config['preset']})",
            rows,
            f"{compare} ({other_config.get('preset')})",
            other_rows,
        )
        with open(report, "a") as handle:
            handle.write("\n".join(section))
    return {
        "csv": csv_path,
        "parquet": parquet_path if parquet else None,
        "figures": figures,
        "report": report,
    }
