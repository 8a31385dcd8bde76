"""The simulation core shared by the episode runner, the environments and the experiment.

One step, in the reference code's order: the pedestrian's interaction layer computes its
force from its percept (the gap estimator's view of the vehicle, taken at the end of the
previous step) and takes its phase transition; the vehicle's controller computes u from
its percept (the observed pedestrian track, and the predictor's output when it asks),
which the vehicle's actuator limits turn into the applied command; a collision (the
pedestrian's centre inside the vehicle rectangle inflated by R_p) ends the episode
before anything moves; otherwise both motion layers advance and both roles perceive the
new state. A perception layer that takes actions is asked again at the start of the
step, after the env has handed it the step's action, so its output is that action.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vpi_marl.crowd.scenario import is_crowd
from vpi_marl.geometry import across_lane, distance_to_rectangle, inside_inflated
from vpi_marl.kinds import ROLES, STEP_KINDS
from vpi_marl.metrics import (
    EpisodeStats,
    capped_speed,
    episode_metrics,
    layer_metrics,
    over_speed,
)
from vpi_marl.outputs import Checked, checked_command, checked_force
from vpi_marl.params import Params
from vpi_marl.percepts import PedestrianPercept, VehicleEstimate, VehiclePercept
from vpi_marl.phases import Phase
from vpi_marl.plugins import BUILTIN_DISTRIBUTION
from vpi_marl.protocols import ActionDriven, EpisodeReporter, Stochastic, implements
from vpi_marl.scenario import Scenario
from vpi_marl.specs import LayerSpec, SpecLike, layer_specs
from vpi_marl.track import ObservedTrack
from vpi_marl.world import CROSSING_X, World

#: Gaps are recorded capped at this value [s], as in the golden files.
GAP_RECORD_CAP = 1e9

CROSS, WAIT, FINISH = Phase.CROSS, Phase.WAIT, Phase.FINISH


@dataclass
class Layers:
    """The layers of one scenario, built from their specs: ``layers.predictor`` and so on.

    ``names`` are what metrics and messages call them (the specs' labels, unless a layer
    was put in by other means, such as a trained policy).
    """

    specs: dict[str, LayerSpec]
    built: dict[str, Any]
    names: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.names = {kind: self.names.get(kind, spec.label) for kind, spec in self.specs.items()}
        for kind, layer in self.built.items():
            why = getattr(layer, "crowd_only", None)  # vpi_marl.crowd.policy
            if why:
                raise ValueError(f"{kind} = {self.names[kind]!r} cannot run here: {why}")

    def __getattr__(self, kind: str) -> Any:
        built = self.__dict__.get("built", {})
        if kind in built:
            return built[kind]
        raise AttributeError(f"{type(self).__name__} has no layer kind {kind!r}")

    def replaced(self, names: Mapping[str, str], **layers: Any) -> Layers:
        """A copy with some layers replaced by built objects, called ``names[kind]``."""
        return Layers(dict(self.specs), {**self.built, **layers}, {**self.names, **names})

    def built_in(self, kind: str) -> bool:
        """Whether ``kind``'s layer is a built-in one: vpi-marl's, built from its spec.

        A layer registered by any other distribution (a plugin, or code at run time), or
        put in by other means (:meth:`replaced`), is not: the engines check what it
        returns each step (:mod:`vpi_marl.outputs`).
        """
        spec = self.specs[kind]
        return self.names[kind] == spec.label and spec.entry.distribution == BUILTIN_DISTRIBUTION

    def checked(self, kind: str, layer: Any, method: str, check: Callable[[str, Any], Any]) -> Any:
        """``layer.method``, its output checked by ``check(label, output)`` unless built in.

        ``layer``: this kind's layer or its batched form (:meth:`built_in`).
        """
        if self.built_in(kind):
            return getattr(layer, method)
        return Checked(layer, method, check, f"{kind} {self.names[kind]!r}")

    def learned(self) -> dict[str, dict[str, ActionDriven]]:
        """The layers that take RL actions: role -> {kind: layer}, roles and kinds in order."""
        out: dict[str, dict[str, ActionDriven]] = {}
        for kind in STEP_KINDS:
            layer = self.built[kind.name]
            if implements(layer, ActionDriven):
                out.setdefault(kind.role, {})[kind.name] = layer
        return {role: out[role] for role in ROLES if role in out}

    def refuse_learned(self, prefix: str, why: str) -> None:
        """Raise ValueError if a layer takes RL actions: ``{prefix}{kind} = ... ; {why}``."""
        kind = next((kind for kinds in self.learned().values() for kind in kinds), None)
        if kind is not None:
            raise ValueError(f"{prefix}{kind} = {self.names[kind]!r} takes RL actions; {why}")

    def stochastic(self) -> list[tuple[str, Stochastic]]:
        """``(kind, layer)`` of every layer that draws random numbers, in kind order."""
        return [
            (kind.name, layer)
            for kind in STEP_KINDS
            if implements(layer := self.built[kind.name], Stochastic)
        ]

    def reporters(self) -> list[tuple[str, EpisodeReporter]]:
        """``(label, layer)`` of every layer that reports episode metrics."""
        return [
            (f"{kind.name} {self.names[kind.name]!r}", layer)
            for kind in STEP_KINDS
            if implements(layer := self.built[kind.name], EpisodeReporter)
        ]


def build_layers(params: Params, **specs: SpecLike) -> Layers:
    """Check ``specs`` (by kind: a name or ``{"type": name, **settings}``) and build them.

    Kinds not given take their defaults (:data:`vpi_marl.kinds.DEFAULT_LAYERS`).

    Raises:
        ValueError: for an unknown kind, an unregistered name or bad settings.
    """
    checked = layer_specs(**specs)
    built = {kind: spec.build(params) for kind, spec in checked.items()}
    if is_crowd(built["scenario"]):
        raise ValueError(
            f"scenario = {checked['scenario'].label!r} places a crowd: run it in "
            "vpi_marl.crowd_crossing_v0 or with vpi-marl crowd (this engine runs one "
            "pedestrian and one vehicle)"
        )
    return Layers(checked, built)


class Simulation:
    """One crossing scenario: the world, both roles' layers and percepts, the step loop."""

    def __init__(self, params: Params, layers: Layers, record: bool = False) -> None:
        self.params = params
        self.layers = layers
        self.world = World(params)
        self.track = ObservedTrack(layers.predictor, layers.names["predictor"], params)
        #: What the pedestrian knows (its own state, its estimate of the vehicle).
        self.pedestrian_percept = PedestrianPercept()
        #: What the vehicle knows (its own state, the observed pedestrian track).
        self.vehicle_percept = VehiclePercept(self.track)
        #: Keep the per-step rows in :attr:`trajectory` (emptied by each reset).
        self.record = record
        self.trajectory: list[dict[str, Any]] = []
        self.stats = EpisodeStats()
        self.scenario: Scenario | None = None
        #: Distance [m] from the pedestrian's centre to the vehicle contour, now.
        self.distance = math.inf
        self.collided = False
        self._s0 = 0.0
        self._front_overhang = params.front_overhang
        self._n_steps = params.n_steps
        self._rear_overhang, self._ped_radius = params.rear_overhang, params.ped_radius
        half = 0.5 * params.vehicle_width
        self._vehicle_y = (params.lane_centre_y - half, params.lane_centre_y + half)
        # Farther than R_p * sqrt(2) from the rectangle the centre cannot be inside the
        # box inflated by R_p, so the collision test is skipped.
        self._collision_reach = params.ped_radius * math.sqrt(2.0)
        # The conflict area (the lane at the crossing line) as bounds on ped_y and veh_s:
        # the body overlaps the lane once ped_y > -R_p and has left it once
        # ped_y > W_lane + R_p; the vehicle occupies the line widened by R_p from
        # front >= -R_p until rear > +R_p. A pedestrian that starts beyond the lane's far
        # edge (a scenario's far side) crosses the other way: its y is mirrored about the
        # lane (W_lane - y) for these tests.
        r = params.ped_radius
        self._ped_entry_y = -r
        self._ped_exit_y = params.lane_width + r
        self._lane_width = params.lane_width
        self._from_far_side = False
        self._vehicle_entry_s = CROSSING_X - r - params.front_overhang
        self._vehicle_exit_s = CROSSING_X + r + params.rear_overhang
        #: ``(label, layer)`` of the layers that report episode metrics.
        self.reporters = layers.reporters()
        self._stochastic = layers.stochastic()
        self._gap_estimator_label = f"gap_estimator {layers.names['gap_estimator']!r}"
        self._refresh_estimate = implements(layers.gap_estimator, ActionDriven)
        self._refresh_prediction = implements(layers.predictor, ActionDriven)
        self._refresh = self._refresh_estimate or self._refresh_prediction
        # Bound once: the layers never change for a simulation.
        self._pedestrian = layers.pedestrian
        self._force = layers.checked("pedestrian", layers.pedestrian, "force", checked_force)
        self._command = layers.checked("vehicle", layers.vehicle, "command", checked_command)
        self._limit = layers.vehicle_dynamics.limit
        self._advance_pedestrian = layers.pedestrian_dynamics.advance
        self._advance_vehicle = layers.vehicle_dynamics.advance
        self._estimate = layers.gap_estimator.estimate

    @property
    def gap(self) -> float:
        """The pedestrian's current gap estimate t_gap [s]."""
        return self.pedestrian_percept.vehicle.gap

    def reset(self, scenario: Scenario, rng: np.random.Generator | None = None) -> None:
        """Place both agents for ``scenario``, reset every layer and perceive.

        ``rng`` is the episode's generator (the one ``scenario`` was drawn from): each
        layer that draws random numbers (:class:`~vpi_marl.protocols.Stochastic`) gets a
        generator seeded from it, in kind order; nothing is drawn from it otherwise.

        Raises:
            ValueError: without ``rng`` when a layer draws random numbers; for a
                scenario whose pedestrian starts inside the vehicle or an occluder
                (:meth:`~vpi_marl.scenario.Scenario.check_layout`, for a start or
                occluders of its own).
        """
        if scenario.custom_layout:
            scenario.check_layout(self.params)
        if self._stochastic:
            if rng is None:
                kinds = [kind for kind, _ in self._stochastic]
                raise ValueError(
                    f"the {', '.join(kinds)} layer(s) draw random numbers: reset(scenario, "
                    "rng) needs the episode's generator"
                )
            for _, layer in self._stochastic:
                layer.reseed(np.random.default_rng(int(rng.integers(2**63))))
        p = self.params
        w = self.world
        w.t, w.k = 0.0, 0
        w.ped_x, w.ped_y, w.ped_vx, w.ped_vy = scenario.pedestrian_start(p)
        w.ped_desired_speed = scenario.ped_desired_speed
        w.gap_threshold = scenario.gap_threshold
        w.veh_s = CROSSING_X - scenario.d_front - p.front_overhang
        w.veh_v = w.veh_desired_speed = scenario.vehicle_speed
        w.veh_u = 0.0
        layers = self.layers
        layers.gap_estimator.reset()
        layers.pedestrian_dynamics.reset()
        layers.vehicle_dynamics.reset()
        self.track.reset(scenario.occluders)
        ped, veh = self.pedestrian_percept, self.vehicle_percept
        ped.desired_speed, ped.gap_threshold = w.ped_desired_speed, w.gap_threshold
        veh.desired_speed = w.veh_desired_speed
        self._perceive()
        layers.pedestrian.reset(ped)
        layers.vehicle.reset(veh)
        phase = layers.pedestrian.phase
        if not isinstance(phase, Phase):
            raise TypeError(
                f"pedestrian {layers.names['pedestrian']!r} reports the phase {phase!r}; "
                "expected a vpi_marl.phases.Phase"
            )
        self.scenario = scenario
        self.trajectory = []
        self.distance = self._distance()
        stats = self.stats = EpisodeStats(min_vehicle_speed=w.veh_v, min_distance=self.distance)
        self.collided = False
        self._s0 = w.veh_s
        # A road user that starts inside (or past) the conflict area entered it at t = 0.
        self._from_far_side = w.ped_y > self._ped_exit_y
        if across_lane(w.ped_y, self._from_far_side, self._lane_width) > self._ped_entry_y:
            stats.ped_entry_time = 0.0
        if w.veh_s >= self._vehicle_entry_s:
            stats.vehicle_entry_time = 0.0
            if w.veh_s > self._vehicle_exit_s:
                stats.vehicle_exit_time = 0.0

    def _perceive(self) -> None:
        """Both roles perceive the world as it is now: own states, track and estimate."""
        w = self.world
        t, s = w.t, w.veh_s
        ped = self.pedestrian_percept
        ped.t = t
        ped.x = w.ped_x
        ped.y = w.ped_y
        ped.vx = w.ped_vx
        ped.vy = w.ped_vy
        veh = self.vehicle_percept
        veh.t = t
        veh.s = s
        veh.v = w.veh_v
        veh.u = w.veh_u
        veh.front = s + self._front_overhang
        self.track.observe(w)
        estimate = self._estimate(w)
        if type(estimate) is not VehicleEstimate:
            estimate = self._checked_estimate(estimate)
        ped.vehicle = estimate

    def _checked_estimate(self, estimate: Any) -> VehicleEstimate:
        if not isinstance(estimate, VehicleEstimate):
            raise TypeError(
                f"{self._gap_estimator_label} returned {estimate!r}; expected a "
                "vpi_marl.percepts.VehicleEstimate (the vehicle's contour, speed, command "
                "and gap; a bare gap is no longer enough)"
            )
        return estimate

    @property
    def phase(self) -> Phase:
        """The pedestrian's phase now (its interaction layer's)."""
        phase: Phase = self._pedestrian.phase
        return phase

    def status(self) -> tuple[Phase, bool, bool]:
        """``(phase, pedestrian_done, vehicle_done)`` now: the core's rule for who is done.

        The pedestrian is done in the finish phase; the vehicle once its rear bumper has
        passed the pedestrian's body.
        """
        w = self.world
        phase = self._pedestrian.phase
        vehicle_done = w.veh_s - self._rear_overhang > w.ped_x + self._ped_radius
        return phase, phase == FINISH, vehicle_done

    @property
    def initial_s(self) -> float:
        """The vehicle's reference position s at reset [m]."""
        return self._s0

    def _distance(self) -> float:
        w = self.world
        s = w.veh_s  # the box of World.vehicle_box, from constants looked up once
        y_min, y_max = self._vehicle_y
        distance: float = distance_to_rectangle(
            w.ped_x, w.ped_y, s - self._rear_overhang, s + self._front_overhang, y_min, y_max
        )
        return distance

    def step(self) -> bool:
        """Advance one step; returns True if a collision was detected (nothing moved).

        Raises:
            RuntimeError: past the time limit (``n_steps`` steps after :meth:`reset`),
                before anything changes.
        """
        w = self.world
        if w.k >= self._n_steps:
            raise RuntimeError(
                f"the episode is over: {w.k} steps of {self._n_steps} (the time limit) are "
                "done; reset before stepping again"
            )
        p = self.params
        stats = self.stats
        ped = self.pedestrian_percept
        if self._refresh:  # an action-driven perception layer: its output is this action
            if self._refresh_estimate:
                ped.vehicle = self._checked_estimate(self._estimate(w))
            if self._refresh_prediction:
                self.track.refresh()
        gap = ped.vehicle.gap
        pedestrian = self._pedestrian
        phase_before = pedestrian.phase
        fx, fy = self._force(ped)
        u = self._limit(w, self._command(self.vehicle_percept))
        stats.steps += 1
        phase = pedestrian.phase
        collided = (
            self.distance <= self._collision_reach
            and (not p.collision_only_while_crossing or phase_before == CROSS)
            and inside_inflated(w.ped_x, w.ped_y, *w.vehicle_box(), p.ped_radius)
        )
        t_row = w.t if collided else (w.k + 1) * p.dt
        if phase == CROSS:
            if stats.crossing_start_time is None:
                stats.crossing_start_time = t_row
                stats.accepted_gap = gap
        elif phase == FINISH and stats.finish_time is None:
            stats.finish_time = t_row
        if collided:
            self.collided = stats.collided = True
            if self.record:
                self._record(t_row, phase, u, gap)
            return True
        self._advance_pedestrian(w, fx, fy)
        self._advance_vehicle(w, u)
        w.k += 1
        w.t = t_row
        self._perceive()
        stats.moves += 1
        if phase_before == WAIT:
            stats.wait_steps += 1
        # Conflict-area events, on the state after the step; nothing to test once out.
        if stats.ped_exit_time is None:
            if w.veh_v < stats.min_speed_before_ped_exit:
                stats.min_speed_before_ped_exit = w.veh_v
            crossed = across_lane(w.ped_y, self._from_far_side, self._lane_width)
            if crossed > self._ped_entry_y:
                if stats.ped_entry_time is None:
                    stats.ped_entry_time = t_row
                if crossed > self._ped_exit_y:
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
        v = w.veh_v
        if v < stats.min_vehicle_speed:
            stats.min_vehicle_speed = v
        desired = w.veh_desired_speed
        stats.capped_speed_sum += capped_speed(v, desired)
        stats.over_speed_steps += over_speed(v, desired)
        if self.record:
            self._record(t_row, phase, u, gap)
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

    def _record(self, t: float, phase: Phase, u: float, gap: float) -> None:
        w = self.world
        self.trajectory.append(
            {
                "t": t,
                "ped": [w.ped_x, w.ped_y, w.ped_vx, w.ped_vy],
                "ped_state": Phase(phase).label,
                "veh": [w.veh_s, w.veh_v],
                "u": u,
                "gap": min(gap, GAP_RECORD_CAP),
            }
        )

    def metrics(self) -> dict[str, Any]:
        """The episode's metrics as a flat dict (:func:`vpi_marl.metrics.episode_metrics`)."""
        return episode_metrics(self)

    def layer_metrics(self, reserved: Collection[str] = ()) -> dict[str, Any]:
        """What the layers report about the episode (``episode_metrics()``).

        ``reserved`` names a layer may not use besides the core's (the env's info keys).
        """
        return layer_metrics(self.reporters, reserved)
