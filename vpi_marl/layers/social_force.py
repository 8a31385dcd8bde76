"""Pedestrian interaction: the multi-state social force model (paper Sec. III-B).

Phases (:class:`vpi_marl.phases.Phase`): approach -> wait -> cross -> finish (the
paper's *initializing* happens in :meth:`SocialForcePedestrian.reset`). Each step the
force is computed for the current phase, then at most one transition is taken, judged
on the same (pre-step) percept; the new phase applies from the next step. This is the
reference code's order, and the golden episodes depend on it. The model knows the
vehicle only through its gap estimator's :class:`~vpi_marl.percepts.VehicleEstimate`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vpi_marl.batched.state import PedestrianPercepts, set_rows
from vpi_marl.geometry import closest_point
from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.ops import any_true, exp, norm, select, sqrt
from vpi_marl.params import Params
from vpi_marl.percepts import PedestrianPercept
from vpi_marl.phases import Phase
from vpi_marl.world import CROSSING_X

APPROACH, WAIT, CROSS, FINISH = Phase.APPROACH, Phase.WAIT, Phase.CROSS, Phase.FINISH
# The codes as plain ints, to compare and select with: an array compares with an enum
# member slowly, and selects it more slowly still, as an int64.
_APPROACH, _WAIT, _CROSS, _FINISH = int(APPROACH), int(WAIT), int(CROSS), int(FINISH)
#: The phases a transition leads to, as the members one episode holds.
NEXT_PHASES = (WAIT, CROSS, FINISH)


def destination_force(
    px: Any,
    py: Any,
    vx: Any,
    vy: Any,
    dest_x: Any,
    dest_y: Any,
    desired_speed: Any,
    softening: float,
    k_des: float,
) -> tuple[Any, Any]:
    """f_des = k_des (v_d - v_p) with v_d = v0 (s_des - s_p) / sqrt(|s_des - s_p|^2 + c).

    Paper eq. 4 with the sign that drives the pedestrian toward its goal (the paper
    prints k_des (v_p - v_d)). ``softening`` is c: sigma_des^2 in the paper, sigma_des
    in the reference code.
    """
    dx = dest_x - px
    dy = dest_y - py
    scale = desired_speed / sqrt(dx * dx + dy * dy + softening)
    return k_des * (scale * dx - vx), k_des * (scale * dy - vy)


def vehicle_repulsion(
    px: Any,
    py: Any,
    box: tuple[Any, Any, Any, Any],
    strength: float,
    decay: float,
    buffer: float,
) -> tuple[Any, Any]:
    """f_veh = A exp(-b d) n (paper eq. 5), d = |s_p - s_inf| - R_p - l_e.

    s_inf is the closest point of the vehicle rectangle ``box``; n points from it to the
    pedestrian. ``buffer`` is R_p + l_e. Zero when the centre is on or inside the contour
    (the direction is undefined there; that is a collision anyway).
    """
    return repulsion_from_contour(contour_offset(px, py, box), strength, decay, buffer)


def contour_offset(px: Any, py: Any, box: tuple[Any, Any, Any, Any]) -> tuple[Any, Any, Any]:
    """``(ex, ey, |e|)``: e = s_p - s_inf, from the closest point of ``box`` to the centre."""
    cx, cy = closest_point(px, py, *box)
    ex, ey = px - cx, py - cy
    return ex, ey, norm(ex, ey)


def repulsion_from_contour(
    offset: tuple[Any, Any, Any], strength: float, decay: float, buffer: float
) -> tuple[Any, Any]:
    """:func:`vehicle_repulsion` from the pedestrian's :func:`contour_offset`."""
    ex, ey, dist = offset
    inside = dist == 0.0
    magnitude = select(
        inside, 0.0, strength * exp(-decay * (dist - buffer)) / select(inside, 1.0, dist)
    )
    return magnitude * ex, magnitude * ey


def crossing_desired_speed(
    ped_x: Any,
    ped_y: Any,
    desired_speed: Any,
    vehicle_front: Any,
    vehicle_speed: Any,
    lane_width: float,
    radius: float,
) -> Any:
    """The desired speed while crossing, raised to beat the vehicle (Sec. III-B, Crossing).

    TTC = (x_p - R_p - front) / v_veh, TTF = d_rem / v0 with d_rem = W_lane + R_p - y_p;
    if v_veh > 0 and 0 < TTC < TTF the desired speed becomes d_rem / TTC, else it stays v0.
    """
    moving = vehicle_speed > 0.0
    ttc = (ped_x - radius - vehicle_front) / select(moving, vehicle_speed, 1.0)
    remaining = lane_width + radius - ped_y
    hurry = moving & (ttc > 0.0) & (ttc < remaining / desired_speed)
    return select(hurry, remaining / select(hurry, ttc, 1.0), desired_speed)


def inside_wait(ped_y: Any, params: Params) -> Any:
    """InsideWait(): the waiting area is reached, y > wait_y - wait_tolerance.

    The code tests |y - wait_y| < wait_tolerance; coming from the sidewalk the two agree,
    and the one-sided test cannot be stepped over with a long dt.
    """
    return ped_y > params.wait_y - params.wait_tolerance


def leaves_lane(ped_y: Any, params: Params) -> Any:
    """Not InsideLane() any more (``finish_rule``).

    ``vehicle_lane`` (the paper): the pedestrian's body has left the vehicle's lane,
    y >= W_lane + R_p. ``far_road_edge`` (the reference code): |y - road width| <
    finish_tolerance.
    """
    if params.finish_rule == "vehicle_lane":
        return ped_y >= params.lane_width + params.ped_radius
    return abs(ped_y - params.road_width) < params.finish_tolerance


def accepts_gap(percept: PedestrianPercept | PedestrianPercepts) -> Any:
    """Wait -> cross: the gap is accepted (or the vehicle has passed) and it is not across x_p."""
    vehicle = percept.vehicle
    rear, front, x = vehicle.rear, vehicle.front, percept.x
    passed = rear > CROSSING_X
    clear = (rear >= x) | (x >= front)
    return ((vehicle.gap > percept.gap_threshold) | passed) & clear


class SocialForcePedestrian:
    """The multi-state social force pedestrian: f_total = f_des + f_veh (eq. 3)."""

    def __init__(self, params: Params) -> None:
        self.params = params
        self.softening = params.sigma_des**2 if params.sigma_des_squared else params.sigma_des
        self.buffer = params.ped_radius + params.contour_extension
        self.phase = APPROACH
        self.dest_y = params.wait_y

    def reset(self, percept: PedestrianPercept) -> None:
        """Initializing: head for the waiting area (v0 and tau_gap are in the percept)."""
        self.phase = APPROACH
        self.dest_y = self.params.wait_y

    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        """This step's force for the current phase, then the phase transition."""
        fx, fy, self.phase, self.dest_y = self.step(self.phase, self.dest_y, percept)
        return fx, fy

    def step(
        self,
        phase: Any,
        dest_y: Any,
        percept: PedestrianPercept | PedestrianPercepts,
        next_phases: tuple[Any, Any, Any] = NEXT_PHASES,
    ) -> tuple[Any, Any, Any, Any]:
        """``(fx, fy, next phase, next destination y)`` for phases and percepts.

        Floats for one episode, arrays for many: the force of the current phase (eq. 3,
        with eq. 5's repulsion while crossing), then at most one transition, judged on
        the same percept, to one of ``next_phases`` (wait, cross, finish: the members, or
        the codes for arrays of codes).
        """
        p = self.params
        px, py = percept.x, percept.y
        vehicle = percept.vehicle
        crossing = phase == _CROSS
        anyone_crossing = any_true(crossing)  # else the crossing terms are not worked out
        speed = percept.desired_speed
        rx = ry = 0.0
        if anyone_crossing:
            hurried = crossing_desired_speed(
                px, py, speed, vehicle.front, vehicle.speed, p.lane_width, p.ped_radius
            )
            speed = select(crossing, hurried, speed)
            rx, ry = vehicle_repulsion(
                px, py, vehicle.box(), p.repulsion_strength, p.repulsion_decay, self.buffer
            )
            rx, ry = select(crossing, rx, 0.0), select(crossing, ry, 0.0)
        fx, fy = destination_force(
            px, py, percept.vx, percept.vy, CROSSING_X, dest_y, speed, self.softening, p.k_des
        )
        fx = fx + rx
        fy = fy + ry
        to_wait = (phase == _APPROACH) & inside_wait(py, p)
        to_cross = (phase == _WAIT) & accepts_gap(percept)
        to_finish = crossing & leaves_lane(py, p)
        wait, cross, finish = next_phases
        phase = select(to_wait, wait, select(to_cross, cross, select(to_finish, finish, phase)))
        return fx, fy, phase, select(to_cross, p.destination_y, dest_y)

    def batched(self, num_envs: int, n_ped: int = 1) -> BatchedSocialForcePedestrian:
        """The batched form (:class:`vpi_marl.batched.protocols.BatchedPedestrianModel`)."""
        return BatchedSocialForcePedestrian(self, num_envs, n_ped)


class BatchedSocialForcePedestrian:
    """:class:`SocialForcePedestrian` for B episodes: phases and destinations as arrays."""

    def __init__(self, layer: SocialForcePedestrian, num_envs: int, n_ped: int) -> None:
        self.layer = layer
        self.phase = np.full((num_envs, n_ped), APPROACH, dtype=np.int8)
        self.dest_y = np.full((num_envs, n_ped), layer.params.wait_y)
        #: ``(B,)``: the rows whose episodes run (set by the engine); the others keep
        #: their phase and destination as their episodes ended.
        self.active = np.ones(num_envs, dtype=bool)

    def reset(self, rows: np.ndarray, percept: PedestrianPercepts) -> None:
        """Initializing, in ``rows``."""
        set_rows(self.phase, rows, APPROACH)
        set_rows(self.dest_y, rows, self.layer.params.wait_y)

    def force(self, percept: PedestrianPercepts) -> tuple[np.ndarray, np.ndarray]:
        """Every episode's force, then its transition (:meth:`SocialForcePedestrian.step`)."""
        fx, fy, phase, dest_y = self.layer.step(
            self.phase, self.dest_y, percept, (_WAIT, _CROSS, _FINISH)
        )
        running = self.active[:, None]
        self.phase = np.where(running, phase, self.phase)
        self.dest_y = np.where(running, dest_y, self.dest_y)
        return fx, fy


@hookimpl
def register_pedestrian_models(register: Register) -> None:
    """Register ``social_force``."""
    register("social_force", SocialForcePedestrian)
