"""The simulation core shared by the episode runner and the PettingZoo environment.

One step, in the reference code's order: the pedestrian's gap estimator reads the
vehicle; its interaction layer computes the force from the current states (and takes
its state transition); the vehicle's predictor reads the current pedestrian state and
its controller computes u, which the vehicle's actuator limits turn into the applied
command; a collision (the pedestrian's centre inside the vehicle rectangle inflated by
R_p) ends the episode before anything moves; otherwise both motion layers advance.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from vpi_marl.geometry import distance_to_rectangle, inside_inflated
from vpi_marl.layers.social_force import CROSS, FINISH, WAIT
from vpi_marl.params import Params
from vpi_marl.protocols import (
    ActionDriven,
    EpisodeReporter,
    GapEstimator,
    PedestrianDynamics,
    PedestrianModel,
    Predictor,
    VehicleController,
    VehicleDynamics,
)
from vpi_marl.registry import resolve
from vpi_marl.world import CROSSING_X, World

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

#: Gaps are recorded capped at this value [s], as in the golden files.
GAP_RECORD_CAP = 1e9

#: Default layer names per role and kind.
DEFAULT_LAYERS: dict[str, str] = {
    "pedestrian": "social_force",
    "vehicle": "oac",
    "predictor": "constant_velocity",
    "gap_estimator": "time_gap",
    "pedestrian_dynamics": "point_mass",
    "vehicle_dynamics": "longitudinal",
}


@dataclass(frozen=True)
class Scenario:
    """The initial conditions of one episode."""

    d_front: float  #: front bumper to the crossing line at t = 0 [m]
    vehicle_speed: float  #: initial and desired vehicle speed [m/s]
    gap_threshold: float  #: the pedestrian's accepted gap tau_gap [s]
    ped_desired_speed: float  #: the pedestrian's desired walking speed v0 [m/s]


def _finite(name: str, value: Any) -> float:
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
    options = dict(options or {})
    unknown = sorted(set(options) - set(OPTION_KEYS))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown}; valid options: {list(OPTION_KEYS)}")
    d_front = float(params.d_front_grid[rng.integers(len(params.d_front_grid))])
    speed = float(params.speed_grid[rng.integers(len(params.speed_grid))])
    gap_threshold = float(rng.normal(params.gap_mean, params.gap_std))
    v0 = float(rng.normal(params.ped_speed_mean, params.ped_speed_std))
    while not 0.0 < v0 <= params.ped_max_speed:
        v0 = float(rng.normal(params.ped_speed_mean, params.ped_speed_std))
    if "d_front" in options:
        d_front = _finite("d_front", options["d_front"])
    if "vehicle_speed" in options:
        speed = _finite("vehicle_speed", options["vehicle_speed"])
        if not params.v_min <= speed <= params.v_max:
            raise ValueError(
                f"options['vehicle_speed'] = {speed!r}: must lie in "
                f"[v_min, v_max] = [{params.v_min}, {params.v_max}] m/s"
            )
    if "gap_threshold" in options:
        gap_threshold = _finite("gap_threshold", options["gap_threshold"])
    if "ped_desired_speed" in options:
        v0 = _finite("ped_desired_speed", options["ped_desired_speed"])
        if not 0.0 < v0 <= params.ped_max_speed:
            raise ValueError(
                f"options['ped_desired_speed'] = {v0!r}: must lie in "
                f"(0, ped_max_speed] = (0, {params.ped_max_speed}] m/s"
            )
    return Scenario(d_front, speed, gap_threshold, v0)


class ObservedTrack:
    """The pedestrian track the vehicle has observed, and its prediction from now.

    The last row is always the current state. The history is a preallocated
    ``(n_steps + 1, 4)`` array; the prediction is computed at most once per step, and only
    when a layer asks for it.
    """

    def __init__(self, predictor: Predictor, name: str, params: Params) -> None:
        self.predictor = predictor
        self.name = name
        self.horizon = params.prediction_steps
        self._shape = (params.prediction_steps, 4)
        self.dt = params.dt
        self.history = np.zeros((params.n_steps + 1, 4))
        self.length = 0
        self._prediction: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the track and reset the predictor."""
        self.predictor.reset()
        self.length = 0
        self._prediction = None

    def observe(self, world: World) -> None:
        """Append the current pedestrian state."""
        row = self.history[self.length]
        row[0], row[1], row[2], row[3] = world.ped_x, world.ped_y, world.ped_vx, world.ped_vy
        self.length += 1
        self._prediction = None

    def current(self) -> np.ndarray:
        """The latest observed state ``[x, y, vx, vy]``."""
        row: np.ndarray = self.history[self.length - 1]
        return row

    def predicted(self) -> np.ndarray:
        """The predictor's ``(prediction_steps, 4)`` output for the current step."""
        if self._prediction is None:
            out = self.predictor.predict(self.history[: self.length], self.horizon, self.dt)
            check_prediction(self.name, out, self._shape)
            self._prediction = out
        return self._prediction


def check_prediction(name: str, out: Any, shape: tuple[int, int]) -> None:
    """Raise ValueError unless ``out`` is a float array of ``shape`` with a finite sum.

    One reduction instead of ``isfinite().all()``: the sum is finite unless a value is
    NaN or infinite, or the values are absurdly large (> 1e300 m), as wrong here.
    """
    if (
        type(out) is not np.ndarray
        or out.shape != shape
        or out.dtype.kind != "f"
        or not math.isfinite(np.add.reduce(out, None))
    ):
        raise ValueError(
            f"predictor {name!r} returned {_describe(out)}; expected a finite float array "
            f"of shape {shape}"
        )


def _describe(value: Any) -> str:
    if isinstance(value, np.ndarray):
        finite = "finite values" if np.isfinite(value).all() else "non-finite values"
        return f"a {value.dtype} array of shape {value.shape} with {finite}"
    return f"{type(value).__name__} {value!r}"


@dataclass
class Layers:
    """The six layers of one scenario, resolved by name from the registry."""

    names: dict[str, str]
    pedestrian: PedestrianModel
    vehicle: VehicleController
    predictor: Predictor
    gap_estimator: GapEstimator
    pedestrian_dynamics: PedestrianDynamics
    vehicle_dynamics: VehicleDynamics

    def learned_roles(self) -> list[str]:
        """The roles ("pedestrian", "vehicle") whose interaction layer takes RL actions."""
        return [
            role
            for role in ("pedestrian", "vehicle")
            if isinstance(getattr(self, role), ActionDriven)
        ]


def build_layers(params: Params, **names: str) -> Layers:
    """Resolve and build the layers named in ``names`` (defaults: :data:`DEFAULT_LAYERS`).

    Raises:
        ValueError: for an unknown kind or an unregistered name.
    """
    unknown = sorted(set(names) - set(DEFAULT_LAYERS))
    if unknown:
        raise ValueError(f"unknown layer kind(s) {unknown}; valid kinds: {list(DEFAULT_LAYERS)}")
    chosen = {**DEFAULT_LAYERS, **names}
    built = {kind: resolve(kind, name).factory(params) for kind, name in chosen.items()}
    return Layers(names=chosen, **built)


@dataclass
class EpisodeStats:
    """Running metrics of one episode (paper Sec. VI-B: safety, efficiency, smoothness).

    Event times are the end of the step in which the event was first seen (the state
    after the step; 0.0 if it already held at reset), None until then. The conflict area
    is the vehicle's lane at the crossing line (see :meth:`Simulation.metrics`).
    """

    min_distance: float = math.inf
    max_abs_accel: float = 0.0
    min_vehicle_speed: float = math.inf
    crossing_start_time: float | None = None
    collided: bool = False
    steps: int = 0
    moves: int = 0
    #: Moved steps spent in "wait" (the state during the step).
    wait_steps: int = 0
    #: The gap used in the step in which the state first became "cross" [s].
    accepted_gap: float | None = None
    #: The state first became "finish" [s].
    finish_time: float | None = None
    #: The pedestrian's body first overlapped the lane / had first left its far side [s].
    ped_entry_time: float | None = None
    ped_exit_time: float | None = None
    #: The vehicle's front first reached / its rear had first passed the crossing line
    #: widened by R_p on each side [s].
    vehicle_entry_time: float | None = None
    vehicle_exit_time: float | None = None
    #: Minimum vehicle speed until the pedestrian has left the conflict area [m/s].
    min_speed_before_ped_exit: float = math.inf


#: The vehicle yielded only if it slowed below this fraction of its initial speed (or
#: below YIELD_STOPPED) before the pedestrian was through.
YIELD_SLOWDOWN = 0.9
YIELD_STOPPED = 0.1  # [m/s]


class Simulation:
    """One crossing scenario: the world, both agents' layers and the step loop."""

    def __init__(self, params: Params, layers: Layers, record: bool = False) -> None:
        self.params = params
        self.layers = layers
        self.world = World(params)
        self.track = ObservedTrack(layers.predictor, layers.names["predictor"], params)
        #: Keep the per-step rows in :attr:`trajectory` (emptied by each reset).
        self.record = record
        self.trajectory: list[dict[str, Any]] = []
        self.stats = EpisodeStats()
        self.scenario: Scenario | None = None
        self.gap = math.inf
        #: Distance [m] from the pedestrian's centre to the vehicle contour, now.
        self.distance = math.inf
        self.collided = False
        self._s0 = 0.0
        # Farther than R_p * sqrt(2) from the rectangle the centre cannot be inside the
        # box inflated by R_p, so the collision test is skipped.
        self._collision_reach = params.ped_radius * math.sqrt(2.0)
        # The conflict area (the lane at the crossing line) as bounds on ped_y and veh_s:
        # the body overlaps the lane once ped_y > -R_p and has left it once
        # ped_y > W_lane + R_p; the vehicle occupies the line widened by R_p from
        # front >= -R_p until rear > +R_p.
        r = params.ped_radius
        self._ped_entry_y = -r
        self._ped_exit_y = params.lane_width + r
        self._vehicle_entry_s = CROSSING_X - r - params.front_overhang
        self._vehicle_exit_s = CROSSING_X + r + params.rear_overhang
        #: The interaction layers that report episode metrics (EpisodeReporter).
        self.reporters = [
            layer
            for layer in (layers.pedestrian, layers.vehicle)
            if isinstance(layer, EpisodeReporter)
        ]
        # Bound once: the layers never change for a simulation.
        self._force = layers.pedestrian.force
        self._command = layers.vehicle.command
        self._limit = layers.vehicle_dynamics.limit
        self._advance_pedestrian = layers.pedestrian_dynamics.advance
        self._advance_vehicle = layers.vehicle_dynamics.advance
        self._estimate_gap = layers.gap_estimator.estimate

    def reset(self, scenario: Scenario) -> None:
        """Place both agents for ``scenario`` and reset every layer."""
        p = self.params
        w = self.world
        w.t, w.k = 0.0, 0
        w.ped_x, w.ped_y = CROSSING_X, p.ped_start_y
        w.ped_vx, w.ped_vy = 0.0, scenario.ped_desired_speed
        w.ped_desired_speed = scenario.ped_desired_speed
        w.gap_threshold = scenario.gap_threshold
        w.veh_s = CROSSING_X - scenario.d_front - p.front_overhang
        w.veh_v = w.veh_desired_speed = scenario.vehicle_speed
        w.veh_u = 0.0
        layers = self.layers
        layers.gap_estimator.reset()
        layers.pedestrian.reset(w)
        layers.vehicle.reset(w)
        layers.pedestrian_dynamics.reset()
        layers.vehicle_dynamics.reset()
        self.track.reset()
        self.track.observe(w)
        self.scenario = scenario
        self.trajectory = []
        self.distance = self._distance()
        stats = self.stats = EpisodeStats(min_vehicle_speed=w.veh_v, min_distance=self.distance)
        self.gap = layers.gap_estimator.estimate(w)
        self.collided = False
        self._s0 = w.veh_s
        # A road user that starts inside (or past) the conflict area entered it at t = 0.
        if w.ped_y > self._ped_entry_y:
            stats.ped_entry_time = 0.0
            if w.ped_y > self._ped_exit_y:
                stats.ped_exit_time = 0.0
        if w.veh_s >= self._vehicle_entry_s:
            stats.vehicle_entry_time = 0.0
            if w.veh_s > self._vehicle_exit_s:
                stats.vehicle_exit_time = 0.0

    @property
    def initial_s(self) -> float:
        """The vehicle's reference position s at reset [m]."""
        return self._s0

    def _distance(self) -> float:
        w = self.world
        return distance_to_rectangle(w.ped_x, w.ped_y, *w.vehicle_box())

    def step(self) -> bool:
        """Advance one step; returns True if a collision was detected (nothing moved)."""
        w = self.world
        p = self.params
        layers = self.layers
        stats = self.stats
        gap = self.gap
        state_before = layers.pedestrian.state
        fx, fy = self._force(w, gap)
        u = self._limit(w, self._command(w, self.track))
        stats.steps += 1
        state = layers.pedestrian.state
        collided = (
            self.distance <= self._collision_reach
            and (not p.collision_only_while_crossing or state_before == CROSS)
            and inside_inflated(w.ped_x, w.ped_y, *w.vehicle_box(), p.ped_radius)
        )
        t_row = w.t if collided else (w.k + 1) * p.dt
        if state == CROSS:
            if stats.crossing_start_time is None:
                stats.crossing_start_time = t_row
                stats.accepted_gap = gap
        elif state == FINISH and stats.finish_time is None:
            stats.finish_time = t_row
        if collided:
            self.collided = stats.collided = True
            if self.record:
                self._record(t_row, state, u, gap)
            return True
        self._advance_pedestrian(w, fx, fy)
        self._advance_vehicle(w, u)
        w.k += 1
        w.t = t_row
        self.track.observe(w)
        self.gap = self._estimate_gap(w)
        stats.moves += 1
        if state_before == WAIT:
            stats.wait_steps += 1
        # Conflict-area events, on the state after the step; nothing to test once out.
        if stats.ped_exit_time is None:
            if w.veh_v < stats.min_speed_before_ped_exit:
                stats.min_speed_before_ped_exit = w.veh_v
            if w.ped_y > self._ped_entry_y:
                if stats.ped_entry_time is None:
                    stats.ped_entry_time = t_row
                if w.ped_y > self._ped_exit_y:
                    stats.ped_exit_time = t_row
        if stats.vehicle_exit_time is None and w.veh_s >= self._vehicle_entry_s:
            if stats.vehicle_entry_time is None:
                stats.vehicle_entry_time = t_row
            if w.veh_s > self._vehicle_exit_s:
                stats.vehicle_exit_time = t_row
        distance = self.distance = self._distance()
        if distance < stats.min_distance:
            stats.min_distance = distance
        if abs(u) > stats.max_abs_accel:
            stats.max_abs_accel = abs(u)
        if w.veh_v < stats.min_vehicle_speed:
            stats.min_vehicle_speed = w.veh_v
        if self.record:
            self._record(t_row, state, u, gap)
        return False

    def run(self, on_step: Callable[[Simulation], None] | None = None) -> bool:
        """Step to the end of the episode: the time limit or a collision.

        The episode ends ``n_steps`` steps after :meth:`reset` (counted by ``world.k``)
        or at the step that detects a collision. ``on_step`` is called with the
        simulation after every step, the one that detects a collision included; it must
        not change the simulation. Without it the loop is the bare :meth:`step` loop.

        Returns:
            Whether the episode ended in a collision (:attr:`collided`).
        """
        if self.collided:
            return True
        step = self.step
        steps = range(self.params.n_steps - self.world.k)
        if on_step is None:
            for _ in steps:
                if step():
                    return True
            return False
        for _ in steps:
            collided = step()
            on_step(self)
            if collided:
                return True
        return False

    def _record(self, t: float, state: str, u: float, gap: float) -> None:
        w = self.world
        self.trajectory.append(
            {
                "t": t,
                "ped": [w.ped_x, w.ped_y, w.ped_vx, w.ped_vy],
                "ped_state": state,
                "veh": [w.veh_s, w.veh_v],
                "u": u,
                "gap": min(gap, GAP_RECORD_CAP),
            }
        )

    def metrics(self) -> dict[str, Any]:
        """The episode's metrics as a flat dict (see :func:`vpi_marl.run_episode`).

        The conflict area is the vehicle's lane (0 <= y <= W_lane) at the crossing line:
        the pedestrian occupies it from its body's first overlap with the lane
        (y + R_p > 0) until its body has left the far side (y - R_p > W_lane); the
        vehicle from its front bumper first reaching x = -R_p until its rear bumper has
        passed x = +R_p. ``first_through`` says who left it before the other entered,
        ``post_encroachment_time`` is the time from the first one's exit to the second
        one's entry, and ``yielded`` who gave way: the pedestrian if the vehicle went
        first while it waited at the kerb, the vehicle if the pedestrian went first
        while the vehicle had slowed below YIELD_SLOWDOWN of its initial speed (or
        was stopped), "none" otherwise (docs/models.md, "Metrics").
        """
        stats = self.stats
        scenario = self.scenario
        assert scenario is not None, "reset() first"
        w = self.world
        dt = self.params.dt
        duration = stats.moves * dt
        mean_speed = (w.veh_s - self._s0) / duration if duration > 0 else w.veh_v
        start, finish = stats.crossing_start_time, stats.finish_time
        first, pet = self._encounter()
        if stats.collided:
            yielded = "collision"
        elif first == "vehicle" and stats.wait_steps > 1:  # waited beyond its decision step
            yielded = "pedestrian"
        elif first == "pedestrian" and (
            stats.min_speed_before_ped_exit
            < max(YIELD_SLOWDOWN * scenario.vehicle_speed, YIELD_STOPPED)
        ):
            yielded = "vehicle"
        else:
            yielded = "none"
        return {
            "collided": stats.collided,
            "min_distance": stats.min_distance,
            "mean_speed": mean_speed,
            "max_abs_accel": stats.max_abs_accel,
            "crossing_start_time": stats.crossing_start_time,
            "min_vehicle_speed": stats.min_vehicle_speed,
            "final_ped_state": self.layers.pedestrian.state,
            "steps": stats.steps,
            "duration": duration,
            "waiting_time": stats.wait_steps * dt,
            "accepted_gap": stats.accepted_gap,
            "crossing_duration": (
                finish - start if start is not None and finish is not None else None
            ),
            "ped_conflict_entry_time": stats.ped_entry_time,
            "ped_conflict_exit_time": stats.ped_exit_time,
            "vehicle_conflict_entry_time": stats.vehicle_entry_time,
            "vehicle_conflict_exit_time": stats.vehicle_exit_time,
            "post_encroachment_time": pet,
            "first_through": first,
            "yielded": yielded,
            "d_front": scenario.d_front,
            "vehicle_speed": scenario.vehicle_speed,
            "gap_threshold": scenario.gap_threshold,
            "ped_desired_speed": scenario.ped_desired_speed,
            **self.layer_metrics(),
            **{f"{kind}_layer": name for kind, name in self.layers.names.items()},
        }

    def _encounter(self) -> tuple[str | None, float | None]:
        """``(first_through, post_encroachment_time)`` from the conflict-area event times.

        The order is established once one road user has left the area before (or in the
        same step as) the other entered it, or while the other has not entered yet.
        """
        stats = self.stats
        ped_in, ped_out = stats.ped_entry_time, stats.ped_exit_time
        veh_in, veh_out = stats.vehicle_entry_time, stats.vehicle_exit_time
        if stats.collided:
            return None, None
        if ped_out is not None and (veh_in is None or ped_out <= veh_in):
            return "pedestrian", None if veh_in is None else veh_in - ped_out
        if veh_out is not None and (ped_in is None or veh_out <= ped_in):
            return "vehicle", None if ped_in is None else ped_in - veh_out
        return None, None

    def layer_metrics(self) -> dict[str, Any]:
        """What the interaction layers report about the episode (``episode_metrics()``)."""
        out: dict[str, Any] = {}
        for layer in self.reporters:
            out.update(layer.episode_metrics())
        return out
