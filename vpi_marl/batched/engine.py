"""The batched simulation core: B crossing episodes stepped at once.

:class:`BatchedSimulation` is :class:`vpi_marl.simulation.Simulation` for B episodes:
the same step, in the same order (the pedestrian's force and transition, the vehicle's
command and its actuator limits, the collision test before anything moves, both motion
layers, both roles' perception), the same episode statistics and metrics, computed for
every episode as numpy arrays. Each episode is its own: :meth:`reset` starts new
episodes in any rows, with their own scenarios and generators, while the other rows go
on; a row whose episode has ended (a collision or the time limit) stays as it ended
until it is reset. Episode i of a batch is the single engine's episode for the same
scenario and generator, to the last bit for the built-in layers
(tests/test_batched_engine.py).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from vpi_marl.batched.adapter import adapt
from vpi_marl.batched.state import (
    PEDESTRIAN_FIELDS,
    VEHICLE_FIELDS,
    BatchedWorld,
    PedestrianPercepts,
    VehiclePercepts,
    set_rows,
)
from vpi_marl.batched.track import BatchedTrack
from vpi_marl.geometry import across_lane, distance_to_rectangle, inside_inflated
from vpi_marl.kinds import STEP_KINDS
from vpi_marl.metrics import (
    EpisodeStats,
    capped_speed,
    layer_metrics,
    metrics_of,
    over_speed,
)
from vpi_marl.ops import any_true
from vpi_marl.outputs import checked_commands, checked_forces
from vpi_marl.params import Params
from vpi_marl.phases import Phase
from vpi_marl.protocols import ActionDriven, EpisodeReporter, Stochastic, implements
from vpi_marl.scenario import Scenario
from vpi_marl.simulation import Layers
from vpi_marl.world import CROSSING_X

CROSS, WAIT, FINISH = int(Phase.CROSS), int(Phase.WAIT), int(Phase.FINISH)
#: The world's fields the motion layers change.
MOVED_FIELDS = PEDESTRIAN_FIELDS[:4] + VEHICLE_FIELDS[:3]

#: Episode statistics held as counts (int arrays) and running values (float arrays);
#: event times are NaN until they happen (None in :class:`EpisodeStats`).
COUNTS = ("steps", "moves", "wait_steps", "over_speed_steps")
VALUES = (
    "min_distance",
    "max_abs_accel",
    "min_vehicle_speed",
    "min_speed_before_ped_exit",
    "capped_speed_sum",
)
EVENTS = (
    "crossing_start_time",
    "accepted_gap",
    "finish_time",
    "ped_entry_time",
    "ped_exit_time",
    "vehicle_entry_time",
    "vehicle_exit_time",
)

# The (n, 1) columns of a start's rows of the tables set apart from the rest.
_MIN_DISTANCE, _MIN_VEHICLE_SPEED = (
    slice(VALUES.index(name), VALUES.index(name) + 1)
    for name in ("min_distance", "min_vehicle_speed")
)
_PED_ENTRY, _VEHICLE_ENTRY, _VEHICLE_EXIT = (
    slice(EVENTS.index(name), EVENTS.index(name) + 1)
    for name in ("ped_entry_time", "vehicle_entry_time", "vehicle_exit_time")
)


def check_num_envs(num_envs: Any) -> int:
    """``num_envs`` as an int >= 1, or ValueError naming it."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
        raise ValueError(f"num_envs = {num_envs!r}: expected an integer >= 1")
    return int(num_envs)


def checked_rows(rows: Any, num_envs: int) -> np.ndarray:
    """``rows`` as an int array of row numbers, or ValueError naming them.

    ``rows``: distinct integers in ``0..num_envs-1``, or a ``(num_envs,)`` boolean mask.
    """
    given = np.asarray(rows)
    if given.dtype == bool:
        if given.shape != (num_envs,):
            raise ValueError(
                f"rows: a boolean mask of shape {given.shape}; expected ({num_envs},), one "
                "entry per row"
            )
        chosen: np.ndarray = given.nonzero()[0]
        return chosen
    if given.ndim > 1 or (given.size and given.dtype.kind not in "iu"):
        raise ValueError(
            f"rows = {rows!r:.60}: expected row numbers (integers in 0..{num_envs - 1}) or a "
            f"({num_envs},) boolean mask"
        )
    checked = given.reshape(-1).astype(np.int64)
    listed = checked.tolist()  # a few rows: Python's min and max cost less than numpy's
    if listed and (min(listed) < 0 or max(listed) >= num_envs):
        raise ValueError(f"rows {listed!r:.60}: outside 0..{num_envs - 1}")
    if len(set(listed)) != len(listed):
        raise ValueError(f"rows {listed!r:.60}: repeat a row; each row starts one episode")
    return checked


class BatchedSimulation:
    """B crossing episodes in lockstep: the batched world, layers, percepts and stats."""

    def __init__(
        self,
        params: Params,
        layers: Layers,
        num_envs: int,
        factories: Mapping[str, Callable[[], Any]] | None = None,
    ) -> None:
        """B = ``num_envs`` episodes of ``layers``.

        A layer without a batched form runs through the per-episode adapter, which
        builds a copy per episode: from its spec, from ``factories[kind]`` for a layer
        put in by other means, or else with ``copy.deepcopy``.

        Raises:
            ValueError: for ``num_envs`` < 1, or a layer that can neither run batched
                nor be built once per episode.
        """
        num_envs = check_num_envs(num_envs)
        self._factories = dict(factories or {})
        self.params = params
        self.layers = layers
        self.num_envs = num_envs
        #: The batched form of each kind's layer (its own, or the per-episode adapter).
        self.batched = {
            kind.name: adapt(
                kind.name,
                layers.names[kind.name],
                layers.built[kind.name],
                num_envs,
                self._factory(kind.name),
            )
            for kind in STEP_KINDS
        }
        self.world = BatchedWorld.zeros(params, num_envs)
        b = self.batched
        self.track = BatchedTrack(
            b["predictor"],
            layers.names["predictor"],
            params,
            num_envs,
            check=not layers.built_in("predictor"),
        )
        self.pedestrian = b["pedestrian"]
        self.vehicle = b["vehicle"]
        # What a plugin's interaction layers return is checked (vpi_marl.outputs).
        shape = (num_envs, 1)
        forces = functools.partial(checked_forces, shape=shape)
        self._force = layers.checked("pedestrian", self.pedestrian, "force", forces)
        commands = functools.partial(checked_commands, shape=shape)
        self._command = layers.checked("vehicle", self.vehicle, "command", commands)
        self._estimate = b["gap_estimator"].estimate
        zeros = np.zeros((num_envs, 1))
        self.pedestrian_percept = PedestrianPercepts(
            np.zeros(num_envs),
            zeros,
            zeros,
            zeros,
            zeros,
            zeros,
            zeros,
            self._estimate(self.world),
        )
        self.vehicle_percept = VehiclePercepts(
            self.track, np.zeros(num_envs), zeros, zeros, zeros, zeros, zeros
        )
        #: Rows whose episode is running (reset and not ended).
        self.running = np.zeros(num_envs, dtype=bool)
        self.collided = np.zeros(num_envs, dtype=bool)
        #: Distance [m] from each pedestrian's centre to the vehicle contour, now.
        self.distance = np.full((num_envs, 1), math.inf)
        self.scenarios: list[Scenario | None] = [None] * num_envs
        self.initial_s = np.zeros((num_envs, 1))
        # One array per kind of statistic, one (B, 1) column view per statistic: a
        # reset writes a row of each array at once.
        self._counts = np.zeros((num_envs, len(COUNTS)), dtype=np.int64)
        self._values = np.zeros((num_envs, len(VALUES)))
        self._events = np.full((num_envs, len(EVENTS)), np.nan)
        self.counts = _columns(self._counts, COUNTS)
        self.values = _columns(self._values, VALUES)
        self.events = _columns(self._events, EVENTS)
        #: A new episode's running values and event times (min_distance, min_vehicle_speed
        #: and the events at t = 0 set apart).
        self._initial_values = np.array([[0.0, 0.0, 0.0, math.inf, 0.0]])
        self._initial_events = np.full((1, len(EVENTS)), np.nan)
        self._stochastic = [
            (kind, layer) for kind, layer in b.items() if implements(layers.built[kind], Stochastic)
        ]
        self._reporters = [
            (f"{kind} {layers.names[kind]!r}", kind)
            for kind in b
            if implements(layers.built[kind], EpisodeReporter)
        ]
        self._refresh_estimate = implements(layers.gap_estimator, ActionDriven)
        self._refresh_prediction = implements(layers.predictor, ActionDriven)
        self._taking_turns = [layer for layer in b.values() if hasattr(layer, "active")]
        r = params.ped_radius
        self._collision_reach = r * math.sqrt(2.0)
        self._ped_entry_y, self._ped_exit_y = -r, params.lane_width + r
        # Pedestrians that start beyond the lane's far edge cross the other way: their y
        # is mirrored about the lane for the conflict-area tests (geometry.across_lane).
        self._from_far_side = np.zeros((num_envs, 1), dtype=bool)
        self._any_from_far_side = False
        self._vehicle_entry_s = CROSSING_X - r - params.front_overhang
        self._vehicle_exit_s = CROSSING_X + r + params.rear_overhang

    def _factory(self, kind: str) -> Callable[[], Any] | None:
        """Builds another copy of a kind's layer from its spec, unless it was replaced."""
        spec = self.layers.specs[kind]
        if self.layers.names[kind] != spec.label:
            return self._factories.get(kind)
        return lambda: spec.build(self.params)

    # -- reset ---------------------------------------------------------------------------
    def reset(
        self,
        rows: Sequence[int] | np.ndarray,
        scenarios: Sequence[Scenario],
        rngs: Sequence[np.random.Generator | None],
    ) -> None:
        """Start new episodes in ``rows``: ``scenarios[n]`` with ``rngs[n]`` in ``rows[n]``.

        Each generator is the episode's (the one its scenario was drawn from): each layer
        that draws random numbers gets one seeded from it, in kind order, as in
        :meth:`Simulation.reset`.

        Raises:
            ValueError: for rows out of range or repeated, or lists of other lengths;
                without a generator when a layer draws random numbers; for a scenario
                whose pedestrian starts inside the vehicle or an occluder (nothing is
                reset then).
        """
        self.start(checked_rows(rows, self.num_envs), scenarios, rngs)

    def start(
        self,
        rows: np.ndarray,
        scenarios: Sequence[Scenario],
        rngs: Sequence[np.random.Generator | None],
    ) -> BatchedWorld:
        """:meth:`reset` of ``rows`` already checked (:func:`checked_rows`).

        Returns the new episodes as a world of their own (:meth:`BatchedWorld.take`).
        """
        if len(scenarios) != len(rows) or len(rngs) != len(rows):
            raise ValueError(
                f"reset: {len(rows)} rows, {len(scenarios)} scenarios and {len(rngs)} "
                "generators; expected one of each per row"
            )
        for row, scenario in zip(rows.tolist(), scenarios, strict=True):
            if scenario.custom_layout:
                try:
                    scenario.check_layout(self.params)
                except ValueError as error:
                    raise ValueError(f"reset of row {row}: {error}") from None
        if self._stochastic:
            given = [rng for rng in rngs if rng is not None]
            if len(given) != len(rngs):
                kinds = ", ".join(kind for kind, _ in self._stochastic)
                raise ValueError(
                    f"the {kinds} layer(s) draw random numbers: reset needs each episode's "
                    "generator"
                )
            seeds = [
                [np.random.default_rng(int(rng.integers(2**63))) for _ in self._stochastic]
                for rng in given
            ]
            for n, (_, layer) in enumerate(self._stochastic):
                layer.reseed(rows, [per_episode[n] for per_episode in seeds])
        p = self.params
        w = self.world
        w.t[rows] = 0.0
        w.k[rows] = 0
        speeds, gap_thresholds, fronts, vehicle_speeds = np.array(
            [
                [s.ped_desired_speed for s in scenarios],
                [s.gap_threshold for s in scenarios],
                [s.d_front for s in scenarios],
                [s.vehicle_speed for s in scenarios],
            ],
            dtype=float,
        )
        set_rows(w.ped_x, rows, CROSSING_X)  # the paper's start, then the scenarios' own (rare)
        set_rows(w.ped_y, rows, p.ped_start_y)
        set_rows(w.ped_vx, rows, 0.0)
        set_rows(w.ped_vy, rows, speeds)
        elsewhere = [
            n
            for n, s in enumerate(scenarios)
            if s.ped_start is not None or s.ped_velocity is not None
        ]
        if elsewhere:
            starts = np.array([scenarios[n].pedestrian_start(p) for n in elsewhere])
            chosen = rows[elsewhere]
            for name, values in zip(PEDESTRIAN_FIELDS[:4], starts.T, strict=True):
                set_rows(getattr(w, name), chosen, values)
        set_rows(w.ped_desired_speed, rows, speeds)
        set_rows(w.gap_threshold, rows, gap_thresholds)
        set_rows(w.veh_s, rows, CROSSING_X - fronts - p.front_overhang)
        set_rows(w.veh_v, rows, vehicle_speeds)
        set_rows(w.veh_desired_speed, rows, vehicle_speeds)
        set_rows(w.veh_u, rows, 0.0)
        b = self.batched
        b["gap_estimator"].reset(rows)
        b["pedestrian_dynamics"].reset(rows)
        b["vehicle_dynamics"].reset(rows)
        self.track.reset(rows, [s.occluders for s in scenarios])
        self._set_turns(rows)
        self._perceive(rows)
        self.pedestrian.reset(rows, self.pedestrian_percept)
        self.vehicle.reset(rows, self.vehicle_percept)
        for i, scenario in zip(rows.tolist(), scenarios, strict=True):
            self.scenarios[i] = scenario
        self.running[rows] = True
        self.collided[rows] = False
        fresh = w.take(rows)
        distance = self._distance(fresh)
        set_rows(self.distance, rows, distance)
        set_rows(self.initial_s, rows, fresh.veh_s)
        self._counts[rows] = 0
        values = self._initial_values.repeat(len(rows), axis=0)
        values[:, _MIN_DISTANCE] = distance
        values[:, _MIN_VEHICLE_SPEED] = fresh.veh_v
        self._values[rows] = values
        # A road user that starts inside (or past) the conflict area entered it at t = 0.
        ped_y, veh_s = fresh.ped_y, fresh.veh_s
        far = ped_y > self._ped_exit_y
        set_rows(self._from_far_side, rows, far)
        if self._any_from_far_side or np.count_nonzero(far):  # else it stays False, no pass
            self._any_from_far_side = bool(self._from_far_side.any())
        crossed = across_lane(ped_y, far, p.lane_width) if self._any_from_far_side else ped_y
        events = self._initial_events.repeat(len(rows), axis=0)
        events[:, _PED_ENTRY][crossed > self._ped_entry_y] = 0.0
        events[:, _VEHICLE_ENTRY][veh_s >= self._vehicle_entry_s] = 0.0
        events[:, _VEHICLE_EXIT][veh_s > self._vehicle_exit_s] = 0.0
        self._events[rows] = events
        return fresh

    def _set_turns(self, rows: np.ndarray | None) -> None:
        """Tell the per-episode adapters (and the MPC) which rows to compute."""
        if not self._taking_turns:
            return
        if rows is None:
            mask = self.running.copy()
        else:
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[rows] = True
        for layer in self._taking_turns:
            layer.active = mask

    def _perceive(self, rows: np.ndarray | None = None) -> None:
        """Both roles perceive the world as it is now (the track grows in ``rows``)."""
        w = self.world
        ped = self.pedestrian_percept
        ped.t, ped.x, ped.y, ped.vx, ped.vy = w.t, w.ped_x, w.ped_y, w.ped_vx, w.ped_vy
        ped.desired_speed, ped.gap_threshold = w.ped_desired_speed, w.gap_threshold
        veh = self.vehicle_percept
        veh.t, veh.s, veh.v, veh.u = w.t, w.veh_s, w.veh_v, w.veh_u
        veh.desired_speed = w.veh_desired_speed
        veh.front = w.veh_s + self.params.front_overhang
        self.track.observe(w, rows)
        ped.vehicle = self._estimate(w)

    def _distance(self, world: BatchedWorld | None = None) -> np.ndarray:
        """Each pedestrian's distance to the vehicle contour in ``world`` (the engine's)."""
        w = self.world if world is None else world
        distance: np.ndarray = distance_to_rectangle(w.ped_x, w.ped_y, *w.vehicle_box())
        return distance

    # -- step ----------------------------------------------------------------------------
    def step(self) -> np.ndarray:
        """Advance every running episode by one step; returns ``(B,)`` collisions.

        A collision ends its episode before anything moves, as the time limit does after
        ``n_steps`` steps; ended rows are not stepped again until :meth:`reset`.
        """
        p = self.params
        w = self.world
        running = self.running
        self._set_turns(None)
        ped = self.pedestrian_percept
        if self._refresh_estimate:  # an action-driven perception layer: its output is this action
            ped.vehicle = self._estimate(w)
        if self._refresh_prediction:
            self.track.refresh()
        gap = ped.vehicle.gap
        phase_before = self.pedestrian.phase.copy()
        fx, fy = self._force(ped)
        u = self.batched["vehicle_dynamics"].limit(w, self._command(self.vehicle_percept))
        phase = self.pedestrian.phase
        live = running[:, None]
        counts, values, events = self.counts, self.values, self.events
        counts["steps"] += live
        collided = live & (self.distance <= self._collision_reach)
        collided_any = any_true(collided)  # none within reach: no contour test
        if collided_any:
            collided &= inside_inflated(w.ped_x, w.ped_y, *w.vehicle_box(), p.ped_radius)
            if p.collision_only_while_crossing:
                collided &= phase_before == CROSS
            collided_any = any_true(collided)
        t_row = (w.k + 1) * p.dt
        if collided_any:
            t_row = np.where(collided[:, 0], w.t, t_row)
        t_row = t_row[:, None]
        # which events have not happened yet, read once (each column before it changes)
        pending = _columns(np.isnan(self._events), EVENTS)
        starts = live & (phase == CROSS) & pending["crossing_start_time"]
        np.copyto(events["crossing_start_time"], t_row, where=starts)
        np.copyto(events["accepted_gap"], gap, where=starts)
        finishes = live & (phase == FINISH) & pending["finish_time"]
        np.copyto(events["finish_time"], t_row, where=finishes)
        moving = live & ~collided if collided_any else live
        moved = moving[:, 0]
        frozen = (~moved).nonzero()[0]  # nonzero: np.flatnonzero costs twice as much
        moved_rows = moved.nonzero()[0] if frozen.size else None
        self._set_turns(moved_rows)  # for the motion layers and the perception
        self._advance(fx, fy, u, frozen)
        w.k += moved
        np.copyto(w.t, t_row[:, 0], where=moved)
        self._perceive(moved_rows)
        counts["moves"] += moving
        counts["wait_steps"] += moving & (phase_before == WAIT)
        self._conflict_events(moving, t_row, pending)
        distance = self._distance()
        np.copyto(self.distance, distance, where=moving)
        np.minimum(values["min_distance"], distance, out=values["min_distance"], where=moving)
        np.maximum(values["max_abs_accel"], np.abs(u), out=values["max_abs_accel"], where=moving)
        v, desired = w.veh_v, w.veh_desired_speed
        np.minimum(values["min_vehicle_speed"], v, out=values["min_vehicle_speed"], where=moving)
        np.add(
            values["capped_speed_sum"],
            capped_speed(v, desired),
            out=values["capped_speed_sum"],
            where=moving,
        )
        counts["over_speed_steps"] += moving & over_speed(v, desired)
        collided_rows = collided[:, 0]
        self.collided |= collided_rows
        self.running = running & ~collided_rows & (w.k < p.n_steps)
        ended: np.ndarray = collided_rows
        return ended

    def _advance(self, fx: np.ndarray, fy: np.ndarray, u: np.ndarray, frozen: np.ndarray) -> None:
        """Both motion layers, then the ``frozen`` rows put back as they were.

        A layer may assign new arrays to the world or change its arrays in place: the
        frozen rows are written back into whichever arrays the world then holds (as a
        reset writes its rows).
        """
        w = self.world
        b = self.batched
        before = [(name, getattr(w, name)[frozen]) for name in MOVED_FIELDS] if frozen.size else []
        b["pedestrian_dynamics"].advance(w, fx, fy)
        b["vehicle_dynamics"].advance(w, u)
        for name, values in before:
            getattr(w, name)[frozen] = values

    def _conflict_events(
        self, moving: np.ndarray, t_row: np.ndarray, pending: dict[str, np.ndarray]
    ) -> None:
        """Conflict-area events and the speed before the pedestrian's exit (after a step).

        ``pending``: which events had not happened before this step.
        """
        w, events, values = self.world, self.events, self.values
        before_exit = moving & pending["ped_exit_time"]
        minimum = values["min_speed_before_ped_exit"]
        np.minimum(minimum, w.veh_v, out=minimum, where=before_exit)
        crossed = w.ped_y  # the mirror costs a pass over B only where someone needs it
        if self._any_from_far_side:
            crossed = across_lane(crossed, self._from_far_side, self.params.lane_width)
        entered = before_exit & (crossed > self._ped_entry_y)
        np.copyto(events["ped_entry_time"], t_row, where=entered & pending["ped_entry_time"])
        np.copyto(events["ped_exit_time"], t_row, where=entered & (crossed > self._ped_exit_y))
        vehicle_in = moving & pending["vehicle_exit_time"] & (w.veh_s >= self._vehicle_entry_s)
        np.copyto(
            events["vehicle_entry_time"], t_row, where=vehicle_in & pending["vehicle_entry_time"]
        )
        np.copyto(
            events["vehicle_exit_time"], t_row, where=vehicle_in & (w.veh_s > self._vehicle_exit_s)
        )

    # -- status and metrics ----------------------------------------------------------------
    def status(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(phase, pedestrian_done, vehicle_done)``, ``(B,)`` each (:meth:`Simulation.status`)."""
        w = self.world
        phase = self.pedestrian.phase[:, 0]
        vehicle_done = w.veh_s - self.params.rear_overhang > w.ped_x + self.params.ped_radius
        return phase, phase == FINISH, vehicle_done[:, 0]

    def stats(self, row: int) -> EpisodeStats:
        """Episode ``row``'s statistics as the single engine keeps them."""

        def event(name: str) -> float | None:
            value = float(self.events[name][row, 0])
            return None if math.isnan(value) else value

        stats = EpisodeStats(collided=bool(self.collided[row]))
        for name in COUNTS:
            setattr(stats, name, int(self.counts[name][row, 0]))
        for name in VALUES:
            setattr(stats, name, float(self.values[name][row, 0]))
        for name in EVENTS:
            setattr(stats, name, event(name))
        return stats

    def layer_metrics(self, row: int, reserved: Sequence[str] = ()) -> dict[str, Any]:
        """What the layers report about episode ``row`` (``episode_metrics``)."""
        reporters = [
            (label, _RowReporter(self.batched[kind], row)) for label, kind in self._reporters
        ]
        return layer_metrics(reporters, reserved)

    def metrics(self, row: int) -> dict[str, Any]:
        """Episode ``row``'s metrics, as :meth:`Simulation.metrics` gives them."""
        scenario = self.scenarios[row]
        if scenario is None:
            raise ValueError(f"row {row}: no episode has been started there (reset it first)")
        w = self.world
        return metrics_of(
            self.stats(row),
            scenario,
            self.params.dt,
            (
                float(self.initial_s[row, 0]),
                float(w.veh_s[row, 0]),
                float(w.veh_v[row, 0]),
                float(w.veh_desired_speed[row, 0]),
            ),
            Phase(int(self.pedestrian.phase[row, 0])),
            self.layer_metrics(row),
            self.layers.names,
        )


def _columns(table: np.ndarray, names: Sequence[str]) -> dict[str, np.ndarray]:
    """``{name: (B, 1) view of table's column}`` for the columns ``names``, in order."""
    return {name: table[:, n : n + 1] for n, name in enumerate(names)}


class _RowReporter:
    """One episode's view of a batched reporter (an :class:`EpisodeReporter`)."""

    def __init__(self, layer: Any, row: int) -> None:
        self.layer, self.row = layer, row

    def episode_metrics(self) -> dict[str, Any]:
        metrics: dict[str, Any] = self.layer.episode_metrics(self.row)
        return metrics
