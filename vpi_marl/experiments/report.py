"""The experiment's report: per-condition summaries and the paper's findings checked.

Rows are the results store's episode dicts (:data:`vpi_marl.experiments.store.COLUMNS`).
A row whose ``error`` is not NULL is a failed episode: it is counted as a failure and
left out of every statistic. Metric values that are NULL (e.g. no post-encroachment
time because the second user never entered the conflict zone) or not finite are left
out of that metric's mean and standard deviation only; ``<metric>_n`` counts the values
used. Standard deviations are sample standard deviations (ddof = 1), None for fewer
than two values.

The paper's findings (Sec. VI-B, reported at d_front,0 = 21.5 m) are checked by
:func:`check_findings` on the rows at :data:`PAPER_D_FRONT` when the data has that
d_front,0, else on all rows (the paper says the other d_front,0 "follow a similar
pattern"). Each finding's criterion is stated in :data:`CRITERIA` and repeated in the
report; a finding is None (not enough data) when a controller or condition it needs is
missing, with the reason in its evidence.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vpi_marl.experiments.figures import (
    controller_label,
    order_controllers,
    quantitative_figure_name,
)

#: The d_front,0 of the paper's quantitative figure and findings [m].
PAPER_D_FRONT = 21.5
#: Finding 1: speeds at or above this are "high" [m/s].
HIGH_SPEED_MIN = 8.0
#: Finding 1: speeds at or below this are "low" [m/s].
LOW_SPEED_MAX = 4.0
#: Finding 5: largest spread (max - min) of the controllers' mean minimum distances over
#: the episodes where the pedestrian yields that still counts as "about the same" [m].
YIELD_DISTANCE_TOLERANCE = 0.2

#: The metrics summarised per condition: (column, heading in the report's table).
SUMMARY_METRICS: tuple[tuple[str, str], ...] = (
    ("min_distance", "min distance [m]"),
    ("mean_speed", "mean speed [m/s]"),
    ("max_abs_accel", "max \\|a\\| [m/s^2]"),
    ("waiting_time", "waiting [s]"),
    ("accepted_gap", "accepted gap [s]"),
    ("crossing_duration", "crossing [s]"),
    ("post_encroachment_time", "PET [s]"),
    ("mpc_infeasible_steps", "MPC fallback steps"),
)

#: The finding names, in the paper's order, with their criteria.
CRITERIA: dict[str, str] = {
    "vkc_collides_at_high_speed": (
        f"VKC's collision rate over its episodes at speeds >= {HIGH_SPEED_MIN:g} m/s is > 0 "
        f"and higher than over its episodes at speeds <= {LOW_SPEED_MAX:g} m/s "
        "(needs VKC episodes in both speed ranges)."
    ),
    "oac_safest_when_not_yielding": (
        "Over the pedestrians (condition and replicate, the same draws for every "
        "controller) who did not yield to any of VKC, OAC and MPC (yielded != "
        "'pedestrian', collisions included), OAC's mean minimum distance is larger than "
        "both VKC's and MPC's: a paired comparison (needs such pedestrians)."
    ),
    "mpc_smoother_than_oac": (
        "MPC's mean max |a| is lower than OAC's over all episodes, and lower in more than "
        "half of the (d_front,0, speed) conditions where both ran."
    ),
    "oac_efficient_high_mpc_efficient_low": (
        "At the highest speed in the data (which must be >= "
        f"{HIGH_SPEED_MIN:g} m/s, 10 m/s in the paper's grid) OAC's mean speed is higher "
        "than MPC's, and at the lowest speed (which must be <= "
        f"{LOW_SPEED_MAX:g} m/s, 2 m/s in the paper's grid) MPC's is higher than OAC's."
    ),
    "similar_distance_when_pedestrian_yields": (
        "Over the episodes where the pedestrian yielded (yielded = 'pedestrian'), the "
        "controllers' mean minimum distances lie within "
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
        "OAC is more efficient (higher mean speed) than MPC at high speed, MPC more "
        "efficient than OAC at low speed."
    ),
    "similar_distance_when_pedestrian_yields": (
        "When the pedestrian yields, all controllers show about the same minimum distance."
    ),
}

#: Keys of ``config`` read as the run's wall time [s], in this order.
WALL_TIME_KEYS: tuple[str, ...] = (
    "wall_time",
    "wall_time_s",
    "wall_seconds",
    "elapsed",
    "elapsed_s",
)

Row = Mapping[str, Any]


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


# ---------------------------------------------------------------------------------------
# Helpers


def _number(value: Any) -> float | None:
    if value is None or isinstance(value, str):
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def _mean(values: Sequence[float]) -> float | None:
    return math.fsum(values) / len(values) if values else None


def _std(values: Sequence[float]) -> float | None:
    if len(values) < 2:
        return None
    mean = math.fsum(values) / len(values)
    return math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (len(values) - 1))


def _values(rows: Iterable[Row], column: str) -> list[float]:
    return [v for row in rows if (v := _number(row.get(column))) is not None]


def _metric_mean(rows: Iterable[Row], column: str) -> float | None:
    return _mean(_values(rows, column))


def _collided(row: Row) -> bool:
    return bool(row.get("collided"))


def _rate(rows: Sequence[Row], test: Callable[[Row], bool]) -> float | None:
    return sum(1 for row in rows if test(row)) / len(rows) if rows else None


def valid_rows(rows: Iterable[Row]) -> list[Row]:
    """The rows of episodes that ran (``error`` is NULL)."""
    return [row for row in rows if row.get("error") is None]


def failed_rows(rows: Iterable[Row]) -> list[Row]:
    """The rows of failed episodes (``error`` is not NULL)."""
    return [row for row in rows if row.get("error") is not None]


def _controller(row: Row) -> str:
    return str(row["controller"]).lower()


def _f(value: float | None, digits: int = 2) -> str:
    if value is None:
        return "-"
    text = f"{value:.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100.0 * value:.0f}%"


# ---------------------------------------------------------------------------------------
# Summaries


def summarise(rows: Iterable[Row]) -> list[dict[str, Any]]:
    """One dict per (d_front, speed, controller), sorted (the paper's controllers first).

    Keys: d_front, speed, controller, episodes (stored rows, failures included), failures,
    valid, collisions, collision_rate, yield_pedestrian, yield_vehicle, yield_collision,
    yield_none (shares of the valid episodes; None when there are none), and for every
    metric of :data:`SUMMARY_METRICS` ``<metric>_mean``, ``<metric>_std`` and
    ``<metric>_n``.
    """
    groups: dict[tuple[float, float, str], list[Row]] = {}
    for row in rows:
        key = (float(row["d_front"]), float(row["speed"]), str(row["controller"]))
        groups.setdefault(key, []).append(row)
    rank = {name: i for i, name in enumerate(order_controllers(c for _, _, c in groups))}
    out = []
    for key in sorted(groups, key=lambda k: (k[0], k[1], rank[k[2]])):
        d_front, speed, controller = key
        group = groups[key]
        valid = valid_rows(group)
        summary: dict[str, Any] = {
            "d_front": d_front,
            "speed": speed,
            "controller": controller,
            "episodes": len(group),
            "failures": len(group) - len(valid),
            "valid": len(valid),
            "collisions": sum(1 for row in valid if _collided(row)),
            "collision_rate": _rate(valid, _collided),
        }
        for outcome in ("pedestrian", "vehicle", "collision", "none"):
            count = sum(1 for row in valid if row.get("yielded") == outcome)
            summary[f"yield_{outcome}"] = count / len(valid) if valid else None
        for column, _ in SUMMARY_METRICS:
            values = _values(valid, column)
            summary[f"{column}_mean"] = _mean(values)
            summary[f"{column}_std"] = _std(values)
            summary[f"{column}_n"] = len(values)
        out.append(summary)
    return out


def overall_summary(rows: Iterable[Row]) -> list[dict[str, Any]]:
    """One dict per controller over the whole grid (the paper's controllers first).

    Keys: condition, episodes (that ran), collision_rate, and the means of mean_speed,
    max_abs_accel, waiting_time and accepted_gap (None where undefined).
    """
    valid = valid_rows(rows)
    out = []
    for name in order_controllers(str(row["controller"]) for row in valid):
        ours = [row for row in valid if row["controller"] == name]
        out.append(
            {
                "condition": name,
                "episodes": len(ours),
                "collision_rate": _rate(ours, _collided),
                "mean_speed": _metric_mean(ours, "mean_speed"),
                "max_abs_accel": _metric_mean(ours, "max_abs_accel"),
                "waiting_time": _metric_mean(ours, "waiting_time"),
                "accepted_gap": _metric_mean(ours, "accepted_gap"),
            }
        )
    return out


# ---------------------------------------------------------------------------------------
# Findings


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


def _missing(rows: Iterable[Row], needed: Sequence[str]) -> list[str]:
    present = {_controller(row) for row in rows}
    return [name for name in needed if name not in present]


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


def _by_controller(rows: Iterable[Row], name: str) -> list[Row]:
    return [row for row in rows if _controller(row) == name]


def _finding_vkc_collisions(rows: list[Row], scope: str, figures: tuple[str, ...]) -> Finding:
    name = "vkc_collides_at_high_speed"
    if _missing(rows, ["vkc"]):
        return _undecided(name, "no VKC episodes", scope, figures)
    vkc = _by_controller(rows, "vkc")
    high = [row for row in vkc if float(row["speed"]) >= HIGH_SPEED_MIN]
    low = [row for row in vkc if float(row["speed"]) <= LOW_SPEED_MAX]
    if not high or not low:
        which = f">= {HIGH_SPEED_MIN:g}" if not high else f"<= {LOW_SPEED_MAX:g}"
        return _undecided(name, f"no VKC episodes at speeds {which} m/s", scope, figures)
    high_rate = _rate(high, _collided)
    low_rate = _rate(low, _collided)
    assert high_rate is not None and low_rate is not None
    per_speed = {
        speed: _rate([r for r in vkc if float(r["speed"]) == speed], _collided)
        for speed in sorted({float(r["speed"]) for r in vkc})
    }
    listed = ", ".join(f"{s:g} m/s: {_pct(rate)}" for s, rate in per_speed.items())
    supported = high_rate > 0.0 and high_rate > low_rate
    evidence = (
        f"VKC collision rate at speeds >= {HIGH_SPEED_MIN:g} m/s: {_pct(high_rate)} "
        f"({sum(map(_collided, high))} of {len(high)}); at speeds <= {LOW_SPEED_MAX:g} m/s: "
        f"{_pct(low_rate)} ({sum(map(_collided, low))} of {len(low)}). Per speed: {listed}."
    )
    details = {"high_rate": high_rate, "low_rate": low_rate, "per_speed": per_speed}
    return _decided(name, supported, evidence, scope, figures, details)


def _finding_oac_safest(rows: list[Row], scope: str, figures: tuple[str, ...]) -> Finding:
    name = "oac_safest_when_not_yielding"
    needed = ["vkc", "oac", "mpc"]
    missing = _missing(rows, needed)
    if missing:
        labels = ", ".join(map(controller_label, missing))
        return _undecided(name, f"no episodes of {labels}", scope, figures)
    by_pedestrian: dict[tuple[Any, ...], dict[str, Row]] = {}
    for row in rows:
        key = (row.get("d_front"), row.get("speed"), row.get("replicate"))
        by_pedestrian.setdefault(key, {})[_controller(row)] = row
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
        ours = _by_controller(not_yielding, controller)
        mean = _metric_mean(ours, "min_distance")
        if mean is None:
            label = controller_label(controller)
            return _undecided(
                name, f"no {label} episode where the pedestrian did not yield", scope, figures
            )
        means[controller], counts[controller] = mean, len(ours)
    supported = all(means["oac"] > means[other] for other in ("vkc", "mpc"))
    listed = ", ".join(f"{controller_label(c)} {means[c]:.2f} m (n = {counts[c]})" for c in needed)
    evidence = f"Mean minimum distance when the pedestrian did not yield: {listed}."
    return _decided(name, supported, evidence, scope, figures, {"means": means, "n": counts})


def _finding_mpc_smoother(rows: list[Row], scope: str, figures: tuple[str, ...]) -> Finding:
    name = "mpc_smoother_than_oac"
    missing = _missing(rows, ["oac", "mpc"])
    if missing:
        labels = ", ".join(map(controller_label, missing))
        return _undecided(name, f"no episodes of {labels}", scope, figures)
    overall = {c: _metric_mean(_by_controller(rows, c), "max_abs_accel") for c in ("oac", "mpc")}
    if overall["oac"] is None or overall["mpc"] is None:
        return _undecided(name, "no max |a| values for OAC or MPC", scope, figures)
    conditions = sorted({(float(r["d_front"]), float(r["speed"])) for r in rows})
    wins = 0
    compared = 0
    losses: list[str] = []
    for d_front, speed in conditions:
        cell = [r for r in rows if float(r["d_front"]) == d_front and float(r["speed"]) == speed]
        oac = _metric_mean(_by_controller(cell, "oac"), "max_abs_accel")
        mpc = _metric_mean(_by_controller(cell, "mpc"), "max_abs_accel")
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
    missing = _missing(rows, ["oac", "mpc"])
    if missing:
        labels = ", ".join(map(controller_label, missing))
        return _undecided(name, f"no episodes of {labels}", scope, figures)
    both = [r for r in rows if _controller(r) in ("oac", "mpc")]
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
    means: dict[float, dict[str, float | None]] = {}
    for speed in (high, low):
        at_speed = [r for r in both if float(r["speed"]) == speed]
        means[speed] = {
            c: _metric_mean(_by_controller(at_speed, c), "mean_speed") for c in ("oac", "mpc")
        }
    for speed, pair in means.items():
        for controller, mean in pair.items():
            if mean is None:
                label = controller_label(controller)
                return _undecided(name, f"no {label} episodes at {speed:g} m/s", scope, figures)
    high_oac, high_mpc = means[high]["oac"], means[high]["mpc"]
    low_oac, low_mpc = means[low]["oac"], means[low]["mpc"]
    assert high_oac is not None and high_mpc is not None
    assert low_oac is not None and low_mpc is not None
    oac_high = high_oac > high_mpc
    mpc_low = low_mpc > low_oac
    evidence = (
        f"Mean speed at {high:g} m/s: OAC {high_oac:.3f}, MPC {high_mpc:.3f} m/s "
        f"({'OAC' if oac_high else 'not OAC'} higher); at {low:g} m/s: OAC {low_oac:.3f}, "
        f"MPC {low_mpc:.3f} m/s ({'MPC' if mpc_low else 'not MPC'} higher)."
    )
    details = {"high_speed": high, "low_speed": low, "means": means}
    return _decided(name, oac_high and mpc_low, evidence, scope, figures, details)


def _finding_yield_distance(rows: list[Row], scope: str, figures: tuple[str, ...]) -> Finding:
    name = "similar_distance_when_pedestrian_yields"
    yielding = [row for row in rows if row.get("yielded") == "pedestrian"]
    controllers = order_controllers(_controller(row) for row in rows)
    means: dict[str, float] = {}
    counts: dict[str, int] = {}
    without: list[str] = []
    for controller in controllers:
        ours = _by_controller(yielding, controller)
        mean = _metric_mean(ours, "min_distance")
        if mean is None:
            without.append(controller_label(controller))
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
    listed = ", ".join(f"{controller_label(c)} {means[c]:.2f} m (n = {counts[c]})" for c in means)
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
    all rows. The criteria are :data:`CRITERIA`; controller names are matched
    case-insensitively ("vkc", "oac", "mpc").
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


# ---------------------------------------------------------------------------------------
# report.md


def verdict(finding: Finding) -> str:
    """The verdict in words: supported, not supported or not enough data."""
    if finding.supported is None:
        return "not enough data"
    return "supported" if finding.supported else "not supported"


def _cell(text: Any) -> str:
    """A markdown table cell: pipes escaped, newlines flattened."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _table(headers: Sequence[str], lines: Iterable[Sequence[Any]]) -> list[str]:
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(_cell(value) for value in line) + " |" for line in lines]
    return out


def _spread(summary: Mapping[str, Any], column: str) -> str:
    mean, std = summary[f"{column}_mean"], summary[f"{column}_std"]
    if mean is None:
        return "-"
    return _f(mean) if std is None else f"{_f(mean)} ± {_f(std)}"


def _wall_time(config: Mapping[str, Any]) -> float | None:
    for key in WALL_TIME_KEYS:
        value = _number(config.get(key))
        if value is not None:
            return value
    return None


def _link(path: Path, out_dir: Path) -> str:
    return Path(os.path.relpath(path, out_dir)).as_posix()


def write_report(
    rows: Iterable[Row],
    config: Mapping[str, Any],
    out_dir: str | Path,
    figures: Sequence[Path],
) -> Path:
    """Write ``out_dir/report.md`` and return its path.

    Sections: the configuration (``config`` as given), totals (episodes, failures and
    their errors, collisions, and the wall time when ``config`` has one of
    :data:`WALL_TIME_KEYS`), the per-condition table (:func:`summarise`), the findings
    (:func:`check_findings`) with verdicts, criteria, evidence and links to the figures
    that decide them, and every figure in ``figures`` (linked relative to ``out_dir``).
    """
    rows = list(rows)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    valid = valid_rows(rows)
    failed = failed_rows(rows)
    by_name = {Path(f).name: Path(f) for f in figures}
    lines = ["# Baseline experiment report", ""]

    lines += ["## Configuration", ""]
    if config:
        lines += _table(
            ["setting", "value"],
            [[f"`{key}`", json.dumps(value, default=str)] for key, value in config.items()],
        )
    else:
        lines.append("No configuration was recorded.")
    lines.append("")

    lines += ["## Totals", ""]
    collisions = sum(1 for row in valid if _collided(row))
    lines.append(f"- Episodes: {len(rows)} ({len(valid)} ran, {len(failed)} failed)")
    lines.append(f"- Collisions: {collisions} of {len(valid)} episodes that ran")
    wall = _wall_time(config)
    if wall is not None:
        lines.append(f"- Wall time: {wall:.1f} s")
    if failed:
        errors: dict[str, int] = {}
        for row in failed:
            last = (str(row["error"]).strip().splitlines() or [""])[-1]
            errors[last] = errors.get(last, 0) + 1
        lines.append("- Failed episodes are left out of every statistic. Their errors:")
        for message, count in sorted(errors.items(), key=lambda item: -item[1]):
            quoted = message.replace("`", "'")
            lines.append(f"  - {count} x `{quoted}`")
    lines.append("")

    lines += ["## Per condition", ""]
    lines.append(
        "Shares and rates are over the episodes that ran; metrics are mean ± sample "
        "standard deviation over the episodes where the metric is defined."
    )
    lines.append("")
    headers = [
        "d_front,0 [m]",
        "speed [m/s]",
        "controller",
        "episodes",
        "failed",
        "collision rate",
        "pedestrian yields",
        "vehicle yields",
        *(heading for _, heading in SUMMARY_METRICS),
    ]
    table_rows = [
        [
            f"{s['d_front']:g}",
            f"{s['speed']:g}",
            controller_label(s["controller"]),
            s["episodes"],
            s["failures"],
            _pct(s["collision_rate"]),
            _pct(s["yield_pedestrian"]),
            _pct(s["yield_vehicle"]),
            *(_spread(s, column) for column, _ in SUMMARY_METRICS),
        ]
        for s in summarise(rows)
    ]
    lines += _table(headers, table_rows) if table_rows else ["No episodes."]
    lines.append("")

    learned = set(config.get("learned") or {})
    lines += ["## Per condition, whole grid", ""]
    lines += _table(
        [
            "condition",
            "episodes",
            "collision rate",
            "mean speed [m/s]",
            "max \\|a\\| [m/s^2]",
            "waiting [s]",
            "accepted gap [s]",
        ],
        [
            [
                f"{s['condition']} (learned)"
                if s["condition"] in learned
                else controller_label(s["condition"]),
                s["episodes"],
                _pct(s["collision_rate"]),
                _f(s["mean_speed"]),
                _f(s["max_abs_accel"]),
                _f(s["waiting_time"]),
                _f(s["accepted_gap"]),
            ]
            for s in overall_summary(rows)
        ],
    )
    lines.append("")

    # The paper's findings are about its controllers: learned conditions are left out.
    findings = check_findings([row for row in rows if row["controller"] not in learned])
    lines += ["## The paper's findings", ""]
    if learned:
        lines += [f"Checked without the learned condition(s) {sorted(learned)}.", ""]
    counts = {v: sum(1 for f in findings if verdict(f) == v) for v in map(verdict, findings)}
    lines.append(
        ", ".join(f"{n} {v}" for v, n in counts.items())
        + f" (of {len(findings)}); checked on {findings[0].scope}."
    )
    lines.append("")
    for number, finding in enumerate(findings, start=1):
        lines.append(f"### {number}. {finding.statement}")
        lines.append("")
        lines.append(f"- Verdict: **{verdict(finding)}**")
        lines.append(f"- Criterion: {finding.criterion}")
        lines.append(f"- Evidence: {finding.evidence}")
        if finding.figures:
            links = [
                f"[{name}]({_link(by_name[name], out)})"
                if name in by_name
                else f"{name} (not generated)"
                for name in finding.figures
            ]
            where = FIGURE_ROWS.get(finding.name)
            suffix = f" ({where})" if where else ""
            lines.append(f"- Figures: {', '.join(links)}{suffix}")
        lines.append("")

    lines += ["## Figures", ""]
    if figures:
        for figure in figures:
            path = Path(figure)
            lines += [f"![{path.stem}]({_link(path, out)})", ""]
    else:
        lines += ["No figures were generated.", ""]

    report = out / "report.md"
    report.write_text("\n".join(lines).rstrip() + "\n")
    return report
