"""Crossing statistics measured from tracks: the same code for recorded and simulated ones.

Tracks are :class:`vpi_marl.vci.Clip` s (pedestrian states ``x, y, vx, vy``; vehicle
states ``x, y, psi, vel`` with the position at the contour's centre) in a frame of the
road, :class:`Road`: ``s`` along its axis, ``n`` across it (left of the direction
positive). A recorded clip's road is inferred from its vehicles (:func:`infer_road`);
a simulated one's is known (:func:`vpi_marl.simulated_tracks.simulated_road`).

What is measured, per pedestrian that crosses (:func:`crossings`): the time it stood at
the kerb (:func:`waiting_times`), the gaps it rejected and the one it accepted
(:func:`gap_decisions`, the paper's t_gap = d_front / v_veh, eq. 1), and the
post-encroachment time with each vehicle whose path it crossed
(:func:`post_encroachment_times`); the gaps rejected by each pedestrian that waited at
the kerb and did not cross in the clip (:func:`kerb_waits`: right-censored decisions);
and the speed of each vehicle that drives through the crossing (:func:`vehicle_speeds`).
The thresholds are the named constants below.

The geometry (lane width, vehicle contour, pedestrian radius, waiting area) is the
paper's (Table I, Sec. IV), not that of the preset a measurement is compared with: the
same code measures recorded tracks, whose road users are not a preset's, and a figure
of the data must not change with the preset it is set against (docs/validation.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from vpi_marl.params import PRESETS
from vpi_marl.vci import Clip, Track, check_fps

_PAPER = PRESETS["paper"]

#: A vehicle slower than this [m/s] is not moving: it neither shows the road's
#: direction nor offers a gap (a stopped, yielding vehicle offers none).
MOVING_SPEED = 1.0
#: A vehicle whose heading is within this angle [rad] (20 degrees) of the road's axis,
#: either way, drives along the road.
ALIGNED_ANGLE = math.radians(20.0)
#: Lane width [m] (the paper's W_lane): the road is the strip the moving vehicles' centres
#: cover, widened by half a lane on each side (:func:`infer_road`).
LANE_WIDTH = _PAPER.lane_width
#: A pedestrian slower than this [m/s] stands (waits).
STANDING_SPEED = 0.3
#: The kerb zone [m]: the strip this wide outside the road's edge, where a pedestrian
#: about to cross waits.
KERB_ZONE = 3.0
#: The decision distance [m]: a pedestrian judges the gaps from its first sample within
#: this of its kerb, or its first standing in the kerb zone if that comes sooner. The
#: paper's pedestrian judges them from the moment it reaches its waiting area
#: (InsideWait(), Sec. III-B), a circle of radius wait_tolerance = 0.5 m centred
#: wait_y = 0.5 m off the road edge: 1.0 m from the kerb. A vehicle that passes before
#: that is neither accepted nor rejected: the pedestrian was still walking up.
DECISION_DISTANCE = _PAPER.wait_tolerance - _PAPER.wait_y
#: The nominal vehicle contour [m] (the paper's 4.5 m x 2.0 m; the data gives its centre).
VEHICLE_LENGTH = _PAPER.vehicle_length
VEHICLE_WIDTH = _PAPER.vehicle_width
#: The pedestrian's radius R_p [m] (Table I).
PED_RADIUS = _PAPER.ped_radius
#: A road's crossing may lie up to this far [m] beyond its moving vehicles' extent along
#: it (a vehicle that stops short of the crossing to yield).
EXTENT_MARGIN = 10.0
#: Longer post-encroachment times [s] are not counted: the road users did not interact.
#: :func:`post_encroachment_times` pairs every crossing pedestrian with every vehicle that
#: passes its line in the clip, minutes apart in a recorded one; 10 s is well above the
#: gaps pedestrians accept (the paper's tau_gap, Table I; DUT's median accepted t_gap is
#: 4 s, docs/validation.md).
MAX_PET = 10.0


@dataclass(frozen=True)
class Road:
    """A straight road: its axis, its kerbs and the crossing's position along it.

    ``s`` (along the road from ``origin``, toward ``direction``) and ``n`` (across it,
    positive on the left) are the road's coordinates [m]; the kerbs are the lines
    ``n = -half_width`` and ``n = +half_width``; the crossing is the line ``s =
    crossing``.
    """

    origin: tuple[float, float]  #: a point of the axis [m]
    direction: tuple[float, float]  #: unit vector along the axis
    half_width: float  #: axis to each kerb [m]
    crossing: float  #: the crossing line's position along the axis, s [m]

    def __post_init__(self) -> None:
        norm = math.hypot(*self.direction)
        if not abs(norm - 1.0) < 1e-9:
            raise ValueError(f"direction = {self.direction!r}: expected a unit vector")
        if not (math.isfinite(self.half_width) and self.half_width > 0):
            raise ValueError(f"half_width = {self.half_width!r}: expected a width > 0 [m]")

    @property
    def angle(self) -> float:
        """The axis's heading [rad], in (-pi/2, pi/2] for an inferred road."""
        return math.atan2(self.direction[1], self.direction[0])

    def coordinates(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(s, n)`` of the points ``xy`` (rows ``x, y``) [m]."""
        ux, uy = self.direction
        dx, dy = xy[:, 0] - self.origin[0], xy[:, 1] - self.origin[1]
        return dx * ux + dy * uy, dy * ux - dx * uy


@dataclass(frozen=True)
class Crossing:
    """A pedestrian that crossed: where it came from and when it stepped onto the road."""

    pedestrian: int  #: its track's id
    side: int  #: the side it came from: -1 (n < 0) or +1
    arrival: float  #: time it came within KERB_ZONE of its kerb [s]
    decision: float  #: time it began to judge the gaps (DECISION_DISTANCE) [s]
    #: time it accepted a gap: its decision point, or its last sample standing after it [s]
    go: float
    step: float  #: time it stepped onto the road (first sample with |n| <= half_width) [s]
    waiting: float  #: time it stood (speed < STANDING_SPEED) in the kerb zone before [s]


@dataclass(frozen=True)
class KerbWait:
    """A pedestrian that waited at the kerb and did not cross in the clip.

    Its track starts outside the road and never reaches the road's axis; from its
    decision point (DECISION_DISTANCE) it stays in the kerb zone until ``end`` (it
    leaves the zone, steps onto the road, or its track ends) and stands there
    (speed < STANDING_SPEED) for ``waiting`` > 0 s. A pedestrian walking along the
    kerb without stopping did not wait.
    """

    pedestrian: int  #: its track's id
    side: int  #: the side it waited on: -1 (n < 0) or +1
    decision: float  #: time it began to judge the gaps [s]
    end: float  #: its last sample in the kerb zone [s]
    waiting: float  #: time it stood in the kerb zone from its decision to ``end`` [s]


@dataclass(frozen=True)
class GapDecision:
    """A gap a pedestrian at the kerb was offered by an approaching vehicle.

    ``gap`` is the paper's t_gap = d_front / v_veh (eq. 1) [s]: the vehicle's front (its centre
    plus half of VEHICLE_LENGTH) to the pedestrian's crossing line (the line across the
    road through the pedestrian), over the vehicle's speed.
    """

    pedestrian: int  #: the pedestrian's track id
    vehicle: int  #: the vehicle's track id
    gap: float  #: t_gap [s], when first offered (rejected) or when the pedestrian went (accepted)
    accepted: bool  #: the pedestrian started crossing in front of this vehicle
    time: float  #: when the gap was measured [s]
    distance: float  #: d_front then: the vehicle's front to the crossing line [m]


def infer_road(clip: Clip) -> Road:
    """The road of a recorded clip, from its vehicle and pedestrian tracks.

    Method: the samples of vehicles moving faster than MOVING_SPEED, their headings
    taken as axes (both directions of travel alike), give candidate directions: the
    mode of the headings (5-degree bins), refined as the axial mean of the samples
    within ALIGNED_ANGLE of it; then the mode of the samples left, and so on (a side
    road, a turn). A candidate's aligned samples give its axis (the middle of their
    lateral positions' 2nd to 98th percentiles) and its travelled way (that range),
    widened by half a LANE_WIDTH on each side: the kerbs. The pedestrian tracks that
    cross a candidate's axis within EXTENT_MARGIN of its aligned samples' extent along
    it are its crossings; the road is the candidate of the most crossings times that
    extent's length (a long road crossed by many, not the short straight piece of a
    turn), its crossing the median position of those tracks' first crossings.

    Raises:
        ValueError: naming the clip, when no vehicle moves or no pedestrian crosses.
    """
    moving = [v.states[v.states[:, 3] >= MOVING_SPEED] for v in clip.vehicles]
    samples = np.concatenate([m for m in moving if len(m)] or [np.zeros((0, 4))])
    if not len(samples):
        raise ValueError(
            f"clip {clip.name!r}: no vehicle moves faster than {MOVING_SPEED} m/s; its road "
            "cannot be inferred"
        )
    best: tuple[float, Road] | None = None
    while len(samples):
        road, aligned = _candidate(samples)
        s_aligned, _ = road.coordinates(samples[aligned, :2])
        low, high = s_aligned.min(), s_aligned.max()
        along = [
            s
            for track in clip.pedestrians
            if (s := _axis_crossing(road, track)) is not None
            and low - EXTENT_MARGIN <= s <= high + EXTENT_MARGIN
        ]
        score = len(along) * (high - low)
        if along and (best is None or score > best[0]):
            best = (score, replace(road, crossing=float(np.median(along))))
        samples = samples[~aligned]
    if best is None:
        raise ValueError(
            f"clip {clip.name!r}: no pedestrian track crosses a road inferred from its "
            "vehicles; its crossing cannot be placed"
        )
    return best[1]


def _candidate(samples: np.ndarray) -> tuple[Road, np.ndarray]:
    """The road of the samples' modal heading (crossing at s = 0) and which are aligned."""
    doubled = np.mod(2.0 * samples[:, 2], 2.0 * math.pi)
    counts, edges = np.histogram(doubled, bins=72, range=(0.0, 2.0 * math.pi))
    peak = 0.5 * (edges[counts.argmax()] + edges[counts.argmax() + 1])
    near = np.abs(np.angle(np.exp(1j * (doubled - peak)))) <= 2.0 * ALIGNED_ANGLE
    mean = np.exp(1j * doubled[near]).mean()
    angle = 0.5 * math.atan2(mean.imag, mean.real)
    if angle <= -0.5 * math.pi:
        angle += math.pi
    ux, uy = math.cos(angle), math.sin(angle)
    aligned = np.abs(np.cos(samples[:, 2] - angle)) >= math.cos(ALIGNED_ANGLE)
    aligned |= near  # the mode's own samples, whatever the refinement moved
    lateral = samples[aligned, 1] * ux - samples[aligned, 0] * uy
    low, high = np.percentile(lateral, [2.0, 98.0])
    centre = 0.5 * (low + high)
    road = Road((-centre * uy, centre * ux), (ux, uy), 0.5 * (high - low + LANE_WIDTH), 0.0)
    return road, aligned


def _axis_crossing(road: Road, track: Track) -> float | None:
    """Where along the road ``track`` first crosses its axis (n = 0), or None."""
    s, n = road.coordinates(track.states[:, :2])
    return _value_at_crossing(n, s)


def crossings(clip: Clip, road: Road, fps: float) -> list[Crossing]:
    """The pedestrians of ``clip`` that cross ``road``, in track order (frames at ``fps``).

    A pedestrian crosses when its track starts outside the road (|n| > half_width) and
    later reaches the axis (n = 0) from that side. It steps onto the road at its first
    sample inside the kerbs; it arrives at the kerb at its first sample within KERB_ZONE
    of its kerb; it decides from its first sample before the step within
    DECISION_DISTANCE of its kerb or standing in the kerb zone (the step if none); it
    waits for the time it spent in the kerb zone slower than STANDING_SPEED before it
    stepped.
    """
    check_fps(fps)
    return [v for v in _visits(clip, road, fps) if isinstance(v, Crossing)]


def kerb_waits(clip: Clip, road: Road, fps: float) -> list[KerbWait]:
    """The pedestrians of ``clip`` that waited at the kerb and did not cross (:class:`KerbWait`).

    Their rejected gaps are right-censored decisions (:func:`gap_decisions`): the
    pedestrians with the highest thresholds are the likeliest to be among them.
    """
    check_fps(fps)
    return [v for v in _visits(clip, road, fps) if isinstance(v, KerbWait)]


def _visits(clip: Clip, road: Road, fps: float) -> list[Crossing | KerbWait]:
    """The crossings and the kerb waits of ``clip``'s pedestrians, in track order."""
    visits = (_visit(track, road, fps) for track in clip.pedestrians)
    return [v for v in visits if v is not None]


def _visit(track: Track, road: Road, fps: float) -> Crossing | KerbWait | None:
    """The pedestrian's crossing (:func:`crossings`), its kerb wait (:class:`KerbWait`) or None."""
    _, n = road.coordinates(track.states[:, :2])
    side = 1 if n[0] > 0 else -1
    outside = side * n - road.half_width  # > 0 outside the road, on its own side
    if not outside[0] > 0:
        return None
    t = track.frames / fps
    in_zone = (outside > 0) & (outside <= KERB_ZONE)
    standing = in_zone & (np.hypot(track.states[:, 2], track.states[:, 3]) < STANDING_SPEED)
    deciding = standing | (in_zone & (outside <= DECISION_DISTANCE))
    on_road = np.flatnonzero(outside <= 0)
    if len(on_road) and (side * n[on_road[0] :] <= 0).any():
        step = int(on_road[0])
        arrival = int(np.argmax(in_zone[:step])) if in_zone[:step].any() else step
        first = int(np.argmax(deciding[:step])) if deciding[:step].any() else step
        stood = np.flatnonzero(standing[first:step])
        go = first + int(stood[-1]) if len(stood) else first
        waiting = float(np.diff(t[: step + 1])[standing[:step]].sum())
        arrival_t, decision, go_t, step_t = (float(t[i]) for i in (arrival, first, go, step))
        return Crossing(track.id, side, arrival_t, decision, go_t, step_t, waiting)
    if not deciding.any():
        return None
    first = int(np.argmax(deciding))
    left = np.flatnonzero(~in_zone[first:])
    end = first + int(left[0]) if len(left) else len(t)  # one past its last sample
    span = t[first : min(end + 1, len(t))]
    waiting = float(np.diff(span)[standing[first : first + len(span) - 1]].sum())
    if not waiting > 0:
        return None
    return KerbWait(track.id, side, float(t[first]), float(t[end - 1]), waiting)


def waiting_times(clip: Clip, road: Road, fps: float) -> np.ndarray:
    """Each crossing pedestrian's waiting time at the kerb [s] (:attr:`Crossing.waiting`).

    The time it stood (speed below STANDING_SPEED) within KERB_ZONE outside its kerb
    before it stepped onto the road; zero for one that did not stop.
    """
    return np.array([c.waiting for c in crossings(clip, road, fps)], dtype=float)


def gap_decisions(clip: Clip, road: Road, fps: float) -> list[GapDecision]:
    """The gaps each pedestrian at the kerb rejected and the one it accepted, by time.

    While a crossing pedestrian judges the gaps (from its decision point to its step
    onto the road, :func:`crossings`), a vehicle approaches when it moves at MOVING_SPEED
    or faster, along the road (heading within ALIGNED_ANGLE of the axis), between the
    kerbs, toward the pedestrian's crossing line with its front short of it. A vehicle
    whose front then reaches the line before the pedestrian steps is a rejected gap, its
    t_gap taken when it first approached in that time. At the step, the approaching
    vehicle of the smallest t_gap is the accepted gap (none if no vehicle approaches
    then). A pedestrian that waited and did not cross (:func:`kerb_waits`) rejected the
    vehicles whose front reached its line from its decision point to the end of its
    wait, and accepted none.
    """
    check_fps(fps)
    out: list[GapDecision] = []
    tracks = {track.id: track for track in clip.pedestrians}
    for visit in _visits(clip, road, fps):
        track = tracks[visit.pedestrian]
        t = track.frames / fps
        last = visit.step if isinstance(visit, Crossing) else visit.end
        step, go = (visit.step, visit.go) if isinstance(visit, Crossing) else (math.inf, math.inf)
        window = (t >= visit.decision) & (t <= last)
        at_kerb = Track(track.id, track.frames[window], track.states[window])
        accepted: GapDecision | None = None
        for vehicle in clip.vehicles:
            decision = _vehicle_decision(step, go, at_kerb, vehicle, road, fps)
            if decision is None:
                continue
            if not decision.accepted:
                out.append(decision)
            elif accepted is None or decision.gap < accepted.gap:
                accepted = decision
        if accepted is not None:
            out.append(accepted)
    return sorted(out, key=lambda d: (d.pedestrian, d.time, d.accepted))


def _vehicle_decision(
    step: float, go: float, at_kerb: Track, vehicle: Track, road: Road, fps: float
) -> GapDecision | None:
    """The gap ``vehicle`` offered the pedestrian ``at_kerb``, or None if it offered none.

    ``at_kerb`` is the pedestrian's track while it judges the gaps; ``step`` the time it
    stepped onto the road (inf: it did not). A rejected gap (the vehicle's front reached
    the line before the step), or a candidate for the accepted one (the vehicle
    approached at the step), as :func:`gap_decisions` says.
    """
    common, mine, theirs = np.intersect1d(at_kerb.frames, vehicle.frames, return_indices=True)
    if not len(common):
        return None
    s_ped, _ = road.coordinates(at_kerb.states[mine, :2])
    state = vehicle.states[theirs]
    s_veh, n_veh = road.coordinates(state[:, :2])
    heading = np.cos(state[:, 2] - road.angle)
    front = np.sign(heading) * (s_ped - s_veh) - 0.5 * VEHICLE_LENGTH
    approaching = (
        (state[:, 3] >= MOVING_SPEED)
        & (np.abs(heading) >= math.cos(ALIGNED_ANGLE))
        & (np.abs(n_veh) <= road.half_width)
        & (front > 0)
    )
    first = np.flatnonzero(approaching)
    if not len(first):
        return None
    gap = front / np.maximum(state[:, 3], MOVING_SPEED)
    times = common / fps
    k = int(first[0])
    if ((front[k:] <= 0) & (times[k:] < step)).any():
        accepted = False
    elif times[-1] == step and approaching[-1]:
        k, accepted = int(np.searchsorted(times, go)), True
    else:
        return None
    return GapDecision(
        at_kerb.id, vehicle.id, float(gap[k]), accepted, float(times[k]), float(front[k])
    )


def vehicle_speeds(clip: Clip, road: Road) -> np.ndarray:
    """The initial speed [m/s] of each vehicle of ``clip`` that drives through the crossing.

    A vehicle drives through when its centre crosses the line ``s = crossing`` between
    the kerbs, heading along the road (within ALIGNED_ANGLE); its initial speed is its
    speed at its first such sample (where it comes into view on the road): what the
    simulator's initial (and desired) vehicle speed stands for. A vehicle slower than
    MOVING_SPEED then is left out. One value per vehicle, in track order.
    """
    out = []
    for vehicle in clip.vehicles:
        s, n = road.coordinates(vehicle.states[:, :2])
        on_road = (np.abs(n) <= road.half_width) & (
            np.abs(np.cos(vehicle.states[:, 2] - road.angle)) >= math.cos(ALIGNED_ANGLE)
        )
        ahead = s - road.crossing < 0
        if not ((ahead[:-1] != ahead[1:]) & on_road[:-1] & on_road[1:]).any():
            continue
        speed = float(vehicle.states[int(np.argmax(on_road)), 3])
        if speed >= MOVING_SPEED:
            out.append(speed)
    return np.array(out, dtype=float)


def post_encroachment_times(clip: Clip, road: Road, fps: float) -> np.ndarray:
    """Post-encroachment times [s] of the crossing pedestrians with the vehicles.

    PET is "the time from the end of encroachment of the first road user to the time
    the second road user actually arrives at the potential point of collision" (Allen,
    Shin and Cooper, "Analysis of traffic conflicts and collisions", Transportation
    Research Record 667, 1978). The conflict area of a crossing pedestrian and a vehicle
    is where the pedestrian's path crosses the vehicle's: the vehicle's lateral position
    n_c as it passes the pedestrian's median position along the road while on it, and
    the pedestrian's position s_c as it passes n_c. The pedestrian occupies the area
    while |n - n_c| < VEHICLE_WIDTH / 2 + PED_RADIUS, the vehicle while |s - s_c| <
    VEHICLE_LENGTH / 2 + PED_RADIUS (its contour, nominal, against the pedestrian's
    body). PET is the second one's entry minus the first one's exit, when both are in
    the tracks, the two did not occupy the area together, and it is at most MAX_PET.
    One value per pair, in pedestrian then vehicle order.

    This is not the episode metric ``post_encroachment_time``
    (:func:`vpi_marl.metrics.episode_metrics`), whose conflict area is the whole lane
    (0 <= y <= W_lane) because the simulator knows it: here the pedestrian occupies the
    narrower strip of the vehicle's width (the data gives no lanes), so it leaves sooner
    and enters later, and this PET is longer (docs/validation.md).
    """
    out = []
    tracks = {track.id: track for track in clip.pedestrians}
    for crossing in crossings(clip, road, fps):
        ped = tracks[crossing.pedestrian]
        t_ped = ped.frames / fps
        s_ped, n_ped = road.coordinates(ped.states[:, :2])
        on_road = (t_ped >= crossing.step) & (np.abs(n_ped) <= road.half_width)
        s_star = float(np.median(s_ped[on_road]))
        for vehicle in clip.vehicles:
            t_veh = vehicle.frames / fps
            s_veh, n_veh = road.coordinates(vehicle.states[:, :2])
            n_c = _value_at_crossing(s_veh - s_star, n_veh)
            if n_c is None or abs(n_c) > road.half_width:
                continue
            after = t_ped >= crossing.step
            s_c = _value_at_crossing((n_ped - n_c)[after], s_ped[after])
            if s_c is None:
                continue
            ped_in = _occupation(t_ped, np.abs(n_ped - n_c), 0.5 * VEHICLE_WIDTH + PED_RADIUS)
            veh_in = _occupation(t_veh, np.abs(s_veh - s_c), 0.5 * VEHICLE_LENGTH + PED_RADIUS)
            pet = _pet(ped_in, veh_in)
            if pet is not None and pet <= MAX_PET:
                out.append(pet)
    return np.array(out, dtype=float)


def _value_at_crossing(signal: np.ndarray, value: np.ndarray) -> float | None:
    """``value`` interpolated where ``signal`` first changes side of 0, or None."""
    change = np.flatnonzero((signal[:-1] < 0) != (signal[1:] < 0))
    if not len(change):
        return None
    i = int(change[0])
    w = signal[i] / (signal[i] - signal[i + 1])
    return float(value[i] + w * (value[i + 1] - value[i]))


def _occupation(
    t: np.ndarray, distance: np.ndarray, limit: float
) -> tuple[float | None, float | None] | None:
    """The first time interval with ``distance < limit``: ``(entry, exit)``, or None.

    Entry and exit are interpolated between samples; None when the track starts (entry)
    or ends (exit) inside.
    """
    inside = distance < limit
    if not inside.any():
        return None
    first = int(np.argmax(inside))
    outside_after = np.flatnonzero(~inside[first:])
    last = first + int(outside_after[0]) - 1 if len(outside_after) else len(t) - 1

    def cross(i: int, j: int) -> float:  # between sample i (one side) and j (the other)
        w = (distance[i] - limit) / (distance[i] - distance[j])
        return float(t[i] + w * (t[j] - t[i]))

    entry = cross(first - 1, first) if first > 0 else None
    exit_ = cross(last, last + 1) if last < len(t) - 1 else None
    return entry, exit_


def _pet(
    ped: tuple[float | None, float | None] | None,
    veh: tuple[float | None, float | None] | None,
) -> float | None:
    """Second entry minus first exit, if both are observed and the two do not overlap."""
    if ped is None or veh is None:
        return None
    for (_, first_exit), (second_entry, _) in ((ped, veh), (veh, ped)):
        if first_exit is not None and second_entry is not None and first_exit <= second_entry:
            return second_entry - first_exit
    return None
