"""The crowd engine: B episodes of several pedestrians and vehicles, stepped at once.

Arrays have a leading batch axis and an agent axis per role (pedestrians ``(B, n_ped)``,
vehicles ``(B, n_veh)``, the vehicle states in their lanes' frames,
:mod:`vpi_marl.crowd.scenario`). One step is the paper's order
(:class:`vpi_marl.simulation.Simulation`): every pedestrian's force and transition
(:mod:`vpi_marl.crowd.pedestrians`), every vehicle's command and its actuator limits
(:mod:`vpi_marl.crowd.vehicles`), the collision test before anything moves, both motion
layers (the presets' point mass and longitudinal dynamics), then perception. A
pedestrian appears at its spawn time once its disc is clear of every present
pedestrian's (until then it is absent: it exerts no force, cannot be hit and is not
perceived; one still waiting for its slot when its episode ends never appears). A
collision of any pedestrian with any vehicle ends its episode, as does the time limit,
or every pedestrian finished and every vehicle clear of the crosswalk. Learned agents
take their commands from :meth:`CrowdSimulation.set_actions`; the other pedestrians
are the crowd's social force model, or all follow the commands of a pedestrian layer
with a crowd form (:func:`crowd_pedestrian_layer`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vpi_marl.batched.adapter import overridden_since
from vpi_marl.batched.protocols import BatchedStochastic
from vpi_marl.batched.state import BatchedWorld, VehiclePercepts
from vpi_marl.crowd.pedestrians import (
    APPROACH,
    CROSS,
    FINISH,
    WAIT,
    CrowdPedestrianSettings,
    CrowdSocialForce,
    progress,
)
from vpi_marl.crowd.scenario import CrowdScenario, Road
from vpi_marl.crowd.vehicles import LaneFrames, Watcher, crowd_filters
from vpi_marl.geometry import distance_to_rectangle, inside_inflated, sight_blocked
from vpi_marl.layers.pedestrian_motion import PointMassPedestrian
from vpi_marl.layers.social_force import SocialForcePedestrian
from vpi_marl.layers.vehicle_motion import LongitudinalVehicle
from vpi_marl.metrics import capped_speed, efficiency, over_speed
from vpi_marl.params import Params
from vpi_marl.protocols import ActionDriven, CrowdScenarioSampler, Stochastic, implements
from vpi_marl.specs import LayerSpec, SpecLike


def crowd_pedestrian_layer(spec: LayerSpec, params: Params, num_envs: int) -> Any:
    """The crowd form of pedestrian layer ``spec`` for B crowds; None for ``social_force``.

    ``social_force`` is the crowd's own social force model
    (:class:`~vpi_marl.crowd.pedestrians.CrowdSocialForce`). Another layer runs in
    crowds through its batched form's ``crowd_command(observations)``: every pedestrian's
    desired velocity in its own frame, ``(B, n_ped, 2)`` [m/s], from its
    :mod:`vpi_marl.crowd_crossing_v0` observation (:mod:`vpi_marl.crowd.policy`); its
    ``reset(rows)``, if it has one, is called for the rows of new episodes.

    Raises:
        ValueError: for a layer that takes RL actions, draws random numbers (a crowd has
            no generators for it) or has no crowd form.
    """
    layer = spec.build(params)
    if type(layer) is SocialForcePedestrian:
        return None
    if implements(layer, ActionDriven):
        raise ValueError(
            f"pedestrian = {spec.label!r} takes RL actions: a crowd's learned pedestrians "
            "are chosen by agent (crowd_crossing_v0's learned=...), the others need a model"
        )
    if implements(layer, Stochastic):
        raise ValueError(
            f"pedestrian = {spec.label!r} draws random numbers (it has reseed): a crowd's "
            "pedestrian layer gets no generators; give it a deterministic crowd form"
        )
    make = getattr(layer, "batched", None)
    batched = make(num_envs) if callable(make) else None
    if not callable(getattr(batched, "crowd_command", None)):
        raise ValueError(
            f"pedestrian = {spec.label!r} has no crowd form: a crowd's pedestrians are its "
            "social force model ('social_force') or follow a layer whose batched form "
            "gives each one's desired velocity from its crowd observation (crowd_command, "
            "such as 'crowd_policy' with its checkpoint; see the plugin guide)"
        )
    return batched


def batched_vehicle_layer(
    spec: LayerSpec, params: Params, rows: int, what: str, following: bool = False
) -> Any:
    """The batched form of a vehicle controller for ``rows`` vehicle rows, or ValueError.

    ``following``: for the car-following layer, which takes each vehicle's one-on-one
    view of its leader (a layer that reads the crowd's observations cannot).
    """
    layer = spec.build(params)
    if implements(layer, ActionDriven):
        raise ValueError(
            f"{what} = {spec.label!r} takes RL actions: a crowd's learned vehicles are "
            "chosen by agent (crowd_crossing_v0's learned=...), the others need a controller"
        )
    make = getattr(layer, "batched", None)
    if make is None:
        raise ValueError(
            f"{what} = {spec.label!r} has no batched form: the crowd runs a vehicle "
            "controller on every vehicle at once (see the plugin guide, 'the batched form')"
        )
    stale = overridden_since("vehicle", layer)
    if stale:
        raise ValueError(
            f"{what} = {spec.label!r} overrides {', '.join(stale)} but inherits its "
            "batched form, which would run in its place: the crowd runs a vehicle "
            "controller's batched form on every vehicle at once; give the layer its own "
            "batched(num_envs) (see the plugin guide, 'the batched form')"
        )
    batched = make(rows)
    if following and hasattr(batched, "crowd_command"):
        raise ValueError(
            f"{what} = {spec.label!r} reads the crowd's observations: it drives vehicles as "
            "their vehicle layer (vehicle=...), not as the car-following layer, which "
            "takes each vehicle's view of its leader (idm, or another controller)"
        )
    if implements(layer, Stochastic) and not implements(batched, BatchedStochastic):
        raise ValueError(
            f"{what} = {spec.label!r} draws random numbers (it has reseed) but its batched "
            "form has no reseed(rows, rngs): the crowd would run it without its "
            "episodes' generators; give the batched form a reseed (see the plugin guide)"
        )
    return batched


def car_following_spec(spec: SpecLike) -> LayerSpec | None:
    """A car-following spec checked: a vehicle layer's, or None for None or ``"none"``.

    Raises:
        ValueError: for a spec that is not a vehicle layer's, naming ``car_following``.
    """
    if spec is None or spec == "none":
        return None
    try:
        return LayerSpec.of("vehicle", spec)
    except ValueError as error:
        raise ValueError(f"car_following: {error} (or 'none' for no car following)") from None


def vehicle_specs(vehicle: SpecLike | Sequence[SpecLike], n_veh: int) -> list[LayerSpec]:
    """Each vehicle's interaction layer: ``vehicle`` for all, or a list of one per vehicle.

    Raises:
        ValueError: for a list of another length, or a bad spec (naming the vehicle).
    """
    if not isinstance(vehicle, list | tuple):
        return [LayerSpec.of("vehicle", vehicle)] * n_veh
    if len(vehicle) != n_veh:
        raise ValueError(
            f"vehicle = {list(vehicle)!r}: {len(vehicle)} specs for {n_veh} vehicles; give "
            "one spec (for all the vehicles), or a list of one per vehicle (vehicle_0 first)"
        )
    specs = []
    for j, spec in enumerate(vehicle):
        try:
            specs.append(LayerSpec.of("vehicle", spec))
        except ValueError as error:
            raise ValueError(f"vehicle[{j}]: {error}") from None
    return specs


@dataclass
class VehicleGroup:
    """The vehicles that run one interaction layer: its batched form on every vehicle row.

    ``columns`` (``(n_veh,)``) marks the group's vehicles and ``rows`` (``(B * n_veh,)``)
    their rows, both None when it is every vehicle; the layer computes the others' rows
    too (they are not used), except where it computes active rows only (``active``: the
    running rows of the group's vehicles).
    """

    spec: LayerSpec
    layer: Any
    columns: np.ndarray | None
    rows: np.ndarray | None


#: The per-agent statistics, reset to their allocated values with each new episode.
STATISTICS = (
    "steps",
    "appearance_time",
    "wait_steps",
    "line_wait_steps",
    "crossing_start_time",
    "finish_time",
    "accepted_gap",
    "ped_min_distance",
    "ped_collided",
    "veh_min_distance",
    "veh_min_speed",
    "veh_speed_sum",
    "veh_capped_speed_sum",
    "veh_over_speed_steps",
    "veh_max_abs_accel",
    "veh_collided",
    "veh_clear_time",
)


class CrowdSimulation:
    """B crowd episodes in lockstep (see the module)."""

    def __init__(
        self,
        params: Params,
        road: Road,
        veh_lane: np.ndarray,
        n_ped: int,
        num_envs: int,
        vehicle: SpecLike | Sequence[SpecLike] = "oac",
        car_following: SpecLike | None = "idm",
        predictor: SpecLike = "constant_velocity",
        pedestrian: SpecLike = "social_force",
        pedestrian_settings: CrowdPedestrianSettings | None = None,
        learned_pedestrians: Sequence[int] = (),
        learned_vehicles: Sequence[int] = (),
        clear_x: float = 3.0,
    ) -> None:
        """Crowds of ``n_ped`` pedestrians and the vehicles of lanes ``veh_lane``.

        ``vehicle`` is every vehicle's interaction layer, or a list of one per vehicle
        (``vehicle_0`` first: mixed traffic); ``car_following`` the layer whose command
        caps it behind a leader (None or ``"none"``: none); ``predictor`` how every
        vehicle predicts each pedestrian it perceives (``constant_velocity``, or one
        filter per vehicle and pedestrian: ``kalman``; :mod:`vpi_marl.crowd.vehicles`);
        ``pedestrian`` the model of every pedestrian but the learned ones (the crowd's
        social force model, or a layer with a crowd form: :func:`crowd_pedestrian_layer`),
        ``pedestrian_settings`` the crowd social force model's settings; ``clear_x`` [m]
        is where a vehicle's rear bumper has cleared the crosswalk (lane frame).

        Raises:
            ValueError: for a vehicle layer without a batched form, a list of vehicle
                layers of another length than the vehicles, or a predictor or pedestrian
                layer without a crowd form.
        """
        self.params = road.params(params)
        p = self.params
        self.road = road
        self.num_envs, self.n_ped, self.n_veh = num_envs, n_ped, len(veh_lane)
        rows = num_envs * self.n_veh
        self.world = BatchedWorld.zeros(p, num_envs, n_ped, self.n_veh)
        self.frames = LaneFrames(p, road, np.asarray(veh_lane, dtype=np.int64))
        self.pedestrians = CrowdSocialForce(
            p,
            road,
            self.frames.lane,
            pedestrian_settings or CrowdPedestrianSettings(),
            num_envs,
            n_ped,
        )
        self.pedestrian_motion = PointMassPedestrian(p)
        self.vehicle_motion = LongitudinalVehicle(p)
        self.vehicle_specs = vehicle_specs(vehicle, self.n_veh)
        self.vehicle_groups = self._vehicle_groups(vehicle, max(rows, 1))
        self.following_spec = car_following_spec(car_following)
        self.following = (
            None
            if self.following_spec is None
            else batched_vehicle_layer(
                self.following_spec, p, max(rows, 1), "car_following", following=True
            )
        )
        #: ``(label, layer)`` of the vehicle layers that draw random numbers (each computes
        #: every vehicle's row).
        labelled = [(group.spec.label, group.layer) for group in self.vehicle_groups]
        if self.following_spec is not None:
            labelled.append((f"{self.following_spec.label} (car following)", self.following))
        self._stochastic = [
            (label, layer) for label, layer in labelled if implements(layer, BatchedStochastic)
        ]
        #: Whether a vehicle layer reads the crowd's observations (vpi_marl.crowd.policy).
        self._reads_observations = any(
            hasattr(group.layer, "crowd_command") for group in self.vehicle_groups
        )
        self.predictor_spec = LayerSpec.of("predictor", predictor)
        filters = crowd_filters(self.predictor_spec, p, (num_envs, self.n_veh, n_ped))
        self.watcher = Watcher(p, self.frames, max(rows, 1), filters)
        self.learned_pedestrian = np.zeros(n_ped, dtype=bool)
        self.learned_pedestrian[list(learned_pedestrians)] = True
        self.pedestrian_spec = LayerSpec.of("pedestrian", pedestrian)
        self.pedestrian_layer = crowd_pedestrian_layer(self.pedestrian_spec, p, num_envs)
        #: the pedestrians who follow a command: the learned ones' actions, or the
        #: pedestrian layer's when it is not the social force model
        self.commanded_pedestrian = self.learned_pedestrian | (self.pedestrian_layer is not None)
        #: whether the pedestrian layer walks anyone (not all of them are learned)
        self._layer_walks = self.pedestrian_layer is not None and not self.learned_pedestrian.all()
        self.learned_vehicle = np.zeros(self.n_veh, dtype=bool)
        self.learned_vehicle[list(learned_vehicles)] = True
        self.ped_command = np.zeros((num_envs, n_ped, 2))  # own-frame desired velocity
        self.veh_command = np.zeros((num_envs, self.n_veh))
        #: ``(B, n_veh)``: each vehicle's command from its layers in the last step, the
        #: learned ones' too (the ``vehicle=`` layer's, capped behind a leader; before
        #: the actuator limits): what a teacher commands (examples/train_crowd_torchrl.py)
        self.layer_command = np.zeros((num_envs, self.n_veh))
        self.clear_x = clear_x
        self.from_far_side = np.zeros((num_envs, n_ped), dtype=bool)
        self.spawn_time = np.zeros((num_envs, n_ped))
        self.present = np.zeros((num_envs, n_ped), dtype=bool)
        self.perceived = np.zeros((num_envs, self.n_veh, n_ped), dtype=bool)
        self.occluders = np.full((num_envs, 0, 4), np.nan)
        self.running = np.zeros(num_envs, dtype=bool)
        self.collided = np.zeros(num_envs, dtype=bool)
        #: ``(B, n_ped, n_veh)``: each pedestrian's distance to each vehicle contour [m]
        #: (a view of ``(B, n_veh, n_ped)``, :meth:`_distance_now`)
        self.distance = np.full((num_envs, self.n_veh, n_ped), np.inf).transpose(0, 2, 1)
        self.scenarios: list[CrowdScenario | None] = [None] * num_envs
        #: The scenario layer whose episodes run here, when built by :meth:`of_scenario`.
        self.sampler: CrowdScenarioSampler | None = None
        self._reach = p.ped_radius * math.sqrt(2.0)
        self._allocate_stats()

    def _vehicle_groups(
        self, vehicle: SpecLike | Sequence[SpecLike], rows: int
    ) -> list[VehicleGroup]:
        """One group per distinct vehicle layer, in the order the vehicles first use it."""
        p = self.params
        if not isinstance(vehicle, list | tuple):
            spec = LayerSpec.of("vehicle", vehicle)  # built even without vehicles: checked
            layer = batched_vehicle_layer(spec, p, rows, "vehicle")
            return [VehicleGroup(spec, layer, None, None)]
        distinct: list[LayerSpec] = []  # compared, not hashed: settings may be lists
        for spec in self.vehicle_specs:
            if spec not in distinct:
                distinct.append(spec)
        groups = []
        for spec in distinct:
            columns = np.array([mine == spec for mine in self.vehicle_specs])
            where = f"vehicle[{int(columns.argmax())}]"
            layer = batched_vehicle_layer(spec, p, rows, where)
            groups.append(VehicleGroup(spec, layer, columns, np.tile(columns, self.num_envs)))
        return groups

    @property
    def vehicle_label(self) -> str:
        """The vehicles' interaction layer, or each vehicle's in a list when they differ."""
        labels = [spec.label for spec in self.vehicle_specs]
        if len(self.vehicle_groups) == 1:
            return self.vehicle_groups[0].spec.label
        return "[" + ", ".join(labels) + "]"

    @classmethod
    def of_scenario(
        cls, params: Params, sampler: CrowdScenarioSampler, num_envs: int, **options: Any
    ) -> CrowdSimulation:
        """The crowds of a crowd scenario layer (its road, agents and lanes), ``num_envs`` rows.

        ``options`` are the other arguments of the constructor; the engine keeps
        ``sampler``, whose episodes it runs.
        """
        sim = cls(
            params,
            sampler.road,
            sampler.veh_lane,
            sampler.n_ped,
            num_envs,
            clear_x=sampler.clear_x,
            **options,
        )
        sim.sampler = sampler
        return sim

    # -- statistics ----------------------------------------------------------------------
    def _allocate_stats(self) -> None:
        """The per-agent statistics, each allocated at its value for a new episode."""
        b, n, k, lanes = self.num_envs, self.n_ped, self.n_veh, self.road.lanes
        self.steps = np.zeros(b, dtype=np.int64)
        self.appearance_time = np.full((b, n), np.nan)  # [s]; NaN until it appears
        self.wait_steps = np.zeros((b, n), dtype=np.int64)
        self.line_wait_steps = np.zeros((b, n), dtype=np.int64)
        self.crossing_start_time = np.full((b, n), np.nan)
        self.finish_time = np.full((b, n), np.nan)
        self.accepted_gap = np.full((b, n, lanes), np.nan)
        self.ped_min_distance = np.full((b, n), np.inf)
        self.ped_collided = np.zeros((b, n), dtype=bool)
        self.veh_min_distance = np.full((b, k), np.inf)
        self.veh_min_speed = np.full((b, k), np.inf)
        self.veh_speed_sum = np.zeros((b, k))
        self.veh_capped_speed_sum = np.zeros((b, k))  # min(v, v_0,veh) summed [m/s]
        self.veh_over_speed_steps = np.zeros((b, k), dtype=np.int64)
        self.veh_max_abs_accel = np.zeros((b, k))
        self.veh_collided = np.zeros((b, k), dtype=bool)
        self.veh_clear_time = np.full((b, k), np.nan)
        #: each statistic's value at the start of an episode (one row)
        self._new_episode = {name: getattr(self, name)[0].copy() for name in STATISTICS}
        #: per pedestrian and vehicle, ``(B, n_ped, n_veh)``: when each entered their
        #: conflict area first and when it left it last (:meth:`_record_conflicts`), NaN
        #: until it does (views of ``(B, n_veh, n_ped)`` arrays)
        self.conflict_times = {
            name: np.full((b, k, n), np.nan).transpose(0, 2, 1)
            for name in ("ped_entry", "ped_exit", "veh_entry", "veh_exit")
        }
        #: per road user (``"ped"``, ``"veh"``), ``(n_veh, n_ped, B)``: whether each pair's
        #: pedestrian or vehicle was in their conflict area at its last live step
        self._in_conflict_area = {who: np.zeros((k, n, b), dtype=bool) for who in ("ped", "veh")}

    def _zero_stats(self, rows: np.ndarray) -> None:
        """The per-agent statistics of new episodes in ``rows``."""
        for name, initial in self._new_episode.items():
            getattr(self, name)[rows] = initial
        for times in self.conflict_times.values():
            times[rows] = np.nan
        for inside in self._in_conflict_area.values():
            inside[:, :, rows] = False

    # -- reset ---------------------------------------------------------------------------
    def reset(
        self,
        rows: Sequence[int] | np.ndarray,
        scenarios: Sequence[CrowdScenario],
        rngs: Sequence[np.random.Generator] | None = None,
    ) -> None:
        """Start ``scenarios[n]`` in ``rows[n]``, with ``rngs[n]`` its episode's generator.

        The generators are needed only when a vehicle layer draws random numbers
        (``reseed``): each such layer gets one generator per vehicle of the episode,
        seeded from the episode's (layers in the order of the vehicles' groups, then the
        car-following layer; vehicles in order), as
        :meth:`vpi_marl.simulation.Simulation.reset` seeds its layers.

        Raises:
            ValueError: for a scenario of other agent counts or lanes, one whose road
                users start inside each other or an occluder, or no generators when a
                vehicle layer draws random numbers (nothing is reset then).
        """
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        if len(rows) != len(scenarios):
            raise ValueError(f"reset: {len(rows)} rows and {len(scenarios)} scenarios")
        if rngs is not None and len(rngs) != len(rows):
            raise ValueError(f"reset: {len(rows)} rows and {len(rngs)} generators (rngs)")
        if self._stochastic and rngs is None:
            labels = ", ".join(repr(label) for label, _ in self._stochastic)
            raise ValueError(
                f"reset: the vehicle layer(s) {labels} draw random numbers: reset needs "
                "each episode's generator (rngs, one per row)"
            )
        for row, scenario in zip(rows.tolist(), scenarios, strict=True):
            if scenario.n_ped != self.n_ped or scenario.n_veh != self.n_veh:
                raise ValueError(
                    f"reset of row {row}: the scenario has {scenario.n_ped} pedestrians and "
                    f"{scenario.n_veh} vehicles; this engine runs {self.n_ped} and {self.n_veh}"
                )
            if not np.array_equal(scenario.veh_lane, self.frames.lane):
                raise ValueError(
                    f"reset of row {row}: veh_lane = {scenario.veh_lane.tolist()}; this "
                    f"engine's vehicles drive in lanes {self.frames.lane.tolist()}"
                )
            try:
                scenario.check_layout(self.params, self.road)
            except ValueError as error:
                raise ValueError(f"reset of row {row}: {error}") from None
        w = self.world
        w.t[rows] = 0.0
        w.k[rows] = 0
        stack = np.stack
        w.ped_x[rows] = stack([s.ped_x for s in scenarios])
        w.ped_y[rows] = stack([s.ped_y for s in scenarios])
        far = stack([s.from_far_side for s in scenarios])
        speeds = stack([s.ped_desired_speed for s in scenarios])
        self.from_far_side[rows] = far
        w.ped_vx[rows] = 0.0
        w.ped_vy[rows] = np.where(far, -speeds, speeds)
        w.ped_desired_speed[rows] = speeds
        w.gap_threshold[rows] = stack([s.gap_threshold for s in scenarios])
        self.spawn_time[rows] = stack([s.spawn_time for s in scenarios])
        w.veh_s[rows] = stack([s.veh_s for s in scenarios])
        vehicle_speeds = stack([s.vehicle_speed for s in scenarios])
        w.veh_v[rows] = vehicle_speeds
        w.veh_desired_speed[rows] = vehicle_speeds
        w.veh_u[rows] = 0.0
        most = max(len(s.occluders) for s in scenarios)
        if most > self.occluders.shape[1]:
            grown = np.full((self.num_envs, most, 4), np.nan)
            grown[:, : self.occluders.shape[1]] = self.occluders
            self.occluders = grown
        self.occluders[rows] = np.nan
        for row, scenario in zip(rows.tolist(), scenarios, strict=True):
            if scenario.occluders:
                self.occluders[row, : len(scenario.occluders)] = scenario.occluders
            self.scenarios[row] = scenario
        self.pedestrians.reset(rows, w.ped_x[rows])
        self.present[rows] = self.spawn_time[rows] <= 0.0
        self.perceived[rows] = False
        self.watcher.forget(rows)
        self.ped_command[rows] = 0.0
        self.veh_command[rows] = 0.0
        if hasattr(self.pedestrian_layer, "reset"):
            self.pedestrian_layer.reset(rows)
        vehicle_rows = (rows[:, None] * self.n_veh + np.arange(self.n_veh)).reshape(-1)
        if self._stochastic:
            assert rngs is not None  # checked above
            self._reseed(vehicle_rows, rngs)
        percept = self._vehicle_percept()
        for group in self.vehicle_groups:
            group.layer.reset(vehicle_rows, percept)
        if self.following is not None:
            self.following.reset(vehicle_rows, percept)
        self._perceive(rows)
        self.running[rows] = True
        self.collided[rows] = False
        self._zero_stats(rows)
        self.appearance_time[rows] = np.where(self.present[rows], 0.0, np.nan)
        self.distance[rows] = self._distance_now(rows)
        self.ped_min_distance[rows], self.veh_min_distance[rows] = self._nearest_distances(rows)
        self.veh_min_speed[rows] = w.veh_v[rows]

    def _reseed(self, vehicle_rows: np.ndarray, rngs: Sequence[np.random.Generator]) -> None:
        """Each random layer's generators for the vehicles (``vehicle_rows``) of new episodes.

        A layer computes every vehicle's row (a group's other vehicles' too, unused), so
        it gets a generator for each.
        """
        seeds = [
            [[int(rng.integers(2**63)) for _ in range(self.n_veh)] for _ in self._stochastic]
            for rng in rngs
        ]
        for n, (_, layer) in enumerate(self._stochastic):
            layer.reseed(
                vehicle_rows,
                [np.random.default_rng(seed) for episode in seeds for seed in episode[n]],
            )

    # -- perception ----------------------------------------------------------------------
    def _perceive(self, rows: np.ndarray | None = None) -> None:
        """Each vehicle perceives the present pedestrians in its line of sight (for good)."""
        visible = np.broadcast_to(self.present[:, None, :], self.perceived.shape)
        if self.occluders.shape[1] and np.isfinite(self.occluders).any():
            # the line of sight of the pairs not perceived yet only (it is for good)
            pending = visible & ~self.perceived
            if rows is not None:
                chosen = np.zeros(self.num_envs, dtype=bool)
                chosen[rows] = True
                pending = pending & chosen[:, None, None]
            b, j, i = np.nonzero(pending)
            if b.size:
                w, frames = self.world, self.frames
                sensor_x = frames.direction[j] * (w.veh_s[b, j] + self.params.front_overhang)
                blocked = sight_blocked(
                    sensor_x, frames.centre_y[j], w.ped_x[b, i], w.ped_y[b, i], self.occluders[b]
                )
                self.perceived[b[~blocked], j[~blocked], i[~blocked]] = True
            return
        if rows is None:
            self.perceived |= visible
        else:
            self.perceived[rows] |= visible[rows]

    def _vehicle_percept(self) -> VehiclePercepts:
        """Every vehicle's one-on-one percept, ``(B * n_veh, 1)`` rows (see crowd.vehicles)."""
        w, p = self.world, self.params
        view = self.watcher.update(w.veh_s, (w.ped_x, w.ped_y, w.ped_vx, w.ped_vy), self.perceived)
        gap, speed = self.frames.leaders(w.veh_s, w.veh_v)
        column = (-1, 1)
        return VehiclePercepts(
            view,  # type: ignore[arg-type]
            np.repeat(w.t, self.n_veh),
            w.veh_s.reshape(column),
            (w.veh_s + p.front_overhang).reshape(column),
            w.veh_v.reshape(column),
            w.veh_u.reshape(column),
            w.veh_desired_speed.reshape(column),
            gap.reshape(column),
            speed.reshape(column),
        )

    def _distance_now(self, rows: np.ndarray | None = None) -> np.ndarray:
        """``(B, n_ped, n_veh)`` distance [m] from each pedestrian to each vehicle contour.

        Of the episodes ``rows`` only if given. Worked out as ``(B, n_veh, n_ped)`` (numpy
        broadcasts over the pedestrians' axis in longer runs) and returned as its view.
        """
        w = self.world
        chosen = slice(None) if rows is None else rows
        boxes = (side[chosen, :, None] for side in self.frames.boxes(w.veh_s))
        distance: np.ndarray = distance_to_rectangle(
            w.ped_x[chosen, None, :], w.ped_y[chosen, None, :], *boxes
        )
        return distance.transpose(0, 2, 1)

    def distances(self) -> np.ndarray:
        """Each present pedestrian's distance [m] to each vehicle now, ``(B, n_ped, n_veh)``.

        Infinite for the absent.
        """
        distance: np.ndarray = np.where(self.present[..., None], self.distance, np.inf)
        return distance

    def _nearest_distances(self, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The minima of :meth:`distances` per pedestrian and per vehicle [m].

        Each pedestrian's distance to the nearest vehicle, ``(B, n_ped)``, and each
        vehicle's to the nearest present pedestrian, ``(B, n_veh)``; of the episodes
        ``rows`` only if given. Worked out as ``(n_veh, n_ped, B)``: both reductions then
        run over whole rows of episodes.
        """
        pairs, present = self.distance, self.present
        if rows is not None:
            pairs, present = pairs[rows], present[rows]
        pairs = pairs.transpose(2, 1, 0).copy()  # in that order: np.where keeps it
        distance = np.where(present.T, pairs, np.inf)
        ped_nearest = np.minimum.reduce(distance, axis=0, initial=np.inf)
        veh_nearest = np.minimum.reduce(distance, axis=1, initial=np.inf)
        return ped_nearest.T, veh_nearest.T

    # -- actions -------------------------------------------------------------------------
    def set_actions(
        self, pedestrians: np.ndarray | None = None, vehicles: np.ndarray | None = None
    ) -> None:
        """Commands of the learned agents for the next step (finite, within their spaces).

        ``pedestrians``: ``(B, n_learned_ped, 2)`` desired velocities [m/s] in each one's
        own frame (along the road, across it away from its kerb); ``vehicles``:
        ``(B, n_learned_veh)`` commands u [m/s^2].
        """
        if pedestrians is not None:
            self.ped_command[:, self.learned_pedestrian] = pedestrians
        if vehicles is not None:
            self.veh_command[:, self.learned_vehicle] = vehicles

    # -- step ----------------------------------------------------------------------------
    def step(self) -> np.ndarray:
        """Advance every running episode by one step; returns ``(B,)`` collisions."""
        p, w = self.params, self.world
        running = self.running
        # what a layer that reads the crowd's observations sees: the env's, before this
        # step's spawns and perception (a learned agent acts on the same)
        ped_observed, observed = self._observations_for_layers()
        self._appear(running)
        self._perceive()
        self.watcher.observe((w.ped_x, w.ped_y, w.ped_vx, w.ped_vy), self.perceived, running)
        present = self.present
        traffic = self.frames.traffic(w.ped_x, w.veh_s, w.veh_v, self.distance)
        phase_before = self.pedestrians.phase.copy()
        lane_before = self.pedestrians.lane.copy()
        fx, fy, accepted, offered = self.pedestrians.force(
            w.ped_x,
            w.ped_y,
            w.ped_vx,
            w.ped_vy,
            w.ped_desired_speed,
            w.gap_threshold,
            self.from_far_side,
            present,
            traffic,
        )
        if ped_observed is not None:  # within the action space, as a learned one's
            by_layer = ~self.learned_pedestrian
            command = self.pedestrian_layer.crowd_command(ped_observed)[:, by_layer]
            limit = p.ped_max_speed
            self.ped_command[:, by_layer] = np.clip(command, -limit, limit)
        if self.commanded_pedestrian.any():
            fx, fy = self._commanded_force(fx, fy)
        u = self._commands(observed)
        u = self.vehicle_motion.limit(w, u)
        # collisions, before anything moves
        collided = (self.distance <= self._reach) & running[:, None, None]
        collided_rows = np.zeros(self.num_envs, dtype=bool)
        if collided.any():  # of present pedestrians, inside the inflated rectangle
            b, i, j = np.nonzero(collided)  # the few pairs near enough
            hit = present[b, i]
            if p.collision_only_while_crossing:  # the preset's rule: on the road, the crowd's
                phase, lane = phase_before[b, i], lane_before[b, i]
                hit &= (phase == CROSS) | ((phase == WAIT) & (lane > 0))
            x_min, x_max, y_min, y_max = (side[b, j] for side in self.frames.boxes(w.veh_s))
            px, py = w.ped_x[b, i], w.ped_y[b, i]
            hit &= inside_inflated(px, py, x_min, x_max, y_min, y_max, p.ped_radius)
            collided[b, i, j] = hit
            collided_rows[b[hit]] = True
        moving = running & ~collided_rows
        t_next = (w.k + 1) * p.dt
        live = moving[:, None] & present
        self._record_pedestrians(live, phase_before, lane_before, accepted, offered, t_next)
        self._advance(fx, fy, u, moving)
        w.k += moving
        w.t = np.where(moving, t_next, w.t)
        self.steps += running  # the one-on-one engine's count: the collision step too
        self._record_vehicles(moving, u, t_next)
        if collided_rows.any():
            self.ped_collided |= collided.any(axis=2)
            self.veh_collided |= collided.any(axis=1)
        self.collided |= collided_rows
        done = self.pedestrian_done().all(axis=1) & self.vehicle_done().all(axis=1)
        self.running = moving & (w.k < p.n_steps) & ~done
        return collided_rows

    def _appear(self, running: np.ndarray) -> None:
        """The pedestrians whose spawn time has come appear where their disc is clear.

        Clear: at least 2 R_p from every present pedestrian's centre; one that is not
        waits, absent, on its slot until it is (its ``appearance_time`` is when it
        appears). Only the pedestrians due are compared, each with its row's others.
        """
        w = self.world
        due = ~self.present & (self.spawn_time <= w.t[:, None] + 1e-9) & running[:, None]
        if not due.any():
            return
        flat = np.flatnonzero(due)  # row-major: row flat // n_ped, pedestrian flat % n_ped
        b = flat // self.n_ped
        dx = w.ped_x.take(b, axis=0) - w.ped_x.ravel()[flat, None]
        dy = w.ped_y.take(b, axis=0) - w.ped_y.ravel()[flat, None]
        close = dx * dx + dy * dy < (2.0 * self.params.ped_radius) ** 2
        close &= self.present.take(b, axis=0)
        appears = flat[~close.any(axis=1)]
        np.put(self.present, appears, True)
        np.put(self.appearance_time, appears, w.t[appears // self.n_ped])

    def _commanded_force(self, fx: np.ndarray, fy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The commanded pedestrians' k_des (v_cmd - v), their command in their own frame.

        Their phase is that of their position: approach on the pavement, cross on the
        road, finish past it for good; once finished they walk on at v0, their commands
        ignored (their episode has ended).
        """
        w, k_des = self.world, self.params.k_des
        side = np.where(self.from_far_side, -1.0, 1.0)
        commanded = self.commanded_pedestrian[None, :] & self.present
        phase = self.pedestrians.phase
        finished = phase == FINISH
        cmd_x = np.where(finished, 0.0, side * self.ped_command[..., 0])
        cmd_y = side * np.where(finished, w.ped_desired_speed, self.ped_command[..., 1])
        fx = np.where(commanded, k_des * (cmd_x - w.ped_vx), fx)
        fy = np.where(commanded, k_des * (cmd_y - w.ped_vy), fy)
        q = progress(w.ped_y, self.from_far_side, self.road.width)
        on_road = np.where(q < self.road.width + self.params.ped_radius, CROSS, FINISH)
        by_position = np.where(finished, FINISH, np.where(q < 0.0, APPROACH, on_road))
        self.pedestrians.phase = np.where(commanded, by_position, phase).astype(np.int8)
        lanes = np.clip(np.floor(q / self.road.lane_width), 0, self.road.lanes - 1)
        self.pedestrians.lane = np.where(commanded, lanes.astype(np.int64), self.pedestrians.lane)
        return fx, fy

    def _observations_for_layers(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The pedestrians' and the vehicles' crowd observations (None: no layer reads them)."""
        if not (self._layer_walks or self._reads_observations):
            return None, None
        from vpi_marl.crowd.observations import pedestrian_observations, vehicle_observations

        return (
            pedestrian_observations(self) if self._layer_walks else None,
            vehicle_observations(self) if self._reads_observations else None,
        )

    def _commands(self, observed: np.ndarray | None) -> np.ndarray:
        """Every vehicle's command before its actuator limits, ``(B, n_veh)``.

        ``observed`` are the vehicles' crowd observations for a layer that reads them
        (:meth:`_observations_for_layers`).
        """
        shape = (self.num_envs, self.n_veh)
        if self.n_veh == 0:
            return np.zeros(shape)
        active = np.repeat(self.running, self.n_veh)
        if self.following is not None and hasattr(self.following, "active"):
            self.following.active = active
        percept = self._vehicle_percept()
        u = np.zeros(shape)
        for group in self.vehicle_groups:
            if hasattr(group.layer, "active"):
                group.layer.active = active if group.rows is None else active & group.rows
            if observed is not None and hasattr(group.layer, "crowd_command"):
                command = group.layer.crowd_command(observed)  # vpi_marl.crowd.policy
            else:
                command = np.asarray(group.layer.command(percept), dtype=float).reshape(shape)
            u = command if group.columns is None else np.where(group.columns, command, u)
        if self.following is not None:
            following = np.asarray(self.following.command(percept), dtype=float).reshape(shape)
            has_leader = np.isfinite(percept.leader_gap).reshape(shape)
            u = np.where(has_leader, np.minimum(u, following), u)
        self.layer_command = u
        if self.learned_vehicle.any():  # once clear of the crosswalk: the controller's
            commanded = self.learned_vehicle[None, :] & ~self.vehicle_done()
            u = np.where(commanded, self.veh_command, u)
        return u

    def _advance(self, fx: np.ndarray, fy: np.ndarray, u: np.ndarray, moving: np.ndarray) -> None:
        """Both motion layers; absent pedestrians and rows that must not move kept.

        The layers set new arrays in the world (they write none in place), so the old
        ones are the states before.
        """
        w = self.world
        names = ("ped_x", "ped_y", "ped_vx", "ped_vy", "veh_s", "veh_v", "veh_u")
        before = {name: getattr(w, name) for name in names}
        self.pedestrian_motion.advance(w, fx, fy)
        self.vehicle_motion.advance(w, u)
        ped_moves = moving[:, None] & self.present
        for name, old in before.items():
            keep = ped_moves if name.startswith("ped") else moving[:, None]
            setattr(w, name, np.where(keep, getattr(w, name), old))

    def _record_pedestrians(
        self,
        live: np.ndarray,
        phase: np.ndarray,
        lane: np.ndarray,
        accepted: np.ndarray,
        offered: np.ndarray,
        t_next: np.ndarray,
    ) -> None:
        """Waits, accepted gaps and event times of this step's transitions."""
        waiting = live & (phase == WAIT)
        self.wait_steps += waiting
        self.line_wait_steps += waiting & (lane > 0)
        took = live & (accepted >= 0) & ~self.commanded_pedestrian  # they judge no gap
        b, n = np.nonzero(took)
        self.accepted_gap[b, n, accepted[b, n]] = offered[b, n]
        t = t_next[:, None]
        crossing = live & (self.pedestrians.phase == CROSS)  # from the next step on
        starts = crossing & np.isnan(self.crossing_start_time)
        self.crossing_start_time = np.where(starts, t, self.crossing_start_time)
        finished = live & (self.pedestrians.phase == FINISH) & np.isnan(self.finish_time)
        self.finish_time = np.where(finished, t, self.finish_time)

    def _record_vehicles(self, moving: np.ndarray, u: np.ndarray, t_next: np.ndarray) -> None:
        """Speeds, commands, distances and clearing times after this step."""
        w = self.world
        live = moving[:, None]
        self.veh_speed_sum += np.where(live, w.veh_v, 0.0)
        desired = w.veh_desired_speed
        self.veh_capped_speed_sum += np.where(live, capped_speed(w.veh_v, desired), 0.0)
        self.veh_over_speed_steps += live & over_speed(w.veh_v, desired)
        self.veh_min_speed = np.where(
            live, np.minimum(self.veh_min_speed, w.veh_v), self.veh_min_speed
        )
        self.veh_max_abs_accel = np.where(
            live, np.maximum(self.veh_max_abs_accel, np.abs(u)), self.veh_max_abs_accel
        )
        self.distance = self._distance_now()
        ped_nearest, veh_nearest = self._nearest_distances()
        self.ped_min_distance = np.where(
            live, np.minimum(self.ped_min_distance, ped_nearest), self.ped_min_distance
        )
        self.veh_min_distance = np.where(
            live, np.minimum(self.veh_min_distance, veh_nearest), self.veh_min_distance
        )
        cleared = live & self.vehicle_done() & np.isnan(self.veh_clear_time)
        self.veh_clear_time = np.where(cleared, t_next[:, None], self.veh_clear_time)
        self._record_conflicts(moving, t_next)

    def _record_conflicts(self, moving: np.ndarray, t: np.ndarray) -> None:
        """The conflict areas each pedestrian and vehicle occupy now, at time ``t`` (B,).

        The conflict area of pedestrian i and vehicle j is the vehicle's lane at the
        pedestrian's x: the pedestrian occupies it while its body overlaps the lane
        (``y`` within the lane widened by R_p), the vehicle while its body covers that x
        widened by R_p (the one-on-one engine's conflict area, with the crossing line
        at the pedestrian's x). An entry is the first step inside, an exit the first step
        outside after the last inside. Worked out as ``(n_veh, n_ped, B)`` (long runs over
        the episodes); only the pairs that enter or leave their area now are written.
        """
        if not self.n_veh:
            return
        w, p, frames = self.world, self.params, self.frames
        r = p.ped_radius
        live = np.ascontiguousarray((moving[:, None] & self.present).T)
        lane_low = (frames.lane * self.road.lane_width - r)[:, None, None]
        lane_high = lane_low + self.road.lane_width + 2.0 * r
        y = np.ascontiguousarray(w.ped_y.T)
        ped_in = live & (y > lane_low) & (y < lane_high)
        x = frames.direction[:, None, None] * np.ascontiguousarray(w.ped_x.T)
        s = w.veh_s.T[:, None, :]
        veh_in = live & (x > s - p.rear_overhang - r) & (x < s + p.front_overhang + r)
        for who, inside in (("ped", ped_in), ("veh", veh_in)):
            was_inside = self._in_conflict_area[who]
            entry, exit_ = self.conflict_times[f"{who}_entry"], self.conflict_times[f"{who}_exit"]
            j, i, b = np.unravel_index(np.flatnonzero(was_inside & live & ~inside), inside.shape)
            exit_[b, i, j] = t[b]
            j, i, b = np.unravel_index(np.flatnonzero(inside & ~was_inside), inside.shape)
            exit_[b, i, j] = np.nan  # back in: it has not left (yet)
            entry[b, i, j] = np.where(np.isnan(entry[b, i, j]), t[b], entry[b, i, j])
            was_inside &= ~live
            was_inside |= inside

    def post_encroachment_times(self, row: int) -> np.ndarray:
        """``(n_ped, n_veh)`` PET [s] of each pedestrian and vehicle in episode ``row``.

        The time from the first road user's exit from their conflict area to the second's
        entry (:meth:`_record_conflicts`; the one-on-one metric's
        :func:`vpi_marl.metrics.encounter`); 0 where they were in it at the same time;
        NaN where one of them never entered it.
        """
        times = {name: values[row] for name, values in self.conflict_times.items()}
        ped_first = times["ped_exit"] <= times["veh_entry"]
        veh_first = times["veh_exit"] <= times["ped_entry"]
        pet = np.where(
            ped_first,
            times["veh_entry"] - times["ped_exit"],
            np.where(veh_first, times["ped_entry"] - times["veh_exit"], 0.0),
        )
        entered = ~np.isnan(times["ped_entry"]) & ~np.isnan(times["veh_entry"])
        out: np.ndarray = np.where(entered, pet, np.nan)
        return out

    # -- status and metrics --------------------------------------------------------------
    def pedestrian_done(self) -> np.ndarray:
        """``(B, n_ped)``: finished crossing."""
        done: np.ndarray = np.equal(self.pedestrians.phase, FINISH)
        return done

    def vehicle_done(self) -> np.ndarray:
        """``(B, n_veh)``: the rear bumper has cleared the crosswalk."""
        done: np.ndarray = self.world.veh_s - self.params.rear_overhang > self.clear_x
        return done

    def metrics(self, row: int) -> dict[str, Any]:
        """Episode ``row``'s metrics: the episode's, then each agent's (see docs/crowds.md)."""
        if self.scenarios[row] is None:
            raise ValueError(f"row {row}: no episode has been started there (reset it first)")
        dt = self.params.dt
        steps, moves = int(self.steps[row]), int(self.world.k[row])
        w = self.world

        def number(value: Any) -> float | None:
            value = float(value)
            return None if math.isnan(value) or math.isinf(value) else value

        pet = self.post_encroachment_times(row)
        pedestrians = [
            {
                "waiting_time": int(self.wait_steps[row, i]) * dt,
                "post_encroachment_times": [number(value) for value in pet[i]],
                "lane_line_waiting_time": int(self.line_wait_steps[row, i]) * dt,
                "accepted_gaps": [number(g) for g in self.accepted_gap[row, i]],
                "crossing_start_time": number(self.crossing_start_time[row, i]),
                "finish_time": number(self.finish_time[row, i]),
                "min_distance": number(self.ped_min_distance[row, i]),
                "collided": bool(self.ped_collided[row, i]),
                "from_far_side": bool(self.from_far_side[row, i]),
                "layer": "learned" if self.learned_pedestrian[i] else self.pedestrian_spec.label,
                "spawn_time": float(self.spawn_time[row, i]),
                "appearance_time": number(self.appearance_time[row, i]),
                "desired_speed": float(w.ped_desired_speed[row, i]),
                "gap_threshold": float(w.gap_threshold[row, i]),
            }
            for i in range(self.n_ped)
        ]
        vehicles = [
            {
                "lane": int(self.frames.lane[j]),
                "layer": self.vehicle_specs[j].label,
                "desired_speed": float(w.veh_desired_speed[row, j]),
                "mean_speed": float(self.veh_speed_sum[row, j]) / steps if steps else None,
                "efficiency": efficiency(
                    float(self.veh_capped_speed_sum[row, j]),
                    float(w.veh_desired_speed[row, j]),
                    moves,
                ),
                "time_over_speed": int(self.veh_over_speed_steps[row, j]) * dt,
                "min_speed": number(self.veh_min_speed[row, j]),
                "max_abs_accel": float(self.veh_max_abs_accel[row, j]),
                "min_distance": number(self.veh_min_distance[row, j]),
                "clear_time": number(self.veh_clear_time[row, j]),
                "collided": bool(self.veh_collided[row, j]),
            }
            for j in range(self.n_veh)
        ]
        finished = [ped["finish_time"] is not None for ped in pedestrians]
        return {
            "collided": bool(self.collided[row]),
            "steps": steps,
            "duration": float(self.world.t[row]),
            "n_ped": self.n_ped,
            "n_veh": self.n_veh,
            "finished": sum(finished),
            "mean_waiting_time": float(np.mean(self.wait_steps[row])) * dt if self.n_ped else None,
            "min_distance": number(self.ped_min_distance[row].min(initial=np.inf)),
            "min_post_encroachment_time": number(np.nanmin(pet, initial=np.inf)),
            "pedestrians": pedestrians,
            "vehicles": vehicles,
            "vehicle_layer": self.vehicle_label,
            "pedestrian_layer": self.pedestrian_spec.label,
            "predictor_layer": self.predictor_spec.label,
            "car_following_layer": None
            if self.following_spec is None
            else self.following_spec.label,
        }
