"""The report's comparison section: the findings' verdicts of two runs, disagreements marked.

Typically the same experiment on the other preset (``vpi-marl report DIR --compare
OTHER``). The findings are checked per group of conditions in each run
(:func:`~vpi_marl.experiments.report.findings.check_groups`); groups are matched by the
conditions that play VKC, OAC and MPC, and two runs of one group each are compared
whatever their conditions' names.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from vpi_marl.experiments.config import stored_conditions
from vpi_marl.experiments.report.common import Row, cell, table
from vpi_marl.experiments.report.findings import FindingGroup, check_groups, verdict


@dataclass(frozen=True)
class Run:
    """A stored run, as the comparison names and reads it."""

    label: str  #: how the report names it, e.g. ``results/baseline-reference (reference)``
    config: Mapping[str, Any]  #: its stored configuration
    rows: Sequence[Row]  #: its episode rows


def section(this: Run, other: Run) -> list[str]:
    """Markdown lines: per matched group, both runs' verdicts on each finding."""
    mine = check_groups(this.rows, stored_conditions(this.config))
    theirs = check_groups(other.rows, stored_conditions(other.config))
    lines = [f"## Compared with {other.label}", ""]
    if not mine or not theirs:
        return [*lines, "One of the runs has no condition playing VKC, OAC or MPC.", ""]
    pairs: list[tuple[FindingGroup, Any, FindingGroup, Any]] = []
    if len(mine) == 1 and len(theirs) == 1:
        pairs.append((mine[0][0], mine[0][1], theirs[0][0], theirs[0][1]))
    else:
        by_roles = {tuple(group.roles.items()): (group, found) for group, found in theirs}
        for group, found in mine:
            match = by_roles.get(tuple(group.roles.items()))
            if match is None:
                lines += [f"- {group.label}: no group of the same conditions in {other.label}"]
            else:
                pairs.append((group, found, *match))
        if len(pairs) < len(mine):
            lines.append("")
    for group, found, other_group, other_found in pairs:
        if len(pairs) > 1 or group.roles != other_group.roles:
            lines += [f"### {group.label} / {other_group.label}", ""]
        rows = []
        for a, b in zip(found, other_found, strict=True):
            differ = "**disagree**" if a.supported != b.supported else ""
            rows.append([a.statement, verdict(a), verdict(b), differ])
        lines += table(["finding", cell(this.label), cell(other.label), ""], rows)
        lines.append("")
    return lines
