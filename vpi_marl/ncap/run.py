"""Running the Euro NCAP pedestrian tests: every test point of a vehicle stack.

:func:`env_kwargs` gives a test's layers and parameters (the scenario, the target, a
time limit that covers the impact), for ``crossing_v0`` or ``run_episode``;
:func:`run_tests` runs a vehicle's stack through a protocol's grid on the single
engine and gives one :class:`TestPoint` per test and speed. A point whose run raises is
recorded with its error, and the others still run.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from vpi_marl.failures import layer_failure
from vpi_marl.ncap.protocol import KMH, RUN_ON, TESTS, NcapTest, colour, time_to_impact
from vpi_marl.params import Params, make_params
from vpi_marl.simulation import Simulation, build_layers
from vpi_marl.specs import SpecLike


@dataclass(frozen=True)
class TestPoint:
    """One test point's outcome (speeds in km/h, as the protocol states them)."""

    test: str
    speed_kmh: float  #: the test speed
    collided: bool
    impact_speed_kmh: float  #: the vehicle's speed at the impact (0 if avoided)
    speed_reduction_kmh: float  #: test speed minus impact speed (the test speed if avoided)
    colour: str  #: green (avoided), yellow, orange, brown or red
    score: float  #: the colour's factor (1, 0.75, 0.5, 0.25, 0)
    min_distance: float  #: the closest the target came to the vehicle's contour [m]
    max_abs_accel: float  #: the vehicle's largest |acceleration| [m/s^2]
    error: str | None = None  #: why the run failed (its other fields are NaN then)

    def as_row(self) -> dict[str, Any]:
        """The point as a flat dict (a CSV row)."""
        return asdict(self)


def _test(name: str | NcapTest) -> NcapTest:
    if isinstance(name, NcapTest):
        return name
    if name not in TESTS:
        raise ValueError(f"test = {name!r}: expected one of {list(TESTS)}")
    return TESTS[name]


def env_kwargs(
    test: str | NcapTest,
    preset: str | Params = "paper",
    *,
    protocol: str | None = None,
    impact: float | None = None,
) -> dict[str, Any]:
    """The scenario, target and time limit of ``test``, as environment keyword arguments.

    ``crossing_v0.parallel_env(**env_kwargs("CPNA-25"), vehicle="learned")`` trains or
    tests a vehicle on it (``reset(options={"vehicle_speed": v})`` fixes the speed, else
    one of ``protocol``'s test speeds is drawn: by default the first protocol with the
    test); ``time_limit`` is the time to the nominal impact plus :data:`RUN_ON`.

    Raises:
        ValueError: for an unknown test, protocol or impact location outside [0, 100] %.
    """
    chosen = _test(test)
    if protocol is not None:
        chosen.speeds_in(protocol)  # an unknown protocol, or one without the test, raises
    params = preset if isinstance(preset, Params) else make_params(preset)
    location = chosen.impact if impact is None else impact
    scenario: dict[str, Any] = {"type": chosen.scenario_name}
    if protocol is not None:
        scenario["protocol"] = protocol
    if impact is not None:
        scenario["impact"] = impact
    return {
        "scenario": scenario,
        "pedestrian": {
            "type": "ncap_target",
            "path": chosen.path,
            "acceleration_distance": chosen.acceleration_distance,
        },
        "time_limit": round(time_to_impact(chosen, params, location) + RUN_ON, 1),
    }


def run_tests(
    tests: Sequence[NcapTest],
    protocol: str = "v4.5.1",
    preset: str = "paper",
    layers: Mapping[str, SpecLike] | None = None,
    overrides: Mapping[str, Any] | None = None,
    impact: float | None = None,
) -> list[TestPoint]:
    """Every test point of ``tests`` under ``protocol`` for the vehicle stack ``layers``.

    ``layers`` are the vehicle's (``vehicle``, ``predictor``, ``vehicle_dynamics``);
    the scenario and the target come from each test; ``overrides`` are parameters;
    ``impact`` [%] replaces every test's impact location (the 2026 protocol's extended
    range, say).

    Raises:
        ValueError: for bad layers, parameters (``time_limit`` among them: each test
            sets its own), an impact location outside [0, 100] % or a test not in
            ``protocol``; before any test runs.
    """
    overrides = dict(overrides or {})
    if "time_limit" in overrides:
        raise ValueError(
            f"time_limit = {overrides['time_limit']!r}: each NCAP test sets its own (the "
            f"time to its nominal impact + {RUN_ON:g} s); leave it out"
        )
    base = make_params(preset, **overrides)
    grids = [(test, test.speeds_in(protocol)) for test in tests]
    sims = []  # every test's layers built (and so checked) before any runs
    for test, speeds in grids:
        kwargs = env_kwargs(test, base, protocol=protocol, impact=impact)
        params = dataclasses.replace(base, time_limit=kwargs["time_limit"])
        given = {
            **dict(layers or {}),
            "scenario": kwargs["scenario"],
            "pedestrian": kwargs["pedestrian"],
        }
        built = build_layers(params, **given)
        built.refuse_learned("", "the NCAP tests run built-in or trained (policy) layers")
        sims.append((Simulation(params, built), test, speeds))
    return [_run_point(sim, test, speed) for sim, test, speeds in sims for speed in speeds]


def _run_point(sim: Simulation, test: NcapTest, speed_kmh: float) -> TestPoint:
    """One run at ``speed_kmh``, to the impact or the time limit."""
    try:
        scenario = sim.layers.scenario.sample(
            np.random.default_rng(0), {"vehicle_speed": speed_kmh * KMH}
        )
        sim.reset(scenario, np.random.default_rng(0))
        collided = sim.run()
        metrics = sim.metrics()
    except Exception as error:  # recorded, and the grid goes on
        message = layer_failure(error) or f"{type(error).__name__}: {error}"
        nan = math.nan
        return TestPoint(test.name, speed_kmh, False, nan, nan, "failed", nan, nan, nan, message)
    impact = sim.world.veh_v / KMH if collided else 0.0
    reduction = speed_kmh - impact
    band, score = colour(collided, reduction / speed_kmh)
    return TestPoint(
        test.name,
        speed_kmh,
        collided,
        impact,
        reduction,
        band,
        score,
        float(metrics["min_distance"]),
        float(metrics["max_abs_accel"]),
    )
