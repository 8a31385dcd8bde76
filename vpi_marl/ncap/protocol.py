"""The Euro NCAP pedestrian tests: their geometry, speed grids, colour bands and points.

The tests of the AEB VRU test protocol v4.5.1 (Euro NCAP, 2024; the default,
``"v4.5.1"``) and of the 2026 Crash Avoidance - Frontal Collisions protocol v1.1
(``"2026"``), as the open OpenSCENARIO encoding of both (vectorgrp/OSC-NCAP-scenarios)
sets them: the target's start offset from the vehicle's centreline, its acceleration
distance and speed, the impact location as a share of the vehicle's width measured from
the side the target comes from, and the vehicle's test speeds. Where the 2026 protocol
differs: speeds in steps of 10 km/h (CPLA from 10 km/h) and CPNA-50 added. CPNCO-50's
child runs out from behind two parked cars (:func:`parked_cars`), which hide it from
the vehicle until its line of sight is clear (:mod:`vpi_marl.track`).

In this model's frame the vehicle drives along +x in the near lane and the near kerb is
at y < 0: right-hand traffic, so the nearside is the low-y side. The target is the
model's pedestrian (a disc of radius R_p), the vehicle the preset's rectangle; impact
locations are shares of the preset's vehicle width. Not modelled: night runs, the
protocol's tolerances, the child's smaller body (CPNCO's target is the preset's disc
too; the parked cars are placed for the child's 0.298 m width along the road).

The colour of a test point follows the speed reduction achieved, as a share of the test
speed: Green avoided (or touched at standstill), then Yellow >= 75 %, Orange >= 50 %,
Brown >= 25 %, Red below; it scores 1, 0.75, 0.5, 0.25 or 0 of the point's value. These
bands and factors are an approximation (the VRU assessment protocol's exact rules and
per-speed points are not applied): the score of a test is the mean factor over its
speeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vpi_marl.params import Params
from vpi_marl.scenario import Scenario
from vpi_marl.world import CROSSING_X

#: The protocol versions: the AEB VRU test protocol v4.5.1 and the 2026 one.
PROTOCOLS: tuple[str, ...] = ("v4.5.1", "2026")
#: Full names, for reports.
PROTOCOL_NAMES = {
    "v4.5.1": "Euro NCAP AEB/LSS VRU Systems test protocol v4.5.1 (2024)",
    "2026": "Euro NCAP Crash Avoidance - Frontal Collisions protocol v1.1 (2026)",
}
KMH = 1.0 / 3.6  #: km/h in m/s
#: Time after the nominal impact that a run goes on [s] (a braking vehicle's last metres).
RUN_ON = 5.0


@dataclass(frozen=True)
class NcapTest:
    """One pedestrian test: the target's path and the vehicle's speeds by protocol."""

    name: str  #: e.g. "CPNA-25"
    side: str  #: "nearside", "farside" (crossing) or "along" (longitudinal)
    target_speed_kmh: float  #: the target's walking speed [km/h]
    acceleration_distance: float  #: G: distance over which it reaches its speed [m]
    impact: float  #: impact location [% of the vehicle width from the target's side]
    speeds_kmh: dict[str, tuple[float, ...]]  #: the vehicle's test speeds by protocol
    start_offset: float = 0.0  #: lateral start from the vehicle's centreline [m] (crossing)
    steady_distance: float = 0.0  #: walk at full speed before the impact [m] (along)
    obstructed: bool = False  #: the target starts behind two parked cars (CPNCO)

    @property
    def scenario_name(self) -> str:
        """The registered scenario: ``ncap_cpna_25`` for CPNA-25."""
        return "ncap_" + self.name.lower().replace("-", "_")

    @property
    def target_speed(self) -> float:
        """The target's speed [m/s]."""
        return self.target_speed_kmh * KMH

    @property
    def path(self) -> str:
        """The target layer's path: "across" or "along"."""
        return "along" if self.side == "along" else "across"

    def speeds(self, protocol: str) -> tuple[float, ...]:
        """The test speeds [km/h] of ``protocol`` (empty if the test is not in it)."""
        return self.speeds_kmh.get(checked_protocol(protocol), ())

    def speeds_in(self, protocol: str) -> tuple[float, ...]:
        """The test speeds [km/h] of ``protocol``; ValueError if the test is not in it."""
        speeds = self.speeds(protocol)
        if not speeds:
            raise ValueError(
                f"{self.name} is not a test of protocol {protocol}; protocols with it: "
                f"{sorted(self.speeds_kmh)}"
            )
        return speeds


def _steps(low: int, high: int, step: int) -> tuple[float, ...]:
    return tuple(float(v) for v in range(low, high + 1, step))


V451_SPEEDS, V2026_SPEEDS = _steps(10, 60, 5), _steps(10, 60, 10)
BOTH = {"v4.5.1": V451_SPEEDS, "2026": V2026_SPEEDS}

#: The tests, by name, in the protocols' order.
TESTS: dict[str, NcapTest] = {
    test.name: test
    for test in (
        NcapTest("CPNA-25", "nearside", 5.0, 1.0, 25.0, BOTH, start_offset=4.0),
        NcapTest("CPNA-50", "nearside", 5.0, 1.0, 50.0, {"2026": V2026_SPEEDS}, start_offset=4.0),
        NcapTest("CPNA-75", "nearside", 5.0, 1.0, 75.0, BOTH, start_offset=4.0),
        NcapTest("CPFA-50", "farside", 8.0, 1.5, 50.0, BOTH, start_offset=6.0),
        NcapTest("CPNCO-50", "nearside", 5.0, 1.0, 50.0, BOTH, start_offset=4.0, obstructed=True),
        NcapTest(
            "CPLA-50",
            "along",
            5.0,
            1.0,
            50.0,
            {"v4.5.1": _steps(20, 60, 5), "2026": V2026_SPEEDS},
            steady_distance=10.0,
        ),
    )
}


def checked_protocol(protocol: str) -> str:
    """``protocol``, or ValueError naming the allowed ones."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol = {protocol!r}: expected one of {list(PROTOCOLS)}")
    return protocol


def tests_of(protocol: str, names: str | None = None) -> list[NcapTest]:
    """The tests of ``protocol``; ``names`` (comma-separated) picks some, in its order.

    Raises:
        ValueError: for an unknown protocol or test, a test not in the protocol, or a
            test named twice.
    """
    protocol = checked_protocol(protocol)
    available = [test for test in TESTS.values() if test.speeds(protocol)]
    if names is None:
        return available
    chosen = []
    for name in (part.strip().upper() for part in names.split(",") if part.strip()):
        test = TESTS.get(name)
        if test is None or test not in available:
            raise ValueError(
                f"tests: {name!r} is not a test of protocol {protocol}; expected some of "
                f"{[t.name for t in available]}"
            )
        if test in chosen:
            raise ValueError(f"tests = {names!r}: {name!r} is named twice; name each test once")
        chosen.append(test)
    if not chosen:
        raise ValueError(f"tests = {names!r}: expected test names, e.g. CPNA-25,CPFA-50")
    return chosen


#: CPNCO's parked cars, nearer first, ``(length, width)`` [m], and the child's width
#: along the road [m] (the OpenSCENARIO encoding's catalogue).
SMALL_CAR, LARGE_CAR, CHILD_WIDTH = (4.316, 1.79), (4.418, 1.82), 0.298
#: CPNCO's gaps [m]: the vehicle's side to the large car's, the small car's front to
#: the child, and bumper to bumper between the cars.
SIDE_GAP, CHILD_GAP, CAR_GAP = 1.0, 1.0, 1.0


def parked_cars(params: Params) -> tuple[tuple[float, float, float, float], ...]:
    """CPNCO's two parked cars as occluders ``(x_min, x_max, y_min, y_max)`` [m].

    Both on the nearside, their centrelines ``SIDE_GAP + w_vehicle / 2 + w_large / 2``
    right of the vehicle's (a 1 m gap between the vehicle's side and the large car's),
    the small car's front ``CHILD_GAP`` before the child's face, the large car
    ``CAR_GAP`` behind it.
    """
    centre = params.lane_centre_y - (SIDE_GAP + 0.5 * params.vehicle_width + 0.5 * LARGE_CAR[1])
    small_front = CROSSING_X - 0.5 * CHILD_WIDTH - CHILD_GAP
    large_front = small_front - SMALL_CAR[0] - CAR_GAP
    return tuple(
        (front - length, front, centre - 0.5 * width, centre + 0.5 * width)
        for front, (length, width) in ((small_front, SMALL_CAR), (large_front, LARGE_CAR))
    )


def impact_y(test: NcapTest, params: Params, impact: float) -> float:
    """The lateral position [m] of the impact location (a share of the vehicle width)."""
    if not 0.0 <= impact <= 100.0:
        raise ValueError(f"{test.name}: impact = {impact!r} %: must lie in [0, 100]")
    half, share = 0.5 * params.vehicle_width, impact / 100.0
    centre = params.lane_centre_y
    if test.side == "farside":  # from the far (high-y) side
        return centre + half - share * params.vehicle_width
    return centre - half + share * params.vehicle_width


def time_to_impact(test: NcapTest, params: Params, impact: float) -> float:
    """When the target reaches the impact location from its start, at rest [s]."""
    g, v = test.acceleration_distance, test.target_speed
    if test.side == "along":
        return (2.0 * g + test.steady_distance) / v
    distance = abs(impact_y(test, params, impact) - start_y(test, params))
    return 2.0 * g / v + (distance - g) / v


def start_y(test: NcapTest, params: Params) -> float:
    """The target's lateral start [m]."""
    centre = params.lane_centre_y
    if test.side == "nearside":
        return centre - test.start_offset
    if test.side == "farside":
        return centre + test.start_offset
    return centre


def scenario_of(test: NcapTest, params: Params, speed: float, impact: float) -> Scenario:
    """The test run at vehicle speed ``speed`` [m/s], timed to hit at ``impact`` %.

    Crossing tests: the target starts at rest on the crossing line (x = 0), at its
    lateral offset, and reaches the impact location when a vehicle keeping its speed
    would touch it (front bumper at x = -R_p). CPLA: the target starts at rest on the
    vehicle's path, its back at x = 0, and the vehicle's front would reach its back
    after the target's acceleration and steady walk.

    Raises:
        ValueError: for a speed outside the preset's [v_min, v_max], an impact location
            outside [0, 100] %, or a target the preset's pedestrian limits cannot move.
    """
    p = params
    if not (math.isfinite(speed) and p.v_min <= speed <= p.v_max and speed > 0.0):
        raise ValueError(
            f"{test.name}: vehicle_speed = {speed!r} m/s: must lie in (0, v_max] within "
            f"[v_min, v_max] = [{p.v_min}, {p.v_max}] m/s"
        )
    v_t = test.target_speed
    accel = v_t * v_t / (2.0 * test.acceleration_distance)
    if v_t > p.ped_max_speed or accel > p.ped_max_accel:
        raise ValueError(
            f"{test.name}: the target's {v_t:.2f} m/s and {accel:.2f} m/s^2 exceed the "
            f"preset's ped_max_speed = {p.ped_max_speed} m/s or ped_max_accel = "
            f"{p.ped_max_accel} m/s^2"
        )
    time = time_to_impact(test, p, impact)
    if test.side == "along":
        y = impact_y(test, p, impact)
        walked = test.acceleration_distance + test.steady_distance
        d_front = speed * time - walked
        if d_front < 0.0:
            raise ValueError(
                f"{test.name}: vehicle_speed = {speed!r} m/s is too slow to reach the "
                f"target (at least {walked / time:.2f} m/s)"
            )
        start = (CROSSING_X + p.ped_radius, y)
    else:
        d_front = speed * time + p.ped_radius
        start = (CROSSING_X, start_y(test, p))
    scenario = Scenario(
        d_front=d_front,
        vehicle_speed=speed,
        gap_threshold=0.0,
        ped_desired_speed=v_t,
        ped_start=start,
        ped_velocity=(0.0, 0.0),
        occluders=parked_cars(p) if test.obstructed else (),
    )
    try:
        scenario.check_layout(p)
    except ValueError as error:
        raise ValueError(f"{test.name}: {error}") from None
    return scenario


#: The colour bands, best first: (name, lowest speed reduction [share of the test
#: speed], score factor). Green is an avoided collision (or one at standstill).
BANDS: tuple[tuple[str, float, float], ...] = (
    ("green", 1.0, 1.0),
    ("yellow", 0.75, 0.75),
    ("orange", 0.5, 0.5),
    ("brown", 0.25, 0.25),
    ("red", 0.0, 0.0),
)


def colour(collided: bool, reduction: float) -> tuple[str, float]:
    """``(band, score factor)`` of a test point from its speed reduction (a share).

    Green also for a contact at standstill (a reduction of 100 %): the target walked into
    a vehicle that had stopped, where the protocol's run ends.
    """
    if not collided or reduction >= 1.0:
        return BANDS[0][0], BANDS[0][2]
    for name, lowest, factor in BANDS[1:]:
        if reduction >= lowest:
            return name, factor
    return BANDS[-1][0], BANDS[-1][2]
