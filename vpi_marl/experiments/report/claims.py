"""The paper's claims about its grid, each checked at every d_front,0 and on the whole grid.

:data:`CLAIMS` lists every finding of the paper (Sec. VI), the example episode's two
(:mod:`~vpi_marl.experiments.report.example`) first, each with the paper's words, the
statistic and the criterion. :func:`check_findings` checks the grid's claims on rows
whose ``condition`` is the controller it plays ("vkc", "oac", "mpc", ignoring case):
one row per claim per d_front,0 in the data, plus one on all of them when there are
several (the paper: the other d_front,0 "follow a similar pattern").

The pedestrian of replicate k in a (d_front,0, speed) cell is the same draw for every
condition (tau_gap and v0), so comparisons between controllers are paired: the
difference is taken per pedestrian and the pedestrians are resampled
(:mod:`~vpi_marl.experiments.report.intervals`). Rates get Wilson intervals. The
initial gap of a pedestrian is eq. 1 at t = 0, exactly d_front,0 / speed (the front
bumper starts d_front,0 from the crossing line at the initial speed). Where a store
has no ``efficiency`` (written before it was measured), the efficiency claims use the
mean speed.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from vpi_marl.experiments.config import PAPER_CONTROLLERS
from vpi_marl.experiments.report.common import Row, valid_rows
from vpi_marl.experiments.report.example import CROSSING_START, VEHICLE_STOPPED
from vpi_marl.experiments.report.example import PAPER_CROSSING_START as _START
from vpi_marl.experiments.report.example import START_TOLERANCE as _START_TOL
from vpi_marl.experiments.report.example import STOPPED_SPEED as _STOPPED
from vpi_marl.experiments.report.intervals import DEFAULT_SEED, generator
from vpi_marl.experiments.report.verdicts import (
    Check,
    Estimate,
    Side,
    combine,
    count_estimate,
    difference_estimate,
    mean_estimate,
    rate_estimate,
    undecided,
)

#: Speeds at or above this are "high" [m/s].
HIGH_SPEED_MIN = 8.0
#: Speeds at or below this are "low" [m/s].
LOW_SPEED_MAX = 4.0
#: Largest paired difference of mean minimum distances that is "almost the same" [m].
YIELD_DISTANCE_TOLERANCE = 0.2
#: The minimum distance of a yielding pedestrian in the paper's Fig. 5 [m]: the kerb's
#: waiting area (y = -0.5 m) to the vehicle's right side (y = 0.6 m).
PAPER_YIELD_DISTANCE = 1.1
#: "Most likely": the share of yielding episodes must exceed this.
MOST_LIKELY = 0.5


@dataclass(frozen=True)
class Claim:
    """One finding of the paper, as the verdict table checks it."""

    name: str  #: identifier
    title: str  #: short, for the table
    words: str  #: the paper's words
    source: str  #: where the paper says it
    statistic: str  #: what is computed
    criterion: str  #: when it holds, does not hold, cannot tell


_PAIRED = (
    "paired over the pedestrians (replicate k of a cell is the same draw for every controller)"
)

#: Every finding of the paper, in its order.
CLAIMS: tuple[Claim, ...] = (
    Claim(
        CROSSING_START,
        "example: crossing starts at about 2.2 s",
        "around t = 2.2 s, t_gap > tau_gap, which made the pedestrian switch from waiting "
        "state to crossing state",
        "Sec. VI-A, Fig. 4",
        "the crossing start time of the example episode (MPC, 16.5 m, 10 m/s, tau_gap "
        "4.27 s, v0 1.59 m/s), simulated with the run's preset; one deterministic episode",
        f"holds within {_START_TOL:g} s of {_START:g} s, else does not hold",
    ),
    Claim(
        VEHICLE_STOPPED,
        "example: the vehicle is fully stopped while the pedestrian crosses",
        "the pedestrian was crossing the road while the vehicle was fully stopped and "
        "waiting for the pedestrian to complete the crossing",
        "Sec. VI-A, Fig. 4",
        "the example's largest vehicle speed while the pedestrian's body overlaps the "
        "vehicle's lane (-R_p < y < W_lane + R_p); the authors' code stays at about 0.15 m/s",
        f"holds at or below {_STOPPED:g} m/s, else does not hold",
    ),
    Claim(
        "yield_when_threshold_exceeds_initial_gap",
        "the pedestrian yields when tau_gap exceeds the initial gap",
        "if the threshold of tau_gap was larger than the gap estimated at the time when the "
        "vehicle was initialized, most likely the pedestrian decided to wait and yield to "
        "the vehicle",
        "Sec. VI-B, safety",
        "per controller, the share of the episodes with tau_gap > d_front,0 / speed (the "
        "initial gap, eq. 1 at t = 0) in which the pedestrian yielded (yielded = "
        "'pedestrian'), Wilson interval",
        f"holds when every controller's interval lies above {MOST_LIKELY:.0%}; does not "
        "hold when one lies at or below it",
    ),
    Claim(
        "similar_distance_when_pedestrian_yields",
        "equal minimum distance when the pedestrian yields",
        "In these cases [the pedestrian yields], the minimum distances were almost the same",
        "Sec. VI-B, safety",
        "over the pedestrians who yielded to every controller, the paired differences of "
        f"the minimum distance between each two controllers [m], {_PAIRED}",
        f"holds when every interval lies within +-{YIELD_DISTANCE_TOLERANCE:g} m; does not "
        "hold when one lies wholly outside",
    ),
    Claim(
        "yield_distance_value",
        "that distance is about 1.1 m (road edge to the vehicle's side)",
        "which is approximately equal to the distance from the road edge to the vehicle's "
        "right side",
        "Sec. VI-B, safety; Fig. 5 row 1 (about 1.1 m)",
        "the mean minimum distance over the same pedestrians (each one's mean over the "
        "controllers) [m], bootstrap",
        f"holds when the interval lies within {PAPER_YIELD_DISTANCE:g} +- "
        f"{YIELD_DISTANCE_TOLERANCE:g} m; does not hold when it lies wholly outside",
    ),
    Claim(
        "oac_safest_when_not_yielding",
        "OAC safest when the pedestrian does not yield",
        "For the cases of pedestrian not yielding, the OAC was comparatively safer than the "
        "other two",
        "Sec. VI-B, safety",
        "over the pedestrians who yielded to none of VKC, OAC and MPC (collisions "
        f"included), the mean minimum distance of OAC minus VKC's and minus MPC's [m], {_PAIRED}",
        "holds when both intervals lie above 0; does not hold when one lies at or below 0",
    ),
    Claim(
        "vkc_collides_at_high_speed",
        "VKC collides at high speed",
        "for the VKC, collision happened in some cases when the vehicle's initial/desired "
        "speed v_0,veh is relatively high",
        "Sec. VI-B, safety",
        f"VKC's collision rate at speeds >= {HIGH_SPEED_MIN:g} m/s (Wilson), and its "
        f"excess over the rate at speeds <= {LOW_SPEED_MAX:g} m/s (bootstrap, independent "
        "samples)",
        "holds when VKC collides at the high speeds and the excess's interval lies above "
        "0; does not hold when it never collides there or the excess lies at or below 0",
    ),
    Claim(
        "oac_mpc_never_collide",
        "OAC and MPC never collide",
        "Note that for the VKC, collision happened in some cases (Fig. 5 shows collision "
        "results, the suffix -C, for VKC only)",
        "Sec. VI-B, safety; Fig. 5",
        "OAC's and MPC's collision rates, Wilson interval (its upper end bounds the rate)",
        "holds with no collision; one collision does not hold",
    ),
    Claim(
        "vkc_most_efficient",
        "VKC most efficient",
        "The VKC had the highest efficiency because it didn't react to the pedestrian at all",
        "Sec. VI-B, efficiency",
        "the mean efficiency (mean of min(v, v_0,veh) / v_0,veh over an episode) of VKC "
        f"minus OAC's and minus MPC's, {_PAIRED}",
        "holds when both intervals lie above 0; does not hold when one lies at or below 0",
    ),
    Claim(
        "oac_more_efficient_at_high_speed",
        "OAC more efficient than MPC at high speed",
        "the OAC outperformed the MPC at high speed v_0,veh",
        "Sec. VI-B, efficiency",
        "at the grid's highest speed (which must be >= "
        f"{HIGH_SPEED_MIN:g} m/s), the mean efficiency of OAC minus MPC's, {_PAIRED}",
        "holds when the interval lies above 0; does not hold when it lies at or below 0",
    ),
    Claim(
        "mpc_more_efficient_at_low_speed",
        "MPC more efficient than OAC at low speed",
        "but [the OAC] was outperformed by the MPC as the v_0,veh decreases",
        "Sec. VI-B, efficiency",
        "at the grid's lowest speed (which must be <= "
        f"{LOW_SPEED_MAX:g} m/s), the mean efficiency of MPC minus OAC's, {_PAIRED}",
        "holds when the interval lies above 0; does not hold when it lies at or below 0",
    ),
    Claim(
        "mpc_smoother_than_oac",
        "MPC smoother than OAC in every condition",
        "The MPC was always smoother than the OAC in general",
        "Sec. VI-B, smoothness",
        f"in every (d_front,0, speed) cell, the mean max |a| of OAC minus MPC's [m/s^2], {_PAIRED}",
        "holds when every cell's interval lies above 0; does not hold when one lies at or below 0",
    ),
)
#: The claims by name.
CLAIMS_BY_NAME: dict[str, Claim] = {claim.name: claim for claim in CLAIMS}


def role_label(role: str) -> str:
    """A controller's name as the paper writes it: ``"VKC"``."""
    return role.upper()


class Grid:
    """The episodes of each controller, one entry per pedestrian (d_front,0, speed, replicate).

    ``value(role, column)`` is NaN where the controller has no episode of that
    pedestrian or the metric is NULL; ``yielded`` is 1.0 where the pedestrian yielded
    (``yielded = 'pedestrian'``), 0.0 where it did not.
    """

    COLUMNS = ("collided", "min_distance", "efficiency", "mean_speed", "max_abs_accel")

    def __init__(self, rows: Iterable[Row]) -> None:
        """``rows``: episodes that ran, each ``condition`` one of "vkc", "oac", "mpc"."""
        rows = list(rows)
        keys = sorted({(float(r["d_front"]), float(r["speed"]), int(r["replicate"])) for r in rows})
        index = {key: i for i, key in enumerate(keys)}
        size = len(keys)
        self.d_front = np.array([k[0] for k in keys], dtype=float)
        self.speed = np.array([k[1] for k in keys], dtype=float)
        self.gap_threshold = np.full(size, np.nan)
        self.roles = [c for c in PAPER_CONTROLLERS if any(str(r["condition"]) == c for r in rows)]
        self._values: dict[tuple[str, str], np.ndarray] = {
            (role, column): np.full(size, np.nan)
            for role in self.roles
            for column in (*self.COLUMNS, "yielded")
        }
        for row in rows:
            role = str(row["condition"])
            i = index[(float(row["d_front"]), float(row["speed"]), int(row["replicate"]))]
            for column in self.COLUMNS:
                value = row.get(column)
                if column == "collided" and value is not None:  # NULL: not known, not 0
                    value = 1.0 if value else 0.0
                if value is not None and not isinstance(value, str):
                    self._values[(role, column)][i] = float(value)
            if row.get("yielded") is not None:
                self._values[(role, "yielded")][i] = float(row["yielded"] == "pedestrian")
            if row.get("gap_threshold") is not None:
                self.gap_threshold[i] = float(row["gap_threshold"])
        efficiency = [self._values[(r, "efficiency")] for r in self.roles]
        #: the efficiency claims' column: ``mean_speed`` for a store without efficiency
        self.efficiency = (
            "efficiency" if any(np.isfinite(e).any() for e in efficiency) else "mean_speed"
        )
        #: decimals shown for the efficiency claims' statistic
        self.digits = 3 if self.efficiency == "efficiency" else 2

    def value(self, role: str, column: str) -> np.ndarray:
        """``column`` of ``role`` per pedestrian (NaN where there is none)."""
        return self._values[(role, column)]

    def played(self, role: str) -> np.ndarray:
        """Where ``role`` has an episode."""
        found: np.ndarray = np.isfinite(self._values[(role, "collided")])
        return found


_Statistic = Callable[[Grid, np.ndarray, np.random.Generator], "list[Estimate] | str"]


def _missing(grid: Grid, needed: Sequence[str]) -> str | None:
    absent = [role_label(r) for r in needed if r not in grid.roles]
    return f"no episodes of {', '.join(absent)}" if absent else None


def _paired(
    grid: Grid,
    where: np.ndarray,
    pairs: Sequence[tuple[str, str]],
    column: str,
    rng: np.random.Generator,
    side: Side,
    unit: str,
    digits: int,
) -> list[Estimate]:
    """Per pair (a, b): the mean of a - b of ``column`` over the pedestrians in ``where``."""
    out = []
    for a, b in pairs:
        diff = grid.value(a, column) - grid.value(b, column)
        values = diff[where & np.isfinite(diff)]
        label = f"{role_label(a)} - {role_label(b)}"
        out.append(mean_estimate(label, values, rng, side, unit=unit, digits=digits))
    return out


def _yield_rule(grid: Grid, where: np.ndarray, rng: np.random.Generator) -> list[Estimate] | str:
    above = where & (grid.gap_threshold > grid.d_front / grid.speed)
    out = []
    for role in grid.roles:
        yielded = grid.value(role, "yielded")[above]
        yielded = yielded[np.isfinite(yielded)]
        k, n = int(yielded.sum()), int(yielded.size)
        out.append(rate_estimate(role_label(role), k, n, Side(100.0 * MOST_LIKELY)))
    if not any(e.n for e in out):
        return "no episode whose tau_gap exceeds the initial gap"
    return out


def _yielding_to_all(grid: Grid, where: np.ndarray) -> np.ndarray:
    chosen = where.copy()
    for role in grid.roles:
        chosen &= grid.value(role, "yielded") == 1.0
        chosen &= np.isfinite(grid.value(role, "min_distance"))
    return chosen


def _similar_distance(
    grid: Grid, where: np.ndarray, rng: np.random.Generator
) -> list[Estimate] | str:
    if len(grid.roles) < 2:
        return "needs at least two of VKC, OAC and MPC"
    tol = YIELD_DISTANCE_TOLERANCE
    pairs = list(itertools.combinations(grid.roles, 2))
    chosen = _yielding_to_all(grid, where)
    return _paired(grid, chosen, pairs, "min_distance", rng, Side(-tol, tol), "m", 2)


def _distance_value(grid: Grid, where: np.ndarray, rng: np.random.Generator) -> list[Estimate]:
    chosen = _yielding_to_all(grid, where)
    per_pedestrian = np.mean([grid.value(r, "min_distance")[chosen] for r in grid.roles], axis=0)
    side = Side(PAPER_YIELD_DISTANCE - YIELD_DISTANCE_TOLERANCE,
                PAPER_YIELD_DISTANCE + YIELD_DISTANCE_TOLERANCE)  # fmt: skip
    return [mean_estimate("mean", per_pedestrian, rng, side, unit="m")]


def _oac_safest(grid: Grid, where: np.ndarray, rng: np.random.Generator) -> list[Estimate] | str:
    if reason := _missing(grid, PAPER_CONTROLLERS):
        return reason
    chosen = where.copy()
    for role in grid.roles:
        chosen &= grid.value(role, "yielded") == 0.0
    pairs = [("oac", "vkc"), ("oac", "mpc")]
    return _paired(grid, chosen, pairs, "min_distance", rng, Side(0.0), "m", 2)


def _vkc_collides(grid: Grid, where: np.ndarray, rng: np.random.Generator) -> list[Estimate] | str:
    if reason := _missing(grid, ["vkc"]):
        return reason
    collided = grid.value("vkc", "collided")
    played = where & grid.played("vkc")
    high = collided[played & (grid.speed >= HIGH_SPEED_MIN)]
    low = collided[played & (grid.speed <= LOW_SPEED_MAX)]
    if not high.size:
        return f"no VKC episodes at speeds >= {HIGH_SPEED_MIN:g} m/s"
    label = f"VKC at >= {HIGH_SPEED_MIN:g} m/s"
    out = [count_estimate(label, int(high.sum()), int(high.size), some=True)]
    if low.size:
        label = f"excess over <= {LOW_SPEED_MAX:g} m/s"
        out.append(difference_estimate(label, high, low, rng, Side(0.0), digits=3))
    return out


def _never_collide(grid: Grid, where: np.ndarray, rng: np.random.Generator) -> list[Estimate] | str:
    present = [r for r in ("oac", "mpc") if r in grid.roles]
    if not present:
        return "no episodes of OAC or MPC"
    out = []
    for role in present:
        collided = grid.value(role, "collided")[where & grid.played(role)]
        k, n = int(collided.sum()), int(collided.size)
        out.append(count_estimate(role_label(role), k, n, some=False))
    return out


def _efficiency_label(grid: Grid, estimates: list[Estimate]) -> list[Estimate]:
    if grid.efficiency == "efficiency":
        return estimates
    return [replace(e, label=f"{e.label} (mean speed; no efficiency stored)") for e in estimates]


def _vkc_most_efficient(
    grid: Grid, where: np.ndarray, rng: np.random.Generator
) -> list[Estimate] | str:
    others = [r for r in ("oac", "mpc") if r in grid.roles]
    if "vkc" not in grid.roles or not others:
        return _missing(grid, ["vkc"]) or "no episodes of OAC or MPC"
    pairs = [("vkc", other) for other in others]
    found = _paired(grid, where, pairs, grid.efficiency, rng, Side(0.0), "", grid.digits)
    return _efficiency_label(grid, found)


def _at_extreme_speed(high: bool) -> _Statistic:
    def statistic(grid: Grid, where: np.ndarray, rng: np.random.Generator) -> list[Estimate] | str:
        if reason := _missing(grid, ["oac", "mpc"]):
            return reason
        speeds = np.unique(grid.speed[where])
        speed = float(speeds.max() if high else speeds.min())
        out_of_range = speed < HIGH_SPEED_MIN if high else speed > LOW_SPEED_MAX
        if out_of_range:
            listed = ", ".join(f"{s:g}" for s in speeds)
            bound = f">= {HIGH_SPEED_MIN:g}" if high else f"<= {LOW_SPEED_MAX:g}"
            return f"needs a speed {bound} m/s (speeds: {listed} m/s)"
        pair = ("oac", "mpc") if high else ("mpc", "oac")
        at_speed = where & (grid.speed == speed)
        found = _paired(grid, at_speed, [pair], grid.efficiency, rng, Side(0.0), "", grid.digits)
        found = [replace(e, label=f"{e.label} at {speed:g} m/s") for e in found]
        return _efficiency_label(grid, found)

    return statistic


def _mpc_smoother(grid: Grid, where: np.ndarray, rng: np.random.Generator) -> list[Estimate] | str:
    if reason := _missing(grid, ["oac", "mpc"]):
        return reason
    cells = sorted(set(zip(grid.d_front[where].tolist(), grid.speed[where].tolist(), strict=True)))
    several = len({d for d, _ in cells}) > 1
    out = []
    for d_front, speed in cells:
        cell = where & (grid.d_front == d_front) & (grid.speed == speed)
        (found,) = _paired(
            grid, cell, [("oac", "mpc")], "max_abs_accel", rng, Side(0.0), "m/s^2", 2
        )
        label = f"{d_front:g} m, {speed:g} m/s" if several else f"{speed:g} m/s"
        out.append(replace(found, label=label))
    return out


#: Each grid claim's statistic.
STATISTICS: dict[str, _Statistic] = {
    "yield_when_threshold_exceeds_initial_gap": _yield_rule,
    "similar_distance_when_pedestrian_yields": _similar_distance,
    "yield_distance_value": _distance_value,
    "oac_safest_when_not_yielding": _oac_safest,
    "vkc_collides_at_high_speed": _vkc_collides,
    "oac_mpc_never_collide": _never_collide,
    "vkc_most_efficient": _vkc_most_efficient,
    "oac_more_efficient_at_high_speed": _at_extreme_speed(high=True),
    "mpc_more_efficient_at_low_speed": _at_extreme_speed(high=False),
    "mpc_smoother_than_oac": _mpc_smoother,
}
#: The claims about who yields: they need each episode's one-on-one encounter.
ENCOUNTER_CLAIMS: tuple[str, ...] = (
    "yield_when_threshold_exceeds_initial_gap",
    "similar_distance_when_pedestrian_yields",
    "yield_distance_value",
    "oac_safest_when_not_yielding",
)
NO_ENCOUNTER = (
    "no episode has a one-on-one encounter (who yielded is NULL: crowd episodes have "
    "several pedestrians, whose metrics are the road-user section's)"
)
#: The claims checked on the grid, in the paper's order.
GRID_CLAIMS: tuple[str, ...] = tuple(c.name for c in CLAIMS if c.name in STATISTICS)


def scopes(rows: Iterable[Row]) -> list[str]:
    """The scopes of the grid's rows: each d_front,0 (``"21.5"``), then ``"all"`` if several."""
    fronts = sorted({float(row["d_front"]) for row in rows})
    return [f"{d:g}" for d in fronts] + (["all"] if len(fronts) > 1 else [])


def check_findings(rows: Iterable[Row], seed: int = DEFAULT_SEED) -> list[Check]:
    """The grid's claims at every d_front,0 and on all of them, from ``rows``.

    Failed episodes are left out; a row's ``condition`` names the controller it plays
    (other rows are not used). The rows come claim by claim, in the order of
    :func:`scopes`; each row's bootstraps draw from its own generator, seeded with
    ``seed`` and the row's claim and scope (:func:`intervals.generator`), so that a row's
    interval does not depend on which other rows there are.
    """
    valid = [
        {**row, "condition": str(row["condition"]).lower()}
        for row in valid_rows(rows)
        if str(row["condition"]).lower() in PAPER_CONTROLLERS
    ]
    if not valid:
        return [undecided(name, "all", "no successful episodes") for name in GRID_CLAIMS]
    grid = Grid(valid)
    out = []
    checked = scopes(valid)
    encounters = any(row.get("yielded") is not None for row in valid)
    for name in GRID_CLAIMS:
        if name in ENCOUNTER_CLAIMS and not encounters:
            out += [undecided(name, scope, NO_ENCOUNTER) for scope in checked]
            continue
        for scope in checked:
            where = np.ones(grid.d_front.size, dtype=bool)
            if scope != "all":
                where = grid.d_front == float(scope)
            found = STATISTICS[name](grid, where, generator(seed, f"{name}:{scope}"))
            if isinstance(found, str):
                out.append(undecided(name, scope, found))
            else:
                out.append(combine(name, scope, found))
    return out
