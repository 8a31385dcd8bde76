"""The report's findings section: the verdict table of the paper's claims.

The paper's findings (Sec. VI) are about its three vehicle controllers, VKC, OAC and
MPC. The conditions of a run are grouped by all their layers except the vehicle's
(:func:`paper_groups`); in each group the conditions whose vehicle layer is ``vkc``,
``oac`` or ``mpc`` play those controllers, and the verdict table is built once per group
(:func:`check_groups`), so a run that varies the pedestrian model, say, has one table
per pedestrian model. A condition whose layers are not recorded plays the controller it
is named after.

Every claim of :data:`~vpi_marl.experiments.report.claims.CLAIMS` is a row per scope:
the example episode (:mod:`~vpi_marl.experiments.report.example`), or each d_front,0 of
the data and all of them (:mod:`~vpi_marl.experiments.report.claims`), with its
estimates, their 95 % intervals (:mod:`~vpi_marl.experiments.report.intervals`) and a
verdict (:mod:`~vpi_marl.experiments.report.verdicts`).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vpi_marl.experiments.config import (
    PAPER_CONTROLLERS,
    condition_label,
    config_json,
    spec_type,
    stored_parameters,
)
from vpi_marl.experiments.figures import qualitative_figure_names, quantitative_figure_name
from vpi_marl.experiments.report.claims import CLAIMS, CLAIMS_BY_NAME, check_findings, role_label
from vpi_marl.experiments.report.common import Row, cell, link, table
from vpi_marl.experiments.report.example import EXAMPLE_CLAIMS, check_example
from vpi_marl.experiments.report.intervals import DEFAULT_SEED, RESAMPLES
from vpi_marl.experiments.report.verdicts import (
    CANNOT_TELL,
    DOES_NOT_HOLD,
    HOLDS,
    MIN_SAMPLE,
    VERDICTS,
    Check,
)
from vpi_marl.specs import spec_label

#: Which rows of the figures show each claim.
FIGURE_ROWS: dict[str, str] = {
    "example_crossing_start": "the evolution figure: pedestrian state and gap estimate",
    "example_vehicle_stopped": "the evolution figure: vehicle speed, pedestrian y",
    "yield_when_threshold_exceeds_initial_gap": "row 1, the flat band at the larger tau_gap",
    "similar_distance_when_pedestrian_yields": "row 1, the flat band (pedestrian yields)",
    "yield_distance_value": "row 1, the flat band's height",
    "oac_safest_when_not_yielding": "row 1, the scattered points (no yield)",
    "vkc_collides_at_high_speed": "row 1, VKC-C markers at the higher speeds",
    "oac_mpc_never_collide": "row 1, OAC-C and MPC-C markers",
    "vkc_most_efficient": "row 2 (mean speed, not efficiency)",
    "oac_more_efficient_at_high_speed": "row 2, the last column (mean speed)",
    "mpc_more_efficient_at_low_speed": "row 2, the first column (mean speed)",
    "mpc_smoother_than_oac": "row 3",
}
#: A row with more estimates than this lists only those that do not hold.
_LISTED = 6


@dataclass(frozen=True)
class FindingGroup:
    """Conditions that differ only in the vehicle's layer: the paper's controllers' roles."""

    #: Role ("vkc", "oac", "mpc") -> the condition that plays it, in the paper's order.
    roles: dict[str, str]
    #: The layers the conditions share (kind -> stored spec, the vehicle's left out);
    #: None when their layers are not recorded.
    shared: dict[str, Any] | None

    @property
    def label(self) -> str:
        """The roles in words: ``VKC = vkc, OAC = oac, MPC = mpc``."""
        return ", ".join(f"{role_label(role)} = {name}" for role, name in self.roles.items())


def paper_groups(
    names: Sequence[str], conditions: Mapping[str, Mapping[str, Any]]
) -> list[FindingGroup]:
    """The groups of conditions the findings are checked on, in the order of ``names``.

    ``conditions`` maps a condition to its layers by kind (a stored configuration's,
    :func:`vpi_marl.experiments.config.stored_conditions`). Conditions with the same
    layers except the vehicle's form a group; in it, one whose vehicle layer is ``vkc``,
    ``oac`` or ``mpc`` (whatever its settings) plays that controller. A condition whose
    layers are not recorded plays the controller it is named after (ignoring case), in
    one group with the other such conditions. When a group has several conditions for
    one controller,
    each combination is a group. The groups with at least two of the controllers are
    returned; when there are none, the groups with one.
    """
    candidates: dict[str, dict[str, list[str]]] = {}
    shared: dict[str, dict[str, Any] | None] = {}
    for name in names:
        layers = conditions.get(name)
        if layers is not None and "vehicle" in layers:
            role = spec_type(layers["vehicle"])
            others: dict[str, Any] | None = {k: v for k, v in layers.items() if k != "vehicle"}
        else:
            role, others = name.lower(), None
        if role not in PAPER_CONTROLLERS:
            continue
        key = config_json(others)
        shared.setdefault(key, others)
        candidates.setdefault(key, {}).setdefault(role, []).append(name)
    groups = []
    for key, by_role in candidates.items():
        roles = [role for role in PAPER_CONTROLLERS if role in by_role]
        for chosen in itertools.product(*(by_role[role] for role in roles)):
            groups.append(FindingGroup(dict(zip(roles, chosen, strict=True)), shared[key]))
    several = [group for group in groups if len(group.roles) >= 2]
    return several or groups


def check_groups(
    rows: Iterable[Row],
    conditions: Mapping[str, Mapping[str, Any]],
    *,
    preset: str | None = None,
    overrides: Mapping[str, Any] | None = None,
    seed: int = DEFAULT_SEED,
) -> list[tuple[FindingGroup, list[Check]]]:
    """The verdict table once per group of :func:`paper_groups`.

    Each group's rows: the example episode's (simulated with ``preset``, ``overrides``
    and the layers of the condition playing MPC,
    :func:`~vpi_marl.experiments.report.example.check_example`), then the grid's
    (:func:`~vpi_marl.experiments.report.claims.check_findings`, seeded with ``seed``).
    The conditions are ``conditions``' names, then those of ``rows`` not in it.
    """
    rows = list(rows)
    names = list(dict.fromkeys([*conditions, *(str(row["condition"]) for row in rows)]))
    out = []
    for group in paper_groups(names, conditions):
        role_of = {name: role for role, name in group.roles.items()}
        played = [
            {**row, "condition": role_of[str(row["condition"])]}
            for row in rows
            if str(row["condition"]) in role_of
        ]
        mpc = group.roles.get("mpc")
        layers = None if mpc is None else dict(conditions.get(mpc) or {"vehicle": "mpc"})
        checks = check_example(preset, overrides, layers) + check_findings(played, seed)
        out.append((group, checks))
    return out


def differing_layers(groups: Sequence[FindingGroup]) -> dict[int, str]:
    """Per group (by index), the shared layers in which the groups differ, in words."""
    recorded = [group.shared for group in groups if group.shared is not None]
    kinds = sorted({kind for shared in recorded for kind in shared})
    varying = [k for k in kinds if len({config_json(s.get(k)) for s in recorded}) > 1]
    out = {}
    for index, group in enumerate(groups):
        if group.shared is None:
            out[index] = "layers not recorded"
        else:
            out[index] = ", ".join(
                f"{k} {spec_label(group.shared[k])}" for k in varying if k in group.shared
            )
    return out


def scope_label(scope: str) -> str:
    """A scope in words: ``21.5 m``, ``all d_front,0``, ``example``."""
    return {"all": "all d_front,0", "example": "example"}.get(scope, f"{scope} m")


def _verdict_cell(check: Check | None) -> str:
    if check is None:
        return "-"
    return f"**{check.verdict}**" if check.verdict == DOES_NOT_HOLD else check.verdict


def _estimates_text(check: Check) -> str:
    if not check.estimates:
        return "-"
    if len(check.estimates) <= _LISTED:
        return "; ".join(e.text() for e in check.estimates)
    shown = [e for e in check.estimates if e.verdict != HOLDS]
    text = f"{len(check.estimates)} estimates: {_tally(e.verdict for e in check.estimates)}"
    return text + ("; " + "; ".join(e.text() for e in shown) if shown else "")


def _tally(verdicts: Iterable[str]) -> str:
    """``30 hold, 4 do not hold, 2 cannot tell``."""
    words = {HOLDS: "hold", DOES_NOT_HOLD: "do not hold", CANNOT_TELL: "cannot tell"}
    found = list(verdicts)
    return ", ".join(f"{found.count(v)} {words[v]}" for v in VERDICTS)


def counts(checks: Sequence[Check]) -> str:
    """``30 hold, 4 do not hold, 2 cannot tell (of 36 rows)``."""
    return f"{_tally(c.verdict for c in checks)} (of {len(checks)} rows)"


def _figure_links(
    name: str, files: Sequence[str], figures: Mapping[str, Path], out_dir: Path
) -> str:
    links = [
        f"[{f}]({link(figures[f], out_dir)})" if f in figures else f"{f} (not generated)"
        for f in files
    ]
    return f"{', '.join(links)} ({FIGURE_ROWS[name]})"


def _table_lines(
    checks: Sequence[Check],
    heading: str,
    figures: Mapping[str, Path],
    out_dir: Path,
    example_figures: Sequence[str],
) -> list[str]:
    by_claim: dict[str, list[Check]] = {}
    for check in checks:
        by_claim.setdefault(check.claim, []).append(check)
    grid_scopes = list(dict.fromkeys(c.scope for c in checks if c.claim not in EXAMPLE_CLAIMS))
    lines = [counts(checks), ""]
    numbers = {claim.name: i for i, claim in enumerate(CLAIMS, start=1)}
    example = [c for c in checks if c.claim in EXAMPLE_CLAIMS]
    if example:
        lines += table(
            ["claim", "statistic", "verdict", "why"],
            [
                [f"{numbers[c.claim]}. {CLAIMS_BY_NAME[c.claim].title}", _estimates_text(c),
                 _verdict_cell(c), c.reason]
                for c in example
            ],
        )  # fmt: skip
        lines.append("")
    grid = [name for name in by_claim if name not in EXAMPLE_CLAIMS]
    if grid:
        rows = []
        for name in grid:
            at = {c.scope: c for c in by_claim[name]}
            rows.append(
                [f"{numbers[name]}. {CLAIMS_BY_NAME[name].title}"]
                + [_verdict_cell(at.get(scope)) for scope in grid_scopes]
            )
        lines += table(["claim", *(cell(scope_label(s)) for s in grid_scopes)], rows)
        lines.append("")
    fronts = [float(s) for s in grid_scopes if s != "all"]
    quantitative = [quantitative_figure_name(d) for d in fronts]
    for name, found in by_claim.items():
        claim = CLAIMS_BY_NAME[name]
        files = example_figures if name in EXAMPLE_CLAIMS else quantitative
        lines += [
            f"{heading} {numbers[name]}. {claim.title[0].upper()}{claim.title[1:]}",
            "",
            f"> {claim.words} ({claim.source})",
            "",
            f"- Statistic: {claim.statistic}.",
            f"- Criterion: {claim.criterion}; otherwise cannot tell.",
        ]
        if files:
            lines.append(f"- Figures: {_figure_links(name, files, figures, out_dir)}")
        lines.append("")
        lines += table(
            ["scope", "estimate [95 % interval]", "verdict", "why"],
            [[scope_label(c.scope), _estimates_text(c), _verdict_cell(c), c.reason] for c in found],
        )
        lines.append("")
    return lines


_INTRO = (
    "Every finding of the paper is a row, at every d_front,0 of the data and on all of "
    "them (the paper reports them at 21.5 m and says the others follow a similar "
    "pattern), and on the example episode. Each row gives the statistic with its 95 % "
    "interval: Wilson score for rates; percentile bootstrap for means ({resamples} "
    "resamples, each row's generator seeded with {seed} and the row), paired over the "
    "pedestrians where controllers are compared (replicate k of a cell is the same draw for every "
    "condition). The verdict is **holds** when the interval lies on the claim's side, "
    "**does not hold** when it lies on the other side (or the claim is clearly "
    "contradicted: a collision where the paper says none), **cannot tell** when it "
    "straddles the boundary or rests on fewer than {min_sample} pedestrians; the last "
    "column says why."
)


def section(
    rows: Sequence[Row],
    conditions: Mapping[str, Mapping[str, Any]],
    figures: Sequence[Path],
    out_dir: Path,
    config: Mapping[str, Any] | None = None,
) -> list[str]:
    """Markdown lines: each group's verdict table, then each claim's rows in detail.

    ``config`` (the stored configuration) gives the preset and overrides the example
    episode is simulated with. A run with one group reads as the paper's findings
    checked once; with several, each group has its own subsection, named by its
    conditions and the layers that set it apart. Conditions in no group are listed.
    """
    config = config or {}
    by_name = {Path(f).name: Path(f) for f in figures}
    preset = config.get("preset")
    checked = check_groups(
        rows,
        conditions,
        preset=preset if isinstance(preset, str) else None,
        overrides=stored_parameters(config),
    )
    lines = ["## The paper's findings", ""]
    if not checked:
        return [
            *lines,
            "No condition plays VKC, OAC or MPC (a vehicle layer vkc, oac or mpc): the "
            "findings, which compare those controllers, are not checked.",
            "",
        ]
    lines += [
        _INTRO.format(resamples=RESAMPLES, seed=DEFAULT_SEED, min_sample=MIN_SAMPLE),
        "",
    ]
    names = list(dict.fromkeys([*conditions, *(str(row["condition"]) for row in rows)]))
    playing = {name for group, _ in checked for name in group.roles.values()}
    left_out = [condition_label(name) for name in names if name not in playing]
    if left_out:
        lines += [
            f"Not in any group checked: {', '.join(left_out)} (no vehicle layer vkc, oac or "
            "mpc, or in a group with fewer of them).",
            "",
        ]

    def example_figures(group: FindingGroup) -> list[str]:
        mpc = group.roles.get("mpc")
        if mpc is None or not isinstance(preset, str):
            return []
        return list(qualitative_figure_names(preset, mpc))

    if len(checked) == 1:
        group, found = checked[0]
        if any(name.lower() != role for role, name in group.roles.items()):
            lines += [f"Played by: {group.label}.", ""]
        return lines + _table_lines(found, "###", by_name, out_dir, example_figures(group))
    apart = differing_layers([group for group, _ in checked])
    if any(apart.values()):
        why = "that differ in layers other than the vehicle's"
    else:  # the same other layers: several conditions play one controller
        why = "with the same other layers, several conditions playing one controller"
    lines += [
        f"The conditions form {len(checked)} groups {why}; the verdict table is built for each.",
        "",
    ]
    for index, (group, found) in enumerate(checked):
        what = f" ({apart[index]})" if apart[index] else ""
        lines += [f"### Group {index + 1}: {group.label}{what}", ""]
        lines += _table_lines(found, "####", by_name, out_dir, example_figures(group))
    return lines
