"""The report's findings section: the paper's five findings, checked on the data.

The paper's findings (Sec. VI-B, reported at d_front,0 = 21.5 m) are about its three
vehicle controllers, VKC, OAC and MPC. The conditions of a run are grouped by all their
layers except the vehicle's (:func:`paper_groups`); in each group the conditions whose
vehicle layer is ``vkc``, ``oac`` or ``mpc`` play those controllers, and the findings are
checked once per group (:func:`check_groups`), so a run that varies the pedestrian
model, say, checks them once per pedestrian model. A condition whose layers are not
recorded plays the controller it is named after.

:func:`check_findings` checks the findings on rows whose ``condition`` is the
controller's name (matched ignoring case), on the rows at :data:`PAPER_D_FRONT` when the
data has that d_front,0, else on all rows (the paper says the other d_front,0 "follow a
similar pattern"). Each finding's criterion is stated in :data:`CRITERIA` and repeated
in the report; a finding is None (not enough data) when a controller it needs is
missing, with the reason in its evidence.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vpi_marl.experiments.config import (
    PAPER_CONTROLLERS,
    condition_label,
    config_json,
    spec_type,
)
from vpi_marl.experiments.figures import quantitative_figure_name
from vpi_marl.experiments.report.common import (
    Row,
    collided,
    link,
    metric_mean,
    pct,
    rate,
    valid_rows,
)
from vpi_marl.specs import spec_label

#: The d_front,0 of the paper's quantitative figure and findings [m].
PAPER_D_FRONT = 21.5
#: Finding 1: speeds at or above this are "high" [m/s].
HIGH_SPEED_MIN = 8.0
#: Finding 1: speeds at or below this are "low" [m/s].
LOW_SPEED_MAX = 4.0
#: Finding 5: largest spread (max - min) of the controllers' mean minimum distances over
#: the episodes where the pedestrian yields that still counts as "about the same" [m].
YIELD_DISTANCE_TOLERANCE = 0.2

#: The finding names, in the paper's order, with their criteria.
CRITERIA: dict[str, str] = {
    "vkc_collides_at_high_speed": (
        f"VKC's collision rate over its episodes at speeds >= {HIGH_SPEED_MIN:g} m/s is > 0 "
        f"and higher than over its episodes at speeds <= {LOW_SPEED_MAX:g} m/s "
        "(needs VKC episodes in both speed ranges)."
    ),
    "oac_safest_when_not_yielding": (
        "Over the pedestrians (grid cell and replicate, the same draws for every "
        "condition) who did not yield to any of VKC, OAC and MPC (yielded != "
        "'pedestrian', collisions included), OAC's mean minimum distance is larger than "
        "both VKC's and MPC's: a paired comparison (needs such pedestrians)."
    ),
    "mpc_smoother_than_oac": (
        "MPC's mean max |a| is lower than OAC's over all episodes, and lower in more than "
        "half of the (d_front,0, speed) conditions where both ran."
    ),
    "oac_efficient_high_mpc_efficient_low": (
        "At the highest speed in the data (which must be >= "
        f"{HIGH_SPEED_MIN:g} m/s, 10 m/s in the paper's grid) OAC's mean efficiency (the "
        "mean of min(v, v_0,veh) / v_0,veh over an episode's steps: speed above the "
        "desired one does not count) is higher than MPC's, and at the lowest speed (which "
        f"must be <= {LOW_SPEED_MAX:g} m/s, 2 m/s in the paper's grid) MPC's is higher than "
        "OAC's; for a store without efficiency (written before it was measured), the mean "
        "speed."
    ),
    "similar_distance_when_pedestrian_yields": (
        "Over the episodes where the pedestrian yielded (yielded = 'pedestrian'), VKC's, "
        "OAC's and MPC's mean minimum distances lie within "
        f"{YIELD_DISTANCE_TOLERANCE:g} m of each other (max - min; needs such episodes "
        "for at least two controllers)."
    ),
}

#: Which rows of the quantitative figure show each finding.
FIGURE_ROWS: dict[str, str] = {
    "vkc_collides_at_high_speed": "row 1, VKC-C markers at the higher speeds",
    "oac_safest_when_not_yielding": "row 1, the scattered points (no yield)",
    "mpc_smoother_than_oac": "row 3",
    "oac_efficient_high_mpc_efficient_low": "row 2, the first and last columns",
    "similar_distance_when_pedestrian_yields": "row 1, the flat band (pedestrian yields)",
}

#: The paper's claims, in words.
STATEMENTS: dict[str, str] = {
    "vkc_collides_at_high_speed": (
        "VKC collides in some episodes when the vehicle's initial/desired speed is high."
    ),
    "oac_safest_when_not_yielding": (
        "When the pedestrian does not yield, OAC keeps the largest distance (is the safest)."
    ),
    "mpc_smoother_than_oac": "MPC is smoother than OAC (lower max |a|).",
    "oac_efficient_high_mpc_efficient_low": (
        "OAC is more efficient (higher efficiency: mean min(v, v_0,veh) / v_0,veh) than MPC "
        "at high speed, MPC more efficient than OAC at low speed."
    ),
    "similar_distance_when_pedestrian_yields": (
        "When the pedestrian yields, all controllers show about the same minimum distance."
    ),
}


@dataclass(frozen=True)
class Finding:
    """One of the paper's findings checked against the data."""

    name: str  #: identifier (a key of :data:`CRITERIA`)
    statement: str  #: the paper's claim, in words
    supported: bool | None  #: the verdict; None when the data cannot decide
    evidence: str  #: the numbers behind the verdict (or why there is none)
    figures: tuple[str, ...] = ()  #: file names of the figures that show it
    criterion: str = ""  #: the rule that computes the verdict
    scope: str = ""  #: which episodes were used
    details: dict[str, Any] = field(default_factory=dict, compare=False)  #: the numbers


def _role(row: Row) -> str:
    return str(row["condition"]).lower()


def _label(role: str) -> str:
    return role.upper()


def _scope(rows: list[Row], d_front: float | None) -> tuple[list[Row], str]:
    """The rows the findings use and a description of them."""
    if d_front is not None:
        chosen = [row for row in rows if float(row["d_front"]) == d_front]
        if chosen:
            return chosen, f"d_front,0 = {d_front:g} m ({len(chosen)} episodes)"
    fronts = sorted({float(row["d_front"]) for row in rows})
    listed = ", ".join(f"{f:g}" for f in fronts)
    return rows, f"all d_front,0 ({listed} m; {len(rows)} episodes)"


def _figures(rows: Iterable[Row]) -> tuple[str, ...]:
    return tuple(quantitative_figure_name(d) for d in sorted({float(r["d_front"]) for r in rows}))


def _unplayed(rows: Iterable[Row], needed: Sequence[str]) -> str | None:
    """``"no episodes of OAC, MPC"`` for the controllers of ``needed`` no row plays; or None."""
    present = {_role(row) for row in rows}
    missing = [name for name in needed if name not in present]
    return f"no episodes of {', '.join(map(_label, missing))}" if missing else None


def _undecided(name: str, reason: str, scope: str, figures: tuple[str, ...]) -> Finding:
    return Finding(
        name=name,
        statement=STATEMENTS[name],
        supported=None,
        evidence=f"Not enough data: {reason}.",
        figures=figures,
        criterion=CRITERIA[name],
        scope=scope,
    )


def _decided(
    name: str,
    supported: bool,
    evidence: str,
    scope: str,
    figures: tuple[str, ...],
    details: dict[str, Any],
) -> Finding:
    return Finding(
        name=name,
        statement=STATEMENTS[name],
        supported=supported,
        evidence=evidence,
        figures=figures,
        criterion=CRITERIA[name],
        scope=scope,
        details=details,
    )


def _by_role(rows: Iterable[Row], name: str) -> list[Row]:
    return [row for row in rows if _role(row) == name]


def _finding_vkc_collisions(rows: list[Row], scope: str, figures: tuple[str, ...]) -> Finding:
    name = "vkc_collides_at_high_speed"
    if reason := _unplayed(rows, ["vkc"]):
        return _undecided(name, reason, scope, figures)
    vkc = _by_role(rows, "vkc")
    high = [row for row in vkc if float(row["speed"]) >= HIGH_SPEED_MIN]
    low = [row for row in vkc if float(row["speed"]) <= LOW_SPEED_MAX]
    if not high or not low:
        which = f">= {HIGH_SPEED_MIN:g}" if not high else f"<= {LOW_SPEED_MAX:g}"
        return _undecided(name, f"no VKC episodes at speeds {which} m/s", scope, figures)
    high_rate = rate(high, collided)
    low_rate = rate(low, collided)
    assert high_rate is not None and low_rate is not None
    per_speed = {
        speed: rate([r for r in vkc if float(r["speed"]) == speed], collided)
        for speed in sorted({float(r["speed"]) for r in vkc})
    }
    listed = ", ".join(f"{s:g} m/s: {pct(rate)}" for s, rate in per_speed.items())
    supported = high_rate > 0.0 and high_rate > low_rate
    evidence = (
        f"VKC collision rate at speeds >= {HIGH_SPEED_MIN:g} m/s: {pct(high_rate)} "
        f"({sum(map(collided, high))} of {len(high)}); at speeds <= {LOW_SPEED_MAX:g} m/s: "
        f"{pct(low_rate)} ({sum(map(collided, low))} of {len(low)}). Per speed: {listed}."
    )
    details = {"high_rate": high_rate, "low_rate": low_rate, "per_speed": per_speed}
    return _decided(name, supported, evidence, scope, figures, details)


def _finding_oac_safest(rows: list[Row], scope: str, figures: tuple[str, ...]) -> Finding:
    name = "oac_safest_when_not_yielding"
    needed = ["vkc", "oac", "mpc"]
    if reason := _unplayed(rows, needed):
        return _undecided(name, reason, scope, figures)
    by_pedestrian: dict[tuple[Any, ...], dict[str, Row]] = {}
    for row in rows:
        key = (row.get("d_front"), row.get("speed"), row.get("replicate"))
        by_pedestrian.setdefault(key, {})[_role(row)] = row
    not_yielding = [
        episode
        for episodes in by_pedestrian.values()
        if all(
            c in episodes and episodes[c].get("yielded") not in (None, "pedestrian") for c in needed
        )
        for episode in episodes.values()
    ]
    means: dict[str, float] = {}
    counts: dict[str, int] = {}
    for controller in needed:
        ours = _by_role(not_yielding, controller)
        mean = metric_mean(ours, "min_distance")
        if mean is None:
            label = _label(controller)
            return _undecided(
                name, f"no {label} episode where the pedestrian did not yield", scope, figures
            )
        means[controller], counts[controller] = mean, len(ours)
    supported = all(means["oac"] > means[other] for other in ("vkc", "mpc"))
    listed = ", ".join(f"{_label(c)} {means[c]:.2f} m (n = {counts[c]})" for c in needed)
    evidence = f"Mean minimum distance when the pedestrian did not yield: {listed}."
    return _decided(name, supported, evidence, scope, figures, {"means": means, "n": counts})


def _finding_mpc_smoother(rows: list[Row], scope: str, figures: tuple[str, ...]) -> Finding:
    name = "mpc_smoother_than_oac"
    if reason := _unplayed(rows, ["oac", "mpc"]):
        return _undecided(name, reason, scope, figures)
    overall = {c: metric_mean(_by_role(rows, c), "max_abs_accel") for c in ("oac", "mpc")}
    if overall["oac"] is None or overall["mpc"] is None:
        return _undecided(name, "no max |a| values for OAC or MPC", scope, figures)
    conditions = sorted({(float(r["d_front"]), float(r["speed"])) for r in rows})
    wins = 0
    compared = 0
    losses: list[str] = []
    for d_front, speed in conditions:
        cell = [r for r in rows if float(r["d_front"]) == d_front and float(r["speed"]) == speed]
        oac = metric_mean(_by_role(cell, "oac"), "max_abs_accel")
        mpc = metric_mean(_by_role(cell, "mpc"), "max_abs_accel")
        if oac is None or mpc is None:
            continue
        compared += 1
        if mpc < oac:
            wins += 1
        else:
            losses.append(f"{d_front:g} m / {speed:g} m/s (OAC {oac:.2f}, MPC {mpc:.2f})")
    smoother_overall = overall["mpc"] < overall["oac"]
    most = compared > 0 and wins > compared / 2
    supported = smoother_overall and most
    evidence = (
        f"Mean max |a| over all of the controllers' episodes: OAC {overall['oac']:.2f} m/s^2, MPC "
        f"{overall['mpc']:.2f} m/s^2; MPC lower in {wins} of {compared} conditions."
    )
    if losses:
        evidence += " Not lower at: " + "; ".join(losses) + "."
    details = {"overall": overall, "wins": wins, "compared": compared}
    return _decided(name, supported, evidence, scope, figures, details)


def _finding_efficiency(rows: list[Row], scope: str, figures: tuple[str, ...]) -> Finding:
    name = "oac_efficient_high_mpc_efficient_low"
    if reason := _unplayed(rows, ["oac", "mpc"]):
        return _undecided(name, reason, scope, figures)
    both = [r for r in rows if _role(r) in ("oac", "mpc")]
    speeds = sorted({float(r["speed"]) for r in both})
    high, low = speeds[-1], speeds[0]
    if high < HIGH_SPEED_MIN or low > LOW_SPEED_MAX:
        return _undecided(
            name,
            f"needs a speed >= {HIGH_SPEED_MIN:g} m/s and one <= {LOW_SPEED_MAX:g} m/s "
            f"(speeds: {', '.join(f'{s:g}' for s in speeds)} m/s)",
            scope,
            figures,
        )
    # efficiency, so that speeding after a stop does not count; a store written before
    # it was measured has only the mean speed
    metric = "efficiency" if any(r.get("efficiency") is not None for r in both) else "mean_speed"
    means: dict[float, dict[str, float | None]] = {}
    for speed in (high, low):
        at_speed = [r for r in both if float(r["speed"]) == speed]
        means[speed] = {c: metric_mean(_by_role(at_speed, c), metric) for c in ("oac", "mpc")}
    for speed, pair in means.items():
        for controller, mean in pair.items():
            if mean is None:
                label = _label(controller)
                reason = f"no {label} episodes at {speed:g} m/s"
                if _by_role([r for r in both if float(r["speed"]) == speed], controller):
                    reason = f"{label}'s {metric} is undefined at {speed:g} m/s"
                return _undecided(name, reason, scope, figures)
    high_oac, high_mpc = means[high]["oac"], means[high]["mpc"]
    low_oac, low_mpc = means[low]["oac"], means[low]["mpc"]
    assert high_oac is not None and high_mpc is not None
    assert low_oac is not None and low_mpc is not None
    oac_high = high_oac > high_mpc
    mpc_low = low_mpc > low_oac
    if metric == "efficiency":
        what, unit = "Efficiency", ""
    else:
        what, unit = "Mean speed (the store has no efficiency)", " m/s"
    evidence = (
        f"{what} at {high:g} m/s: OAC {high_oac:.3f}, MPC {high_mpc:.3f}{unit} "
        f"({'OAC' if oac_high else 'not OAC'} higher); at {low:g} m/s: OAC {low_oac:.3f}, "
        f"MPC {low_mpc:.3f}{unit} ({'MPC' if mpc_low else 'not MPC'} higher)."
    )
    details = {"high_speed": high, "low_speed": low, "metric": metric, "means": means}
    return _decided(name, oac_high and mpc_low, evidence, scope, figures, details)


def _finding_yield_distance(rows: list[Row], scope: str, figures: tuple[str, ...]) -> Finding:
    name = "similar_distance_when_pedestrian_yields"
    yielding = [row for row in rows if row.get("yielded") == "pedestrian"]
    present = {_role(row) for row in rows}
    controllers = [c for c in PAPER_CONTROLLERS if c in present]
    means: dict[str, float] = {}
    counts: dict[str, int] = {}
    without: list[str] = []
    for controller in controllers:
        ours = _by_role(yielding, controller)
        mean = metric_mean(ours, "min_distance")
        if mean is None:
            without.append(_label(controller))
        else:
            means[controller], counts[controller] = mean, len(ours)
    if len(means) < 2:
        return _undecided(
            name,
            f"episodes where the pedestrian yielded for {len(means)} controller(s) (needs 2)",
            scope,
            figures,
        )
    spread = max(means.values()) - min(means.values())
    supported = spread <= YIELD_DISTANCE_TOLERANCE
    listed = ", ".join(f"{_label(c)} {means[c]:.2f} m (n = {counts[c]})" for c in means)
    evidence = (
        f"Mean minimum distance when the pedestrian yielded: {listed}; spread "
        f"{spread:.2f} m (tolerance {YIELD_DISTANCE_TOLERANCE:g} m)."
    )
    if without:
        evidence += f" No such episodes for {', '.join(without)}."
    details = {"means": means, "n": counts, "spread": spread}
    return _decided(name, supported, evidence, scope, figures, details)


def check_findings(rows: Iterable[Row], d_front: float | None = PAPER_D_FRONT) -> list[Finding]:
    """The paper's five findings, each with a verdict computed from ``rows``.

    Failed episodes are left out. The findings use the rows at ``d_front`` [m] (the
    paper's 21.5 m by default) when there are any, else all rows; ``d_front=None`` uses
    all rows. The criteria are :data:`CRITERIA`; a row's ``condition`` names the
    controller it plays, matched ignoring case ("vkc", "oac", "mpc"; other rows are not
    used).
    """
    valid = valid_rows(rows)
    if not valid:
        return [_undecided(name, "no successful episodes", "no episodes", ()) for name in CRITERIA]
    chosen, scope = _scope(valid, d_front)
    figures = _figures(chosen)
    return [
        _finding_vkc_collisions(chosen, scope, figures),
        _finding_oac_safest(chosen, scope, figures),
        _finding_mpc_smoother(chosen, scope, figures),
        _finding_efficiency(chosen, scope, figures),
        _finding_yield_distance(chosen, scope, figures),
    ]


def verdict(finding: Finding) -> str:
    """The verdict in words: supported, not supported or not enough data."""
    if finding.supported is None:
        return "not enough data"
    return "supported" if finding.supported else "not supported"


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
        return ", ".join(f"{_label(role)} = {name}" for role, name in self.roles.items())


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
    d_front: float | None = PAPER_D_FRONT,
) -> list[tuple[FindingGroup, list[Finding]]]:
    """The findings checked once per group of :func:`paper_groups` (see :func:`check_findings`).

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
        out.append((group, check_findings(played, d_front)))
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


def _finding_lines(
    finding: Finding, heading: str, figures: Mapping[str, Path], out_dir: Path
) -> list[str]:
    lines = [f"{heading} {finding.statement}", ""]
    lines.append(f"- Verdict: **{verdict(finding)}**")
    lines.append(f"- Criterion: {finding.criterion}")
    lines.append(f"- Evidence: {finding.evidence}")
    if finding.figures:
        links = [
            f"[{name}]({link(figures[name], out_dir)})"
            if name in figures
            else f"{name} (not generated)"
            for name in finding.figures
        ]
        where = FIGURE_ROWS.get(finding.name)
        suffix = f" ({where})" if where else ""
        lines.append(f"- Figures: {', '.join(links)}{suffix}")
    return [*lines, ""]


def _counts(findings: Sequence[Finding]) -> str:
    counts: dict[str, int] = {}
    for finding in findings:
        counts[verdict(finding)] = counts.get(verdict(finding), 0) + 1
    listed = ", ".join(f"{n} {v}" for v, n in counts.items())
    return f"{listed} (of {len(findings)}); checked on {findings[0].scope}."


def section(
    rows: Sequence[Row],
    conditions: Mapping[str, Mapping[str, Any]],
    figures: Sequence[Path],
    out_dir: Path,
) -> list[str]:
    """Markdown lines: each group's findings with verdicts, criteria, evidence, figures.

    A run with one group reads as the paper's findings checked once; with several, each
    group has its own subsection, named by its conditions and the layers that set it
    apart. Conditions in no group are listed.
    """
    by_name = {Path(f).name: Path(f) for f in figures}
    checked = check_groups(rows, conditions)
    lines = ["## The paper's findings", ""]
    if not checked:
        return [
            *lines,
            "No condition plays VKC, OAC or MPC (a vehicle layer vkc, oac or mpc): the "
            "findings, which compare those controllers, are not checked.",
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
    if len(checked) == 1:
        group, findings = checked[0]
        if any(name.lower() != role for role, name in group.roles.items()):
            lines += [f"Played by: {group.label}.", ""]
        lines += [_counts(findings), ""]
        for number, finding in enumerate(findings, start=1):
            lines += _finding_lines(finding, f"### {number}.", by_name, out_dir)
        return lines
    apart = differing_layers([group for group, _ in checked])
    lines += [
        f"The conditions form {len(checked)} groups that differ in layers other than the "
        "vehicle's; the findings are checked in each.",
        "",
    ]
    for index, (group, findings) in enumerate(checked):
        what = f" ({apart[index]})" if apart[index] else ""
        lines += [f"### Group {index + 1}: {group.label}{what}", "", _counts(findings), ""]
        for number, finding in enumerate(findings, start=1):
            lines += _finding_lines(finding, f"#### {number}.", by_name, out_dir)
    return lines
