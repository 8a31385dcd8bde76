"""The report's figures section: every figure drawn, and the ones that could not be."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from vpi_marl.experiments.report.common import link


def section(figures: Sequence[Path], out_dir: Path, errors: Sequence[str] = ()) -> list[str]:
    """Markdown lines: each figure as an image linked relative to ``out_dir``.

    ``errors`` are the figures that could not be drawn (a condition whose layer fails,
    say), one line each.
    """
    lines = ["## Figures", ""]
    if figures:
        for figure in figures:
            path = Path(figure)
            lines += [f"![{path.stem}]({link(path, out_dir)})", ""]
    else:
        lines += ["No figures were generated.", ""]
    if errors:
        lines += ["### Figures that could not be drawn", ""]
        lines += [f"- {error}" for error in errors]
        lines.append("")
    return lines
