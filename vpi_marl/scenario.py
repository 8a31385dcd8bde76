"""The initial conditions of an episode: the paper's grid and its sampled humans.

:class:`Scenario` is what a scenario layer (the ``scenario`` kind, :mod:`vpi_marl.kinds`)
draws for each episode; :func:`sample_scenario` is the paper's draw, the default layer
``paper_crossing`` (:mod:`vpi_marl.layers.scenarios`). Everything random in it is drawn
from one generator, always in the same order (the vehicle's start, tau_gap, v0), so
fixing one draw through ``options`` leaves the others unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vpi_marl.params import Params
from vpi_marl.world import CROSSING_X

#: Keys accepted in ``options`` by :func:`sample_scenario` (and ``env.reset``).
OPTION_KEYS: tuple[str, ...] = ("d_front", "vehicle_speed", "gap_threshold", "ped_desired_speed")

#: The paper's qualitative scenario (Sec. VI-A, Fig. 4) as ``options`` (see
#: :func:`sample_scenario`): d_front,0 = 16.5 m, 10 m/s, tau_gap = 4.27 s, v0 = 1.59 m/s.
#: ``Scenario(**QUALITATIVE_SCENARIO)`` is the same scenario as a :class:`Scenario`.
QUALITATIVE_SCENARIO: dict[str, float] = {
    "d_front": 16.5,
    "vehicle_speed": 10.0,
    "gap_threshold": 4.27,
    "ped_desired_speed": 1.59,
}


@dataclass(frozen=True)
class Scenario:
    """The initial conditions of one episode.

    The pedestrian starts at the near kerb on the crossing line, ``(0, ped_start_y)``,
    walking across at v0, unless ``ped_start`` and ``ped_velocity`` say otherwise (a
    test target that starts elsewhere, at rest or walking along the road). Nothing
    blocks the view unless ``occluders`` are given.
    """

    d_front: float  #: front bumper to the crossing line at t = 0 [m]
    vehicle_speed: float  #: initial and desired vehicle speed [m/s]
    gap_threshold: float  #: the pedestrian's accepted gap tau_gap [s]
    ped_desired_speed: float  #: the pedestrian's desired walking speed v0 [m/s]
    #: the pedestrian's position (x, y) at t = 0 [m]; None: (0, ped_start_y)
    ped_start: tuple[float, float] | None = None
    #: the pedestrian's velocity (vx, vy) at t = 0 [m/s]; None: (0, v0)
    ped_velocity: tuple[float, float] | None = None
    #: static occluders (parked cars), each ``(x_min, x_max, y_min, y_max)`` [m]: the
    #: vehicle perceives the pedestrian from the first step its line of sight to it
    #: (front bumper centre to the pedestrian's centre) crosses none of them
    occluders: tuple[tuple[float, float, float, float], ...] = ()

    def pedestrian_start(self, params: Params) -> tuple[float, float, float, float]:
        """The pedestrian's ``(x, y, vx, vy)`` at t = 0."""
        x, y = (CROSSING_X, params.ped_start_y) if self.ped_start is None else self.ped_start
        vx, vy = (0.0, self.ped_desired_speed) if self.ped_velocity is None else self.ped_velocity
        return x, y, vx, vy

    @property
    def custom_layout(self) -> bool:
        """Whether the pedestrian starts elsewhere than the kerb, or occluders stand."""
        return self.ped_start is not None or bool(self.occluders)

    def check_layout(self, params: Params) -> None:
        """Raise ValueError unless the pedestrian starts clear of the vehicle and occluders.

        Each occluder must be four finite numbers with ``x_min < x_max``, ``y_min <
        y_max``; the pedestrian's body (radius R_p; its bounding square) must not overlap
        the vehicle's rectangle at t = 0 or any occluder. The message names the field.
        """
        x, y, _, _ = self.pedestrian_start(params)
        r = params.ped_radius
        front = CROSSING_X - self.d_front
        half = 0.5 * params.vehicle_width
        centre = params.lane_centre_y
        vehicle = (front - params.vehicle_length, front, centre - half, centre + half)
        boxes = [("the vehicle", vehicle)]
        boxes += [
            (f"occluders[{n}]", occluder_bounds(n, box)) for n, box in enumerate(self.occluders)
        ]
        for name, (x_min, x_max, y_min, y_max) in boxes:
            if x_min - r < x < x_max + r and y_min - r < y < y_max + r:
                raise ValueError(
                    f"ped_start = {(x, y)!r}: the pedestrian (radius {r} m) starts inside "
                    f"{name} {(x_min, x_max, y_min, y_max)!r}; it must start clear of it"
                )


def occluder_bounds(n: int, box: Any) -> tuple[float, float, float, float]:
    """Occluder ``n``'s ``(x_min, x_max, y_min, y_max)`` as floats [m], checked.

    Raises:
        ValueError: naming ``occluders[n]`` unless they are four finite numbers with
            ``x_min < x_max`` and ``y_min < y_max``.
    """
    try:
        bounds = tuple(float(v) for v in box)
    except (TypeError, ValueError):
        bounds = ()
    if not (
        len(bounds) == 4
        and all(math.isfinite(v) for v in bounds)
        and bounds[0] < bounds[1]
        and bounds[2] < bounds[3]
    ):
        raise ValueError(
            f"occluders[{n}] = {box!r}: expected finite (x_min, x_max, y_min, y_max) "
            "with x_min < x_max and y_min < y_max [m]"
        )
    x_min, x_max, y_min, y_max = bounds
    return x_min, x_max, y_min, y_max


def check_option_keys(options: Mapping[str, Any], keys: tuple[str, ...]) -> None:
    """Raise ValueError naming the keys of ``options`` not in ``keys``, and the valid ones."""
    unknown = sorted(set(options) - set(keys), key=str)
    if unknown:
        raise ValueError(f"unknown option(s) {unknown}; valid options: {list(keys)}")


def checked_seed(seed: Any, *, optional: bool = True) -> int | None:
    """``seed`` as an int >= 0, or None if ``optional``; else ValueError naming it.

    A generator's seed (the entropy of ``numpy.random.SeedSequence``): ``reset``'s is
    optional, a reproduced result's (a calibration, a validation) is not.
    """
    if seed is None and optional:
        return None
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        allowed = "None or an integer >= 0" if optional else "an integer >= 0"
        raise ValueError(f"seed = {seed!r:.60}: expected {allowed}")
    return int(seed)


def checked_options(options: Any) -> dict[str, Any]:
    """``reset``'s ``options`` as a new dict (None: none), else ValueError naming it."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(
            f"options = {options!r:.60}: expected a dict of the scenario's draws, or None"
        )
    return dict(options)


def finite_option(name: str, value: Any) -> float:
    """``options[name]`` as a float, or ValueError unless it is a finite number."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ValueError(f"options[{name!r}] = {value!r}: expected a finite number")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"options[{name!r}] = {number!r}: expected a finite number")
    return number


def sample_scenario(
    params: Params, rng: np.random.Generator, options: dict[str, Any] | None = None
) -> Scenario:
    """Draw the initial conditions; ``options`` fixes any of :data:`OPTION_KEYS`.

    The vehicle start is drawn uniformly from the paper's grid, tau_gap from
    N(gap_mean, gap_std) and v0 from N(ped_speed_mean, ped_speed_std), redrawn until it
    lies in (0, ped_max_speed]. All four are always drawn, so fixing one leaves the others
    unchanged.

    Raises:
        ValueError: for an unknown option key or an invalid value.
    """
    options = options or {}
    if options:
        check_option_keys(options, OPTION_KEYS)
    d_front = float(params.d_front_grid[rng.integers(len(params.d_front_grid))])
    speed = float(params.speed_grid[rng.integers(len(params.speed_grid))])
    gap_threshold = float(rng.normal(params.gap_mean, params.gap_std))
    v0 = float(rng.normal(params.ped_speed_mean, params.ped_speed_std))
    while not 0.0 < v0 <= params.ped_max_speed:
        v0 = float(rng.normal(params.ped_speed_mean, params.ped_speed_std))
    if "d_front" in options:
        d_front = finite_option("d_front", options["d_front"])
    if "vehicle_speed" in options:
        speed = finite_option("vehicle_speed", options["vehicle_speed"])
        if not params.v_min <= speed <= params.v_max:
            raise ValueError(
                f"options['vehicle_speed'] = {speed!r}: must lie in "
                f"[v_min, v_max] = [{params.v_min}, {params.v_max}] m/s"
            )
    if "gap_threshold" in options:
        gap_threshold = finite_option("gap_threshold", options["gap_threshold"])
    if "ped_desired_speed" in options:
        v0 = finite_option("ped_desired_speed", options["ped_desired_speed"])
        if not 0.0 < v0 <= params.ped_max_speed:
            raise ValueError(
                f"options['ped_desired_speed'] = {v0!r}: must lie in "
                f"(0, ped_max_speed] = (0, {params.ped_max_speed}] m/s"
            )
    return Scenario(d_front, speed, gap_threshold, v0)
