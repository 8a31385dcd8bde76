"""The multi-state social force pedestrian in a crowd, lane by lane (paper Sec. III-B).

Each pedestrian runs the paper's state machine (approach -> wait -> cross -> finish) in
its own crossing frame: ``x`` along the road, ``q`` its progress across it from its
kerb (``q = y`` from the near kerb, ``road width - y`` from the far one). The paper's
terms are its own functions, on ``(B, n_ped)`` arrays: the destination force (eq. 4),
the vehicle repulsion (eq. 5, from the nearest vehicle) and the desired-speed raise
against the vehicle of the lane being crossed. Three things are the crowd's:

* gap acceptance per lane: at the kerb it judges the first lane; while crossing, at
  ``lane_decision_distance`` before each lane line it judges the next lane, and waits
  on the line (phase WAIT again) if it rejects it. A lane's gap is accepted when every
  vehicle in it offers a gap above tau_gap or has passed, and none is across the
  pedestrian's x (the paper's rule, :func:`~vpi_marl.layers.social_force.accepts_gap`,
  with the pedestrian's own x for the crossing line, and the vehicle's contour kept
  ``body_clearance`` from that x: in a crowd vehicles stop anywhere, also just short of
  a pedestrian's path);
* pedestrian-pedestrian repulsion, :func:`pedestrian_repulsion`;
* vehicle repulsion from the nearest vehicle (its contour nearest the pedestrian's
  centre), on the road (crossing, or waiting on a lane line), where the paper has it
  while crossing; and that vehicle's contour repelling as a wall does in the crowd
  model (``vehicle_contact_strength``), so that the crowd's push cannot walk anyone
  into a car.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from vpi_marl.crowd.scenario import Road
from vpi_marl.layers.social_force import (
    contour_offset,
    crossing_desired_speed,
    destination_force,
    inside_wait,
    repulsion_from_contour,
)
from vpi_marl.layers.time_gap import time_gap
from vpi_marl.ops import argmin_last
from vpi_marl.params import Params
from vpi_marl.phases import Phase
from vpi_marl.settings import Settings, setting

APPROACH, WAIT, CROSS, FINISH = (int(phase) for phase in Phase)


@dataclass(frozen=True)
class CrowdPedestrianSettings(Settings):
    """The crowd's terms (the paper's are the preset's)."""

    repulsion_strength: float = setting(
        2000.0,
        "N",
        "pedestrian-pedestrian repulsion A_ped (Helbing, Farkas and Vicsek, Nature 407, 2000)",
        ge=0.0,
    )
    repulsion_range: float = setting(
        0.2,
        "m",
        "its range B_ped: between the 0.08 m of Helbing et al. (2000) and the 0.3 m of "
        "Helbing and Molnar (1995), so that at dt = 0.1 s and a_p,max = 5 m/s^2 two crowds "
        "walking into each other keep their centres over 0.3 m apart (tests/test_crowd.py)",
        gt=0.0,
    )
    vehicle_contact_strength: float = setting(
        2000.0,
        "N",
        "a vehicle's contour repels as a pedestrian does, A exp((R_p - d) / B_ped) from "
        "its nearest point (Helbing et al.'s wall term), in every phase: a crowd's push "
        "must not walk anyone into a car",
        ge=0.0,
    )
    lane_decision_distance: float = setting(
        1.0,
        "m",
        "the next lane is judged this far before its line (the kerb's: wait_y - "
        "wait_tolerance, 1.0 m in the presets)",
        gt=0.0,
    )
    body_clearance: float = setting(
        0.47,
        "m",
        "a vehicle counts as passed, or clear of the pedestrian's path, once its contour is "
        "this far from the pedestrian's x (the paper: its centre; here R_p + l_e, so that "
        "no one steps into a car stopped beside its path)",
        ge=0.0,
    )
    destination_beyond: float = setting(
        6.0,
        "m",
        "the destination lies this far past the far road edge: past the far kerb's spawn "
        "rows (the paper's 3.6 m, y = 10 m on a 6.4 m road, would leave the pedestrians "
        "who have crossed standing on them)",
        gt=0.0,
    )


#: Pair terms are worked out this many pairs at a time (a batch in rows of about this
#: many ``(n_ped, n_ped)`` entries), so that each pass stays in the processor's cache.
PAIRS_PER_CHUNK = 32_768
#: Where an absent pedestrian is put for the pair terms [m]: too far to matter.
FAR_AWAY = 1e6


def pedestrian_repulsion(
    px: np.ndarray,
    py: np.ndarray,
    present: np.ndarray,
    diameter: float,
    strength: float,
    range_: float,
) -> tuple[np.ndarray, np.ndarray]:
    """f_i = sum_j A exp((2 R_p - d_ij) / B) n_ij over the other present pedestrians.

    The exponential social force between pedestrians (Helbing, Farkas and Vicsek 2000,
    eq. 2, without the contact terms), ``d_ij`` the distance between centres, ``n_ij``
    the unit vector from j to i, ``diameter`` = 2 R_p. ``(B, n)`` arrays in, ``(B, n)``
    force components [N] out; zero between coincident pedestrians and from absent ones
    (moved :data:`FAR_AWAY` for the sum, where the exponential is 0). The pairs are
    worked out in float32, :data:`PAIRS_PER_CHUNK` at a time: the B x n^2 terms are most
    of a crowd's step, and float32 halves their cost (within 1 N of float64 on forces of
    up to thousands of N; tests/test_crowd.py).
    """
    b, n = px.shape
    x_all = np.where(present, px, FAR_AWAY).astype(np.float32)
    y_all = py.astype(np.float32)
    fx, fy = np.empty((b, n), np.float32), np.empty((b, n), np.float32)
    rows = max(1, PAIRS_PER_CHUNK // (n * n))
    contact, scale = np.float32(diameter), np.float32(1.0 / range_)
    for start in range(0, b, rows):
        chunk = slice(start, start + rows)
        x, y = x_all[chunk], y_all[chunk]
        dx = x[:, :, None] - x[:, None, :]
        dy = y[:, :, None] - y[:, None, :]
        distance = dx * dx
        term = dy * dy
        distance += term
        np.sqrt(distance, out=distance)
        np.maximum(distance, np.float32(1e-6), out=distance)  # itself: dx = dy = 0
        np.subtract(contact, distance, out=term)
        term *= scale
        np.exp(term, out=term)
        term /= distance
        fx[chunk] = np.einsum("bij,bij->bi", term, dx)
        fy[chunk] = np.einsum("bij,bij->bi", term, dy)
    return strength * fx.astype(float), strength * fy.astype(float)


def progress(y: np.ndarray, from_far_side: np.ndarray, road_width: float) -> np.ndarray:
    """Each pedestrian's progress q [m] across the road from its kerb."""
    q: np.ndarray = np.where(from_far_side, road_width - y, y)
    return q


class LaneTraffic(NamedTuple):
    """The vehicles as each pedestrian sees them (lane frames).

    Pair values are ``(n_veh, n_ped, B)``, each vehicle's own ``(n_veh, 1, B)`` (the
    episodes on the last axis: numpy broadcasts them in runs over the episodes); the
    nearest vehicle's box is ``(B, n_ped)``.
    """

    x: np.ndarray  #: the pedestrian's x in each vehicle's lane frame [m], ``(n_veh, n_ped, B)``
    front: np.ndarray  #: each vehicle's front bumper, lane frame [m], ``(n_veh, 1, B)``
    rear: np.ndarray  #: its rear bumper [m]
    speed: np.ndarray  #: its speed [m/s]
    #: the world rectangle of each pedestrian's nearest vehicle, ``(B, n_ped)`` each
    nearest_box: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def take_vehicle(values: np.ndarray, vehicle: np.ndarray) -> np.ndarray:
    """``values[vehicle[i, b], i, b]``: each pedestrian's pick of :class:`LaneTraffic` values.

    ``values`` is ``(n_veh, n_ped, B)``, or ``(n_veh, 1, B)`` (then
    ``values[vehicle[i, b], 0, b]``); ``vehicle`` is ``(n_ped, B)``; by one flat index.
    """
    size = values[0].size
    entry = np.arange(size).reshape(values.shape[1:])
    picked: np.ndarray = values.reshape(-1)[vehicle * size + entry]
    return picked


def lane_gaps(traffic: LaneTraffic) -> np.ndarray:
    """t_gap of each vehicle at each pedestrian's x (eq. 1 with the crossing at x_p) [s]."""
    gaps: np.ndarray = time_gap(traffic.front - traffic.x, traffic.speed)
    return gaps


class CrowdSocialForce:
    """The state machine of the module for B episodes of ``n_ped`` pedestrians."""

    def __init__(
        self,
        params: Params,
        road: Road,
        veh_lane: np.ndarray,
        settings: CrowdPedestrianSettings,
        num_envs: int,
        n_ped: int,
    ) -> None:
        self.params, self.road, self.settings = params, road, settings
        self.softening = params.sigma_des**2 if params.sigma_des_squared else params.sigma_des
        self.buffer = params.ped_radius + params.contour_extension
        self.veh_lane = veh_lane  # (n_veh,) world lane of each vehicle
        self.phase = np.full((num_envs, n_ped), APPROACH, dtype=np.int8)
        #: the lane each pedestrian crosses or waits for, counted from its own kerb
        self.lane = np.zeros((num_envs, n_ped), dtype=np.int64)
        self.dest_q = np.full((num_envs, n_ped), params.wait_y)
        self.dest_x = np.zeros((num_envs, n_ped))
        self._finish_q = road.width + params.ped_radius
        self._goal_q = road.width + settings.destination_beyond

    def reset(self, rows: np.ndarray, start_x: np.ndarray) -> None:
        """Initializing, in ``rows``: head for the waiting area, straight across from x."""
        self.phase[rows] = APPROACH
        self.lane[rows] = 0
        self.dest_q[rows] = self.params.wait_y
        self.dest_x[rows] = start_x

    def leaves_road(self, q: np.ndarray) -> np.ndarray:
        """Cross -> finish on the road's far side, by the preset's ``finish_rule``.

        ``vehicle_lane`` (the paper's rule, for the last lane): the body has left the
        road, q >= road width + R_p; ``far_road_edge`` (the reference code): |q - road
        width| < finish_tolerance.
        """
        p = self.params
        if p.finish_rule == "vehicle_lane":
            leaves: np.ndarray = q >= self._finish_q
        else:
            leaves = np.abs(q - self.road.width) < p.finish_tolerance
        return leaves

    def world_lane(self, lane: np.ndarray, from_far_side: np.ndarray) -> np.ndarray:
        """The world lane index of each pedestrian's lane counted from its kerb."""
        last = self.road.lanes - 1
        world: np.ndarray = np.where(from_far_side, last - np.minimum(lane, last), lane)
        return world

    def in_lane(self, lane: np.ndarray, from_far_side: np.ndarray) -> np.ndarray:
        """``(n_veh, n_ped, B)``: which vehicles drive in each pedestrian's ``lane``.

        ``lane`` and ``from_far_side`` are ``(B, n_ped)``; the result is laid out as the
        traffic's x (:class:`LaneTraffic`).
        """
        world = np.ascontiguousarray(self.world_lane(lane, from_far_side).T)
        in_lane: np.ndarray = self.veh_lane[:, None, None] == world
        return in_lane

    def accepts(
        self,
        in_lane: np.ndarray,
        gap_threshold: np.ndarray,
        traffic: LaneTraffic,
        gaps: np.ndarray,
    ) -> np.ndarray:
        """Whether each pedestrian accepts the gap of its lane (``in_lane``; see the module).

        ``(n_ped, B)``, from ``(n_veh, n_ped, B)`` pairs and ``(B, n_ped)`` thresholds.
        """
        margin = self.settings.body_clearance
        passed = traffic.rear - margin > traffic.x
        clear = (traffic.rear - margin >= traffic.x) | (traffic.x >= traffic.front + margin)
        fine = ((gaps > np.ascontiguousarray(gap_threshold.T)) | passed) & clear
        accepted: np.ndarray = (fine | ~in_lane).all(axis=0)
        return accepted

    def force(
        self,
        x: np.ndarray,
        y: np.ndarray,
        vx: np.ndarray,
        vy: np.ndarray,
        desired_speed: np.ndarray,
        gap_threshold: np.ndarray,
        from_far_side: np.ndarray,
        present: np.ndarray,
        traffic: LaneTraffic,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(fx, fy, accepted, gap)``: this step's force [N], then the transitions.

        ``accepted`` is ``(B, n_ped)``: the lane (counted from the pedestrian's kerb)
        whose gap it accepted this step, -1 where none was; ``gap`` the smallest t_gap
        [s] an approaching vehicle of that lane offered (inf: none approached). Absent
        pedestrians get no force and keep their phase.
        """
        p, s = self.params, self.settings
        side = np.where(from_far_side, -1.0, 1.0)
        q = progress(y, from_far_side, self.road.width)
        vq = side * vy
        phase, lane = self.phase, self.lane
        crossing = phase == CROSS
        on_road = crossing | ((phase == WAIT) & (lane > 0))
        width = self.road.lane_width
        gaps = lane_gaps(traffic)
        # the raised desired speed against the nearest approaching vehicle of the lane
        speed = desired_speed
        in_lane = self.in_lane(lane, from_far_side)
        room = traffic.x - p.ped_radius - traffic.front
        approaching = in_lane & (room > 0.0)
        if crossing.any() and approaching.any():
            nearest = argmin_last(np.moveaxis(np.where(approaching, room, np.inf), 0, -1))
            front, vehicle_speed, ped_x = (
                take_vehicle(values, nearest).T
                for values in (traffic.front, traffic.speed, traffic.x)
            )
            front = np.where(approaching.any(axis=0).T, front, -np.inf)
            hurried = crossing_desired_speed(
                ped_x, q - lane * width, desired_speed, front, vehicle_speed, width, p.ped_radius
            )
            speed = np.where(crossing, hurried, desired_speed)
        fx, fq = destination_force(
            x, q, vx, vq, self.dest_x, self.dest_q, speed, self.softening, p.k_des
        )
        fy = side * fq
        if traffic.x.shape[0]:  # the nearest vehicle's eq. 5 on the road, its contact term
            offset = contour_offset(x, y, traffic.nearest_box)
            if on_road.any():
                rx, ry = repulsion_from_contour(
                    offset, p.repulsion_strength, p.repulsion_decay, self.buffer
                )
                fx = fx + np.where(on_road, rx, 0.0)
                fy = fy + np.where(on_road, ry, 0.0)
            if s.vehicle_contact_strength > 0.0:
                cx, cy = repulsion_from_contour(
                    offset, s.vehicle_contact_strength, 1.0 / s.repulsion_range, p.ped_radius
                )
                fx, fy = fx + cx, fy + cy
        if s.repulsion_strength > 0.0 and x.shape[-1] > 1:
            px_, py_ = pedestrian_repulsion(
                x, y, present, 2.0 * p.ped_radius, s.repulsion_strength, s.repulsion_range
            )
            fx, fy = fx + px_, fy + py_
        # transitions, judged on the same (pre-step) percept
        last = self.road.lanes - 1
        deciding = crossing & (lane < last) & (q > (lane + 1) * width - s.lane_decision_distance)
        judged = np.where(deciding, lane + 1, lane)
        judged_lane = self.in_lane(judged, from_far_side)
        accepts = self.accepts(judged_lane, gap_threshold, traffic, gaps).T
        to_wait = (phase == APPROACH) & inside_wait(q, p)
        to_cross = (phase == WAIT) & accepts
        onward = deciding & accepts
        halt = deciding & ~accepts
        to_finish = crossing & self.leaves_road(q) & ~deciding
        live = present
        accepted = np.where(live & (to_cross | onward), judged, -1)
        approaching_judged = judged_lane & (traffic.front < traffic.x)
        offered = np.minimum.reduce(np.where(approaching_judged, gaps, np.inf), 0, initial=np.inf).T
        new_phase = np.where(to_wait, WAIT, phase)
        new_phase = np.where(to_cross, CROSS, new_phase)
        new_phase = np.where(halt, WAIT, new_phase)
        new_phase = np.where(to_finish, FINISH, new_phase)
        self.phase = np.where(live, new_phase, phase).astype(np.int8, copy=False)
        self.lane = np.where(live & deciding, judged, lane)
        dest_q = np.where(to_cross | onward, self._goal_q, self.dest_q)
        self.dest_q = np.where(live & halt, judged * width, np.where(live, dest_q, self.dest_q))
        fx = np.where(present, fx, 0.0)
        fy = np.where(present, fy, 0.0)
        return fx, fy, accepted, offered
