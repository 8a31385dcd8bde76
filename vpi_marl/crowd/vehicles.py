"""The vehicles of a crowd: lane frames, whom each one watches, and whom it follows.

Each vehicle's interaction layer is a built-in vehicle controller's batched form, run
on ``B x n_veh`` rows, one per vehicle: it sees the crowd through the paper's one-on-one
percept, in its own lane's frame (x along its direction of travel, y from its lane's
right-hand edge, so the lane is ``0 <= y <= W_lane`` whichever way it drives), with one
pedestrian in it, :class:`WatchedPedestrian`: the one whose prediction first obstructs
its lane nearest ahead of its front bumper (the obstruction test of OAC and MPC,
:class:`~vpi_marl.obstruction.ObstructionTest`, on every perceived pedestrian), or, when
none does, the nearest perceived pedestrian ahead. A pedestrian hidden behind an
occluder is not perceived until the vehicle's first step with a clear line of sight
(:func:`~vpi_marl.geometry.sight_blocked`); one behind the front bumper is not watched.
The percept also carries the gap to the vehicle ahead in the same lane, for the
car-following layer (:mod:`vpi_marl.layers.idm`).

The prediction is the predictor's (``predictor=``, :func:`crowd_filters`): with
``constant_velocity`` the observed state extrapolated; with a filter bank (``kalman``'s
crowd form, :meth:`~vpi_marl.layers.kalman.KalmanPredictor.filters`) one filter per
vehicle and pedestrian, ``(B, n_veh, n_ped)``, in the vehicle's lane frame, started at
the pedestrian's state of the vehicle's first step that perceives it and stepped with
its state at every further step of the episode (:meth:`Watcher.observe`), its mean
extrapolated. The watched pedestrian's ``x`` ... and :meth:`WatchedPedestrian.current`
stay what the vehicle observes now, as the one-on-one track's
(:class:`~vpi_marl.track.ObservedTrack`), so one pedestrian and one vehicle on one lane
are the single engine's episode with either predictor.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vpi_marl import registry
from vpi_marl.batched.adapter import overridden_since
from vpi_marl.crowd.pedestrians import LaneTraffic
from vpi_marl.crowd.scenario import Road
from vpi_marl.layers.constant_velocity import (
    BatchedConstantVelocityPredictor,
    ConstantVelocityPredictor,
    extrapolate,
    steps_ahead,
    times_ahead,
)
from vpi_marl.obstruction import ObstructionTest
from vpi_marl.ops import argmin_last, take_rows
from vpi_marl.params import Params
from vpi_marl.protocols import ActionDriven, implements
from vpi_marl.specs import LayerSpec


def lane_frame(
    direction: np.ndarray, edge: np.ndarray, x: Any, y: Any, vx: Any, vy: Any
) -> tuple[Any, Any, Any, Any]:
    """World states ``(x, y, vx, vy)`` in the frame of a lane (``direction``, ``edge``)."""
    return direction * x, direction * (y - edge), direction * vx, direction * vy


class LaneFrames:
    """The lane frame of each vehicle slot, ``(n_veh,)`` arrays.

    ``occupied_lanes`` are the distinct lanes the vehicles drive in, ``lane_index``
    (``(n_veh,)``) each vehicle's index among them.
    """

    def __init__(self, params: Params, road: Road, veh_lane: np.ndarray) -> None:
        self.params, self.road = params, road
        self.lane = veh_lane
        self.direction, self.edge = self._orientation(veh_lane)
        self.occupied_lanes, self.lane_index = np.unique(veh_lane, return_inverse=True)
        self._lane_direction, self._lane_edge = self._orientation(self.occupied_lanes)
        width = road.lane_width
        self.centre_y = (veh_lane + 0.5) * width
        half = 0.5 * params.vehicle_width
        self.y_min, self.y_max = self.centre_y - half, self.centre_y + half

    def boxes(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Each vehicle's world rectangle from its lane-frame ``s`` (``(B, n_veh)``)."""
        p = self.params
        rear = self.direction * (s - p.rear_overhang)
        front = self.direction * (s + p.front_overhang)
        y_min = np.broadcast_to(self.y_min, s.shape)
        y_max = np.broadcast_to(self.y_max, s.shape)
        return np.minimum(rear, front), np.maximum(rear, front), y_min, y_max

    def to_lane(
        self, x: np.ndarray, y: np.ndarray, vx: np.ndarray, vy: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Pedestrian states ``(B, n_ped)`` in each vehicle's frame, ``(B, n_veh, n_ped)``.

        The identity on the near lane of a one-way road (+x, edge at y = 0), to the bit.
        """
        ped = (values[:, None, :] for values in (x, y, vx, vy))
        return lane_frame(self.direction[:, None], self.edge[:, None], *ped)

    def in_lanes(
        self, x: np.ndarray, y: np.ndarray, vx: np.ndarray, vy: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """States ``(n_ped, B)`` in each of the ``occupied_lanes``, ``(lanes, n_ped, B)``.

        :meth:`to_lane` once per lane, with the episodes on the last axis.
        """
        lane_axes = (slice(None), None, None)
        return lane_frame(self._lane_direction[lane_axes], self._lane_edge[lane_axes], x, y, vx, vy)

    def _orientation(self, lane: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The direction of travel of lanes ``lane`` and their right-hand edges' y [m]."""
        direction = np.asarray(self.road.directions, dtype=float)[lane]
        width = self.road.lane_width
        return direction, np.where(direction > 0.0, lane * width, (lane + 1) * width)

    def traffic(
        self, x: np.ndarray, s: np.ndarray, v: np.ndarray, distance: np.ndarray
    ) -> LaneTraffic:
        """What the pedestrians at world ``x`` (``(B, n_ped)``) see of the vehicles.

        ``distance`` is ``(B, n_ped, n_veh)``: each pedestrian's distance to each vehicle
        contour [m], which picks its nearest vehicle.
        """
        p = self.params
        x_min, x_max, y_min, y_max = self.boxes(s)
        if distance.shape[-1]:
            nearest = argmin_last(distance)
            box = (
                take_rows(x_min, nearest),
                take_rows(x_max, nearest),
                y_min[0][nearest],
                y_max[0][nearest],
            )
        else:  # no vehicle: a box no one is near
            far, zero = np.full(x.shape, np.inf), np.zeros(x.shape)
            box = (far, far, zero, zero)
        s_by_vehicle = np.ascontiguousarray(s.T)[:, None, :]
        return LaneTraffic(
            self.direction[:, None, None] * np.ascontiguousarray(x.T),
            s_by_vehicle + p.front_overhang,
            s_by_vehicle - p.rear_overhang,
            np.ascontiguousarray(v.T)[:, None, :],
            box,
        )

    def leaders(self, s: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(gap, speed)`` of the vehicle ahead of each in its lane (inf, 0: none).

        The gap is bumper to bumper [m]: the leader's rear less the follower's front.
        Worked out as ``(n_veh, B)``, each vehicle in turn the candidate leader of all
        (the first of equally near ones leads).
        """
        p = self.params
        same_lane = (self.lane[:, None] == self.lane[None, :])[:, :, None]
        s_by_vehicle = np.ascontiguousarray(s.T)
        v_by_vehicle = np.ascontiguousarray(v.T)
        leader = np.full(s_by_vehicle.shape, np.inf)
        speed = np.zeros(s_by_vehicle.shape)
        for j, (leader_s, leader_v) in enumerate(zip(s_by_vehicle, v_by_vehicle, strict=True)):
            nearer = same_lane[:, j] & (leader_s > s_by_vehicle) & (leader_s < leader)
            np.copyto(leader, leader_s, where=nearer)
            np.copyto(speed, leader_v, where=nearer)
        gap = leader.T - p.rear_overhang - (s + p.front_overhang)
        return gap, speed.T


def crowd_filters(spec: LayerSpec, params: Params, shape: tuple[int, ...]) -> Any:
    """The crowd form of predictor ``spec`` for ``shape`` pairs; None for constant velocity.

    A predictor runs in crowds through a ``filters(shape)`` method returning a bank of
    independent filters (``set_dt``, ``start(rows, z)``, ``step(rows, z)``, ``mean``: the
    :class:`~vpi_marl.layers.kalman.KalmanBank` protocol) whose mean, extrapolated at
    constant velocity, is its prediction.

    Raises:
        ValueError: for a predictor that takes RL actions, or one without a crowd form
            (naming it and the predictors that have one).
    """
    layer = spec.build(params)
    if type(layer) is ConstantVelocityPredictor:
        return None
    if implements(layer, ActionDriven):
        raise ValueError(
            f"predictor = {spec.label!r} takes RL actions, which no agent of a crowd gives "
            f"(a prediction per vehicle and pedestrian); expected one of {crowd_predictors()}"
        )
    make = getattr(layer, "filters", None)
    stale = overridden_since("predictor", layer, "filters")
    if not callable(make) or stale:
        why = (
            f"overrides {', '.join(stale)} but inherits its crowd form"
            if stale
            else "has no crowd form"
        )
        raise ValueError(
            f"predictor = {spec.label!r} {why} (a filters(shape) method: one filter per "
            f"vehicle and pedestrian, see the plugin guide); expected one of "
            f"{crowd_predictors()}"
        )
    filters = make(shape)
    filters.set_dt(params.dt)
    return filters


def crowd_predictors() -> list[str]:
    """The registered predictors that run in crowds (see :func:`crowd_filters`)."""
    return [
        name
        for name, entry in sorted(registry.layers()["predictor"].items())
        if entry.factory is ConstantVelocityPredictor
        or (
            callable(getattr(entry.factory, "filters", None))
            and not overridden_since("predictor", entry.factory, "filters")
        )
    ]


class WatchedPedestrian:
    """The pedestrian each vehicle row watches, as a one-pedestrian batched track.

    It offers what the built-in controllers read of a
    :class:`~vpi_marl.batched.track.BatchedTrack`: ``x``, ``y``, ``vx``, ``vy``
    (``(R, 1)``, the observed state, NaN where the row watches nobody), ``waiting``
    (``(R,)``: watching nobody), ``all_seen``, :meth:`current` and :meth:`predicted`;
    ``predictor`` is the constant-velocity predictor's batched form or the filters.
    """

    def __init__(self, params: Params, rows: int, filters: Any = None) -> None:
        self.predictor = BatchedConstantVelocityPredictor(rows) if filters is None else filters
        self.horizon = params.prediction_steps
        self.dt = params.dt
        nan = np.full((rows, 1), np.nan)
        self.x = self.y = self.vx = self.vy = nan
        #: ``(R, 1, 4)``: the filter's estimate of the watched pedestrian (None: none kept)
        self.estimate = None if filters is None else np.full((rows, 1, 4), np.nan)
        self.waiting = np.ones(rows, dtype=bool)
        self.all_seen = False

    def current(self) -> np.ndarray:
        """The watched states, ``(R, 1, 4)``."""
        return np.stack((self.x, self.y, self.vx, self.vy), axis=-1)

    def predicted(self) -> np.ndarray:
        """Their prediction, ``(R, 1, horizon, 4)``.

        The current state, or the filter's estimate, extrapolated at constant velocity.
        """
        now = self.current() if self.estimate is None else self.estimate
        predicted: np.ndarray = extrapolate(now, steps_ahead(self.horizon, self.dt))
        return predicted


class Watcher:
    """Chooses each vehicle's watched pedestrian (see the module)."""

    def __init__(self, params: Params, frames: LaneFrames, rows: int, filters: Any = None) -> None:
        self.frames = frames
        self.obstruction = ObstructionTest(params)
        self.times = times_ahead(params.prediction_steps, params.dt)
        self.steps = steps_ahead(params.prediction_steps, params.dt)
        self.front_overhang = params.front_overhang
        self.filters = filters
        #: ``(B, n_veh, n_ped)``: the pairs whose filter has started (with filters only)
        self.tracked = None if filters is None else np.zeros(filters.mean.shape[:-1], dtype=bool)
        self.view = WatchedPedestrian(params, rows, filters)

    def forget(self, rows: np.ndarray) -> None:
        """New episodes in ``rows``: their filters start again at their first observation."""
        if self.tracked is not None:
            self.tracked[rows] = False

    def observe(
        self,
        ped: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        perceived: np.ndarray,
        running: np.ndarray,
    ) -> None:
        """This step's observation of every perceived pedestrian, in the filters.

        A pair perceived for the first time starts its filter at the state now, the
        others take a step with it; the pairs of episodes not ``running`` (``(B,)``) are
        left as they are. Once per step, before the vehicles' commands; nothing to do
        without filters.
        """
        if self.filters is None or self.tracked is None:
            return
        observed = perceived & running[:, None, None]
        if not observed.any():
            return
        z = np.stack(self.frames.to_lane(*ped), axis=-1)
        tracked = self.tracked
        new, old = observed & ~tracked, observed & tracked
        if new.any():
            self.filters.start(new, z[new])
            tracked |= new
        if old.any():
            self.filters.step(old, z[old])

    def update(
        self,
        s: np.ndarray,
        ped: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        perceived: np.ndarray,
    ) -> WatchedPedestrian:
        """Each vehicle's watched pedestrian, now.

        ``ped`` are the pedestrians' ``(B, n_ped)`` world states, ``perceived`` which of
        them each vehicle perceives (``(B, n_veh, n_ped)``), ``s`` is ``(B, n_veh)``.
        With filters only the pairs with an estimate count as perceived. Worked out as
        ``(n_veh, n_ped, B)`` (long runs over the episodes), the lane-frame states once
        per lane (:meth:`LaneFrames.in_lanes`).
        """
        frames, filters = self.frames, self.filters
        lane_states = frames.in_lanes(*(np.ascontiguousarray(values.T) for values in ped))
        x = lane_states[0][frames.lane_index]
        front = (s + self.front_overhang).T[:, None, :]
        if self.tracked is not None:
            perceived = perceived & self.tracked
        ahead = perceived.transpose(1, 2, 0) & (front < x)
        # the nearest ahead by x (1e6 + x), unless the obstruction test finds a target
        if filters is None:
            score = np.where(ahead, self._scores_in_lanes(lane_states)[frames.lane_index], np.inf)
        else:
            score = np.where(ahead, self._filtered_scores(lane_states, ahead, filters.mean), np.inf)
        watched = score.argmin(axis=1).T  # (B, n_veh)
        watching = ahead.any(axis=1).T.reshape(-1)
        n_ped, num_envs = x.shape[1:]
        episode = np.arange(num_envs)[:, None]
        watched_index = ((frames.lane_index * n_ped + watched) * num_envs + episode).reshape(-1)
        view = self.view
        for name, values in zip(("x", "y", "vx", "vy"), lane_states, strict=True):
            chosen = values.reshape(-1)[watched_index][:, None]
            setattr(view, name, np.where(watching[:, None], chosen, np.nan))
        if filters is not None:
            estimate = take_rows(filters.mean.reshape(-1, n_ped, 4), watched.reshape(-1))[:, None]
            view.estimate = np.where(watching[:, None, None], estimate, np.nan)
        view.waiting = ~watching
        view.all_seen = bool(watching.all())
        return view

    def _scores_in_lanes(self, lane_states: tuple[np.ndarray, ...]) -> np.ndarray:
        """Each pedestrian's score in each lane, ``(lanes, n_ped, B)``, constant velocity.

        The target of the obstruction test where the prediction obstructs the lane (on
        those whose prediction reaches it), else 1e6 + x.
        """
        x, y, vx, vy = lane_states
        score: np.ndarray = x + 1e6
        tested = np.flatnonzero(self.obstruction.within_reach(y, vx, vy, self.times))
        if tested.size:
            tx, ty, tvx, tvy = (values.reshape(-1)[tested] for values in lane_states)
            hit, _, first = self.obstruction.first_ahead(tx, ty, tvx, tvy, self.times)
            flat = score.reshape(-1)
            flat[tested] = np.where(hit & np.isfinite(first), first, flat[tested])
        return score

    def _filtered_scores(
        self, lane_states: tuple[np.ndarray, ...], ahead: np.ndarray, mean: np.ndarray
    ) -> np.ndarray:
        """:meth:`_scores_in_lanes` of each vehicle's filters, ``(n_veh, n_ped, B)``.

        On those ahead (``ahead``) whose prediction, from the filter's ``mean``
        (``(B, n_veh, n_ped, 4)``), reaches the lane.
        """
        lane_index = self.frames.lane_index
        x, y, vx = (values[lane_index] for values in lane_states[:3])
        estimate = mean.transpose(1, 2, 0, 3)
        reach = self.obstruction.within_reach(
            estimate[..., 1], estimate[..., 2], estimate[..., 3], self.times, now=(y, vx)
        )
        score: np.ndarray = x + 1e6
        j, i, b = np.unravel_index(np.flatnonzero(ahead & reach), ahead.shape)
        if b.size:
            current = np.stack([values[lane_index[j], i, b] for values in lane_states], axis=-1)
            predicted = extrapolate(mean[b, j, i], self.steps)
            hit, _, first = self.obstruction.first_in(current, predicted)
            score[j, i, b] = np.where(hit & np.isfinite(first), first, score[j, i, b])
        return score
