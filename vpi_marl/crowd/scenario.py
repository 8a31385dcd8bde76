"""Crowd scenarios: the road, who appears on it, and each episode's draw.

A crowd scenario is a layer of the ``scenario`` kind (:mod:`vpi_marl.kinds`) whose
``sample(rng, options)`` returns a :class:`CrowdScenario` (several pedestrians and
vehicles) instead of the one-on-one :class:`~vpi_marl.scenario.Scenario`; it carries
its :class:`Road`, which is how an engine tells the two apart (:func:`is_crowd`). The
one-on-one engines refuse it; :mod:`vpi_marl.crowd_crossing_v0` runs it.

Coordinates are the paper's: x along the road, the crossing at x = 0, y across it, the
road occupying ``0 <= y <= lanes * lane_width``, lane 0 the near one. A vehicle's state
``s`` is in its lane's frame: along its direction of travel, 0 at the crossing line, so
a vehicle of a lane driving toward -x is at world x = -s (:meth:`Road.world_x`).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.params import MIN_SPEED_CHANCE, Params, speed_chance
from vpi_marl.scenario import check_option_keys, finite_option, occluder_bounds
from vpi_marl.settings import Settings, setting

#: The most pedestrians and vehicles a crowd scenario may place.
MAX_PEDESTRIANS = 50
MAX_VEHICLES = 16
#: Spacing [m] of the spawn slots on a kerb (a pedestrian's diameter, 0.54 m, and a
#: hand's breadth), and their rows behind the start line.
SLOT_SPACING = 0.7
SLOT_ROWS = 3
#: Gap [m] between parked cars, and their length and width [m] (a small car).
PARKED_GAP = 1.0
PARKED_LENGTH, PARKED_WIDTH = 4.0, 1.8
#: The :class:`~vpi_marl.params.Params` fields a crowd's road sets (:meth:`Road.params`).
ROAD_PARAMS = ("num_lanes", "lane_width")


@dataclass(frozen=True)
class Road:
    """The lanes: their count, width and directions (+1 toward +x, -1 toward -x)."""

    lane_width: float
    directions: tuple[int, ...]

    @property
    def lanes(self) -> int:
        """The number of lanes."""
        return len(self.directions)

    @property
    def width(self) -> float:
        """The road's width [m]."""
        return self.lanes * self.lane_width

    def params(self, params: Params) -> Params:
        """``params`` with this road's lane count and width."""
        return dataclasses.replace(params, num_lanes=self.lanes, lane_width=self.lane_width)

    def world_x(self, lane: Any, s: Any) -> Any:
        """World x of lane-frame position ``s`` in ``lane`` (an index or an array)."""
        return np.asarray(self.directions)[lane] * s


@dataclass(frozen=True)
class CrowdSettings(Settings):
    """Who appears at the crossing; the desired speeds and gap thresholds are the preset's.

    Pedestrians start on spawn slots on their kerb within the crosswalk (``x`` within
    ``crosswalk_width / 2`` of the crossing line, up to three rows behind the paper's
    start line), walking toward the road at their desired speed, each from its own spawn
    time drawn uniformly from ``[0, spawn_window]`` (the engine lets it appear then, or
    once its slot is clear of the pedestrians walking through it). Vehicles drive in
    every lane, the first of each with its front bumper ``first_distance`` from the
    crossing line, the others behind it at front-to-front time headways drawn from
    ``[headway_min, headway_max]`` at their own speeds (drawn from ``[speed_min,
    speed_max]``, also their desired speed).
    """

    lanes: int = setting(2, "-", "number of lanes", ge=1, le=4)
    lane_width: float = setting(3.2, "m", "lane width", ge=2.5, le=4.5)
    traffic: str = setting(
        "two_way",
        "-",
        "'two_way': the near half of the lanes (the middle one too, for an odd count) "
        "toward +x, the others toward -x; 'one_way': every lane toward +x",
        choices=("two_way", "one_way"),
    )
    pedestrians_near: int = setting(3, "-", "pedestrians starting at the near kerb", ge=0)
    pedestrians_far: int = setting(3, "-", "pedestrians starting at the far kerb", ge=0)
    vehicles_per_lane: int = setting(1, "-", "vehicles in each lane", ge=0)
    crosswalk_width: float = setting(4.0, "m", "width of the crosswalk the spawns fill", ge=0.7)
    spawn_window: float = setting(3.0, "s", "spawn times are drawn from [0, this]", ge=0.0)
    first_distance_min: float = setting(
        15.0, "m", "first vehicle of a lane: front bumper to the crossing, at least", ge=0.0
    )
    first_distance_max: float = setting(35.0, "m", "... at most", ge=0.0)
    headway_min: float = setting(1.5, "s", "front-to-front time headway, at least", gt=0.0)
    headway_max: float = setting(3.5, "s", "... at most", gt=0.0)
    speed_min: float = setting(6.0, "m/s", "vehicle speed, at least", ge=0.0)
    speed_max: float = setting(10.0, "m/s", "vehicle speed, at most", ge=0.0)
    parked_cars: int = setting(
        0, "-", "parked cars on the near kerb's side, upstream of the crosswalk", ge=0, le=4
    )
    desired_speeds: tuple[float, ...] | None = setting(
        None,
        "m/s",
        "the pedestrians' desired speed v0 ~ N(mean, std): (mean, std) for both kerbs, or "
        "(near mean, near std, far mean, far std); None: the preset's ped_speed_mean and "
        "ped_speed_std",
        ge=0.0,
    )
    gap_thresholds: tuple[float, ...] | None = setting(
        None,
        "s",
        "their gap threshold tau_gap ~ N(mean, std), given as desired_speeds is; None: the "
        "preset's gap_mean and gap_std",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        for low, high in (
            ("first_distance_min", "first_distance_max"),
            ("headway_min", "headway_max"),
            ("speed_min", "speed_max"),
        ):
            if getattr(self, low) > getattr(self, high):
                raise ValueError(
                    f"{low} = {getattr(self, low)!r} exceeds {high} = {getattr(self, high)!r}"
                )
        for name in ("desired_speeds", "gap_thresholds"):
            given = getattr(self, name)
            if given is not None and len(given) not in (2, 4):
                raise ValueError(
                    f"{name} = {list(given)!r}: expected (mean, std) or (near mean, near std, "
                    "far mean, far std)"
                )
            if given is not None and min(given[1::2]) < 0.0:
                raise ValueError(f"{name} = {list(given)!r}: a standard deviation is negative")
        capacity = kerb_capacity(self.crosswalk_width)
        for name in ("pedestrians_near", "pedestrians_far"):
            if getattr(self, name) > capacity:
                raise ValueError(
                    f"{name} = {getattr(self, name)}: at most {capacity} fit on a kerb of "
                    f"crosswalk_width = {self.crosswalk_width:g} m (slots {SLOT_SPACING} m "
                    f"apart, {SLOT_ROWS} rows); widen the crosswalk"
                )
        n_ped = self.pedestrians_near + self.pedestrians_far
        if not 1 <= n_ped <= MAX_PEDESTRIANS:
            raise ValueError(
                f"pedestrians_near + pedestrians_far = {n_ped}: expected 1 to "
                f"{MAX_PEDESTRIANS} pedestrians"
            )
        n_veh = self.lanes * self.vehicles_per_lane
        if n_veh > MAX_VEHICLES:
            raise ValueError(
                f"lanes x vehicles_per_lane = {self.lanes} x {self.vehicles_per_lane} = "
                f"{n_veh}: at most {MAX_VEHICLES} vehicles"
            )

    @property
    def road(self) -> Road:
        """The road these settings lay out."""
        if self.traffic == "one_way":
            directions = (1,) * self.lanes
        else:
            near = (self.lanes + 1) // 2
            directions = (1,) * near + (-1,) * (self.lanes - near)
        return Road(self.lane_width, directions)


def slot_columns(crosswalk_width: float) -> int:
    """How many columns of spawn slots fit across a crosswalk this wide [m]."""
    return int(crosswalk_width / SLOT_SPACING + 1e-9)


def kerb_capacity(crosswalk_width: float) -> int:
    """How many spawn slots a kerb has within a crosswalk this wide [m]."""
    return SLOT_ROWS * slot_columns(crosswalk_width)


@dataclass(frozen=True, eq=False)
class CrowdScenario:
    """One episode's initial conditions: ``(n_ped,)`` and ``(n_veh,)`` arrays."""

    ped_x: np.ndarray  #: start x [m]
    ped_y: np.ndarray  #: start y [m]
    from_far_side: np.ndarray  #: bool: starts at the far kerb (crosses toward -y)
    spawn_time: np.ndarray  #: when it appears, once its disc is clear of the others' [s]
    ped_desired_speed: np.ndarray  #: v0 [m/s]
    gap_threshold: np.ndarray  #: tau_gap [s]
    veh_lane: np.ndarray  #: int: its lane
    veh_s: np.ndarray  #: lane-frame reference position s [m] (see the module)
    vehicle_speed: np.ndarray  #: initial and desired speed [m/s]
    occluders: tuple[tuple[float, float, float, float], ...] = ()

    @property
    def n_ped(self) -> int:
        """The number of pedestrians."""
        return len(self.ped_x)

    @property
    def n_veh(self) -> int:
        """The number of vehicles."""
        return len(self.veh_s)

    def check_layout(self, params: Params, road: Road) -> None:
        """Raise ValueError unless every value is valid and every road user starts clear.

        Positions, spawn times and gap thresholds must be finite (spawn times >= 0),
        desired speeds in ``(0, ped_max_speed]``, vehicle speeds in ``[v_min, v_max]``,
        occluders finite boxes with ``x_min < x_max`` and ``y_min < y_max``; pedestrians'
        discs (radius R_p) must not overlap each other, a vehicle or an occluder;
        vehicles must be in a lane of ``road`` and not overlap in it. The message names
        the field or the road users.
        """
        r = params.ped_radius
        if self.veh_lane.size and not (
            (self.veh_lane >= 0).all() and (self.veh_lane < road.lanes).all()
        ):
            raise ValueError(f"veh_lane = {self.veh_lane.tolist()}: lanes are 0..{road.lanes - 1}")
        self._check_values(params)
        boxes = [(f"vehicle_{j}", box) for j, box in enumerate(self.vehicle_boxes(params, road))]
        boxes += [
            (f"occluders[{n}]", occluder_bounds(n, box)) for n, box in enumerate(self.occluders)
        ]
        for i in range(self.n_ped):
            x, y = float(self.ped_x[i]), float(self.ped_y[i])
            for name, (x_min, x_max, y_min, y_max) in boxes:
                if x_min - r < x < x_max + r and y_min - r < y < y_max + r:
                    raise ValueError(
                        f"pedestrian_{i} starts at {(x, y)!r}, inside {name} "
                        f"{(x_min, x_max, y_min, y_max)!r}; it must start clear of it"
                    )
        dx = self.ped_x[:, None] - self.ped_x[None, :]
        dy = self.ped_y[:, None] - self.ped_y[None, :]
        close = np.triu(np.hypot(dx, dy) < 2.0 * r, k=1)
        if close.any():
            i, j = (int(n) for n in np.argwhere(close)[0])
            raise ValueError(
                f"pedestrian_{i} and pedestrian_{j} start {math.hypot(dx[i, j], dy[i, j]):.3f} m "
                f"apart: their discs (radius {r} m) overlap; spawns must be at least "
                f"{2 * r:g} m apart"
            )
        for lane in range(road.lanes):
            in_lane = np.flatnonzero(self.veh_lane == lane)
            order = in_lane[np.argsort(-self.veh_s[in_lane])]
            for ahead, behind in itertools.pairwise(order):
                gap = (self.veh_s[ahead] - params.rear_overhang) - (
                    self.veh_s[behind] + params.front_overhang
                )
                if gap <= 0.0:
                    ds = self.veh_s[ahead] - self.veh_s[behind]
                    raise ValueError(
                        f"vehicle_{ahead} starts {ds:.3f} m ahead of vehicle_{behind} in lane "
                        f"{lane}, so they overlap by {abs(gap):.3f} m: vehicles of a lane must "
                        "start with a gap > 0 between bumpers"
                    )

    def _check_values(self, params: Params) -> None:
        """Raise ValueError naming the first field, agent and value out of its range."""
        v0, v = np.asarray(self.ped_desired_speed, float), np.asarray(self.vehicle_speed, float)
        spawn = np.asarray(self.spawn_time, float)
        fields = (
            ("ped_x", "pedestrian", self.ped_x, np.isfinite(self.ped_x), "finite [m]"),
            ("ped_y", "pedestrian", self.ped_y, np.isfinite(self.ped_y), "finite [m]"),
            ("spawn_time", "pedestrian", spawn, np.isfinite(spawn) & (spawn >= 0.0), ">= 0 [s]"),
            (
                "ped_desired_speed",
                "pedestrian",
                v0,
                (v0 > 0.0) & (v0 <= params.ped_max_speed),
                f"in (0, ped_max_speed] = (0, {params.ped_max_speed}] m/s",
            ),
            (
                "gap_threshold",
                "pedestrian",
                self.gap_threshold,
                np.isfinite(self.gap_threshold),
                "finite [s]",
            ),
            ("veh_s", "vehicle", self.veh_s, np.isfinite(self.veh_s), "finite [m]"),
            (
                "vehicle_speed",
                "vehicle",
                v,
                (v >= params.v_min) & (v <= params.v_max),
                f"in [v_min, v_max] = [{params.v_min}, {params.v_max}] m/s",
            ),
        )
        for name, role, values, valid, allowed in fields:
            bad = np.flatnonzero(~np.asarray(valid))
            if bad.size:
                i = int(bad[0])
                raise ValueError(
                    f"{name}[{i}] = {float(values[i])!r} ({role}_{i}): must be {allowed}"
                )

    def vehicle_boxes(self, params: Params, road: Road) -> list[tuple[float, float, float, float]]:
        """Each vehicle's rectangle ``(x_min, x_max, y_min, y_max)`` at t = 0 [m]."""
        out = []
        half = 0.5 * params.vehicle_width
        for lane, s in zip(self.veh_lane.tolist(), self.veh_s.tolist(), strict=True):
            ends = (
                road.world_x(lane, s - params.rear_overhang),
                road.world_x(lane, s + params.front_overhang),
            )
            centre = (lane + 0.5) * road.lane_width
            out.append((float(min(ends)), float(max(ends)), centre - half, centre + half))
        return out


#: The draws ``CrowdCrossing.sample`` lets ``options`` fix: the paper's grid variables.
CROWD_OPTION_KEYS = ("d_front", "vehicle_speed")


class CrowdCrossing:
    """``crowd_crossing``: pedestrians from both kerbs, traffic in every lane.

    Each episode draws, from its generator and in this order: the pedestrians' slots
    (a permutation per kerb), spawn times, tau_gap and v0 (normal distributions, v0
    redrawn into ``(0, ped_max_speed]``), then each lane's first
    distance and each vehicle's speed and (behind the first) headway. ``options`` may
    fix the paper's grid variables (:data:`CROWD_OPTION_KEYS`): ``d_front``, the first
    vehicle of every lane's front bumper to the crossing line [m], and
    ``vehicle_speed``, every vehicle's initial and desired speed [m/s] (the followers
    keep their headways at it); everything is drawn all the same, so fixing one leaves
    the other draws as they were.

    Raises:
        ValueError: for vehicle speeds outside the preset's ``[v_min, v_max]``, or a
            desired-speed distribution (:func:`check_desired_speeds`) that cannot be
            drawn into ``(0, ped_max_speed]``.
    """

    option_keys: tuple[str, ...] = CROWD_OPTION_KEYS

    def __init__(self, params: Params, settings: CrowdSettings | None = None) -> None:
        self.params = params
        self.settings = settings or CrowdSettings()
        self.road = self.settings.road
        s = self.settings
        if s.speed_min < params.v_min or s.speed_max > params.v_max:
            raise ValueError(
                f"speed_min = {s.speed_min!r}, speed_max = {s.speed_max!r}: vehicle speeds "
                f"must lie in the preset's [v_min, v_max] = [{params.v_min}, {params.v_max}] m/s"
            )
        check_desired_speeds(s.desired_speeds, params)
        self.n_ped = s.pedestrians_near + s.pedestrians_far
        self.n_veh = s.lanes * s.vehicles_per_lane
        self.occluders = parked_cars(s, self.params)
        #: each vehicle's lane, lane by lane, the front-most of each first
        self.veh_lane = np.repeat(np.arange(s.lanes), s.vehicles_per_lane)
        #: where a vehicle's rear bumper has cleared the crosswalk [m] (lane frame)
        self.clear_x = 0.5 * s.crosswalk_width + params.ped_radius

    def sample(self, rng: np.random.Generator, options: Mapping[str, Any]) -> CrowdScenario:
        """One episode's draw (see the class)."""
        if options:
            check_option_keys(options, self.option_keys)
        p, s, road = self.params, self.settings, self.road
        fixed_front = fixed_speed = None
        if "d_front" in options:
            fixed_front = finite_option("d_front", options["d_front"])
            if fixed_front < 0.0:
                raise ValueError(f"options['d_front'] = {fixed_front!r}: must be >= 0 [m]")
        if "vehicle_speed" in options:
            fixed_speed = finite_option("vehicle_speed", options["vehicle_speed"])
            if not p.v_min <= fixed_speed <= p.v_max:
                raise ValueError(
                    f"options['vehicle_speed'] = {fixed_speed!r}: must lie in [v_min, v_max] "
                    f"= [{p.v_min}, {p.v_max}] m/s"
                )
        xs, ys, far = [], [], []
        columns = slot_columns(s.crosswalk_width)
        for count, from_far in ((s.pedestrians_near, False), (s.pedestrians_far, True)):
            slots = rng.permutation(columns * SLOT_ROWS)[:count]
            column, row = slots % columns, slots // columns
            x = (column - 0.5 * (columns - 1)) * SLOT_SPACING
            depth = p.ped_start_y - row * SLOT_SPACING  # y < 0: behind the near kerb
            xs.append(x)
            ys.append(road.width - depth if from_far else depth)
            far.append(np.full(count, from_far))
        spawn = rng.uniform(0.0, s.spawn_window, self.n_ped)
        far_side = np.concatenate(far)
        gap_mean, gap_std = per_kerb(s.gap_thresholds, (p.gap_mean, p.gap_std), far_side)
        gap = rng.normal(gap_mean, gap_std)
        v0_mean, v0_std = per_kerb(s.desired_speeds, (p.ped_speed_mean, p.ped_speed_std), far_side)
        v0 = rng.normal(v0_mean, v0_std)
        redraw = ~((v0 > 0.0) & (v0 <= p.ped_max_speed))
        while redraw.any():
            v0[redraw] = rng.normal(v0_mean[redraw], v0_std[redraw])
            redraw = ~((v0 > 0.0) & (v0 <= p.ped_max_speed))
        lanes: list[int] = []
        positions: list[float] = []
        speeds: list[float] = []
        for lane in range(road.lanes):
            front = -rng.uniform(s.first_distance_min, s.first_distance_max)
            if fixed_front is not None:
                front = -fixed_front
            for _ in range(s.vehicles_per_lane):
                speed = rng.uniform(s.speed_min, s.speed_max)
                if fixed_speed is not None:
                    speed = fixed_speed
                if positions and lanes[-1] == lane:
                    spacing = rng.uniform(s.headway_min, s.headway_max) * speed
                    front -= max(spacing, p.vehicle_length + 1.0)
                lanes.append(lane)
                positions.append(front - p.front_overhang)
                speeds.append(speed)
        return CrowdScenario(
            np.concatenate(xs),
            np.concatenate(ys),
            far_side,
            spawn,
            v0,
            gap,
            np.array(lanes, dtype=np.int64),
            np.array(positions, dtype=float),
            np.array(speeds, dtype=float),
            self.occluders,
        )


def check_desired_speeds(given: tuple[float, ...] | None, params: Params) -> None:
    """Raise ValueError unless each kerb's v0 ~ N(mean, std) can be drawn as sampled.

    Each mean must lie in ``(0, ped_max_speed]`` (as the preset's ``ped_speed_mean``), and
    a draw must land there with a chance of at least
    :data:`~vpi_marl.params.MIN_SPEED_CHANCE`; ``given`` None: the preset's, which
    :class:`~vpi_marl.params.Params` checks.
    """
    if given is None:
        return
    name, values, high = "desired_speeds", given, params.ped_max_speed
    for mean, std in zip(values[::2], values[1::2], strict=True):
        if not 0.0 < mean <= high:
            raise ValueError(
                f"{name} = {list(values)!r}: the mean {mean!r} must lie in (0, ped_max_speed] "
                f"= (0, {high}] m/s"
            )
        if speed_chance(mean, std, high) < MIN_SPEED_CHANCE:
            raise ValueError(
                f"{name} = {list(values)!r}: the std {std!r} is too wide; a draw of "
                f"N({mean!r}, {std!r}) must lie in (0, ped_max_speed] = (0, {high}] m/s with "
                f"a chance of at least {MIN_SPEED_CHANCE:g}"
            )


def per_kerb(
    given: tuple[float, ...] | None, preset: tuple[float, float], far_side: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(mean, std)`` per pedestrian from a (mean, std) or per-kerb setting, else the preset's."""
    values = preset if given is None else given
    near, far = values[:2], values[2:] or values[:2]
    mean = np.where(far_side, far[0], near[0])
    std = np.where(far_side, far[1], near[1])
    return mean, std


def parked_cars(
    settings: CrowdSettings, params: Params
) -> tuple[tuple[float, float, float, float], ...]:
    """The parked cars: in a row beside the near kerb, upstream of the crosswalk (x < 0).

    Each ``PARKED_LENGTH`` x ``PARKED_WIDTH`` m, ``PARKED_GAP`` m apart, the first
    ``PARKED_GAP`` m short of the crosswalk, their road side 0.2 m off the kerb (y = 0).
    """
    out = []
    x_max = -0.5 * settings.crosswalk_width - PARKED_GAP
    for _ in range(settings.parked_cars):
        out.append((x_max - PARKED_LENGTH, x_max, -0.2 - PARKED_WIDTH, -0.2))
        x_max -= PARKED_LENGTH + PARKED_GAP
    return tuple(out)


def refuse_road_params(overrides: Mapping[str, Any]) -> None:
    """Raise ValueError if ``overrides`` (parameters by name) set a :data:`ROAD_PARAMS` field.

    A crowd's road is its scenario's, so such an override would be ignored.
    """
    given = [name for name in ROAD_PARAMS if name in overrides]
    if given:
        raise ValueError(
            f"{given[0]} = {overrides[given[0]]!r}: a crowd's road is its scenario's, so "
            f"{' and '.join(ROAD_PARAMS)} cannot be set as parameters; set the scenario's "
            "lanes and lane_width (e.g. crowd_crossing:lanes=3,lane_width=4.0)"
        )


def is_crowd(sampler: Any) -> bool:
    """Whether a scenario layer is a crowd scenario (it carries a :class:`Road`)."""
    return isinstance(getattr(sampler, "road", None), Road)


@hookimpl
def register_scenarios(register: Register) -> None:
    """Register ``crowd_crossing``."""
    register("crowd_crossing", CrowdCrossing, settings=CrowdSettings)
