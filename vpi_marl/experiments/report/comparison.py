"""The report's comparison section: where two runs' verdict tables differ.

Typically the same experiment on the other preset (``vpi-marl report DIR --compare
OTHER``). The verdict table is built per group of conditions in each run
(:func:`~vpi_marl.experiments.report.findings.check_groups`, each run's example episode
simulated with its own preset); groups are matched by the conditions that play VKC,
OAC and MPC, and two runs of one group each are compared whatever their conditions'
names. Rows are matched by claim and scope; a scope one run lacks (a d_front,0 it did
not run) is shown as ``-``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from vpi_marl.experiments.config import stored_conditions, stored_parameters
from vpi_marl.experiments.report.claims import CLAIMS, CLAIMS_BY_NAME
from vpi_marl.experiments.report.common import Row, cell, table
from vpi_marl.experiments.report.findings import FindingGroup, check_groups, scope_label
from vpi_marl.experiments.report.verdicts import Check


@dataclass(frozen=True)
class Run:
    """A stored run, as the comparison names and reads it."""

    label: str  #: how the report names it, e.g. ``results/baseline-reference (reference)``
    config: Mapping[str, Any]  #: its stored configuration
    rows: Sequence[Row]  #: its episode rows


def _checked(run: Run) -> list[tuple[FindingGroup, list[Check]]]:
    preset = run.config.get("preset")
    return check_groups(
        run.rows,
        stored_conditions(run.config),
        preset=preset if isinstance(preset, str) else None,
        overrides=stored_parameters(run.config),
    )


def _differences(mine: Sequence[Check], theirs: Sequence[Check]) -> list[list[str]]:
    """The rows whose verdicts differ, in the paper's order of claims."""
    a = {(c.claim, c.scope): c.verdict for c in mine}
    b = {(c.claim, c.scope): c.verdict for c in theirs}
    order = {claim.name: i for i, claim in enumerate(CLAIMS)}
    keys = sorted(dict.fromkeys([*a, *b]), key=lambda key: order[key[0]])  # stable: scopes
    number = {claim.name: i for i, claim in enumerate(CLAIMS, start=1)}
    return [
        [
            f"{number[claim]}. {CLAIMS_BY_NAME[claim].title}",
            scope_label(scope),
            a.get((claim, scope), "-"),
            b.get((claim, scope), "-"),
        ]
        for claim, scope in keys
        if a.get((claim, scope)) != b.get((claim, scope))
    ]


def section(this: Run, other: Run) -> list[str]:
    """Markdown lines: per matched group, the rows whose verdicts differ."""
    mine, theirs = _checked(this), _checked(other)
    lines = [f"## Compared with {other.label}", ""]
    if not mine or not theirs:
        return [*lines, "One of the runs has no condition playing VKC, OAC or MPC.", ""]
    pairs: list[tuple[FindingGroup, list[Check], FindingGroup, list[Check]]] = []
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
        differ = _differences(found, other_found)
        total = len({(c.claim, c.scope) for c in [*found, *other_found]})
        if not differ:
            lines += [f"The verdicts agree on all {total} rows.", ""]
            continue
        lines += [f"The verdicts differ on {len(differ)} of {total} rows:", ""]
        lines += table(["claim", "scope", cell(this.label), cell(other.label)], differ)
        lines.append("")
    return lines
