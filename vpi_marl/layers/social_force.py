"""Pedestrian interaction: the multi-state social force model (paper Sec. III-B).

Phases (:class:`vpi_marl.phases.Phase`): approach -> wait -> cross -> finish (the
paper's *initializing* happens in :meth:`SocialForcePedestrian.reset`). Each step the
force is computed for the current phase, then at most one transition is taken, judged
on the same (pre-step) percept; the new phase applies from the next step. This is the
reference code's order, and the golden episodes depend on it. The model knows the
vehicle only through its gap estimator's :class:`~vpi_marl.percepts.VehicleEstimate`.
"""

from __future__ import annotations

import math

from vpi_marl.geometry import closest_point
from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.params import Params
from vpi_marl.percepts import PedestrianPercept
from vpi_marl.phases import Phase
from vpi_marl.world import CROSSING_X

APPROACH, WAIT, CROSS, FINISH = Phase.APPROACH, Phase.WAIT, Phase.CROSS, Phase.FINISH


def destination_force(
    px: float,
    py: float,
    vx: float,
    vy: float,
    dest_x: float,
    dest_y: float,
    desired_speed: float,
    softening: float,
    k_des: float,
) -> tuple[float, float]:
    """f_des = k_des (v_d - v_p) with v_d = v0 (s_des - s_p) / sqrt(|s_des - s_p|^2 + c).

    Paper eq. 4 with the sign that drives the pedestrian toward its goal (the paper
    prints k_des (v_p - v_d)). ``softening`` is c: sigma_des^2 in the paper, sigma_des
    in the reference code.
    """
    dx = dest_x - px
    dy = dest_y - py
    scale = desired_speed / math.sqrt(dx * dx + dy * dy + softening)
    return k_des * (scale * dx - vx), k_des * (scale * dy - vy)


def vehicle_repulsion(
    px: float,
    py: float,
    box: tuple[float, float, float, float],
    strength: float,
    decay: float,
    buffer: float,
) -> tuple[float, float]:
    """f_veh = A exp(-b d) n (paper eq. 5), d = |s_p - s_inf| - R_p - l_e.

    s_inf is the closest point of the vehicle rectangle ``box``; n points from it to the
    pedestrian. ``buffer`` is R_p + l_e. Zero when the centre is on or inside the contour
    (the direction is undefined there; that is a collision anyway).
    """
    cx, cy = closest_point(px, py, *box)
    ex, ey = px - cx, py - cy
    dist = math.hypot(ex, ey)
    if dist == 0.0:
        return 0.0, 0.0
    magnitude = strength * math.exp(-decay * (dist - buffer)) / dist
    return magnitude * ex, magnitude * ey


def crossing_desired_speed(
    ped_x: float,
    ped_y: float,
    desired_speed: float,
    vehicle_front: float,
    vehicle_speed: float,
    lane_width: float,
    radius: float,
) -> float:
    """The desired speed while crossing, raised to beat the vehicle (Sec. III-B, Crossing).

    TTC = (x_p - R_p - front) / v_veh, TTF = d_rem / v0 with d_rem = W_lane + R_p - y_p;
    if 0 < TTC < TTF the desired speed becomes d_rem / TTC, else it stays v0.
    """
    if vehicle_speed <= 0.0:
        return desired_speed
    ttc = (ped_x - radius - vehicle_front) / vehicle_speed
    remaining = lane_width + radius - ped_y
    if 0.0 < ttc < remaining / desired_speed:
        return remaining / ttc
    return desired_speed


def inside_wait(ped_y: float, params: Params) -> bool:
    """InsideWait(): the waiting area is reached, y > wait_y - wait_tolerance.

    The code tests |y - wait_y| < wait_tolerance; coming from the sidewalk the two agree,
    and the one-sided test cannot be stepped over with a long dt.
    """
    return ped_y > params.wait_y - params.wait_tolerance


def leaves_lane(ped_y: float, params: Params) -> bool:
    """Not InsideLane() any more (``finish_rule``).

    ``vehicle_lane`` (the paper): the pedestrian's body has left the vehicle's lane,
    y >= W_lane + R_p. ``far_road_edge`` (the reference code): |y - road width| <
    finish_tolerance.
    """
    if params.finish_rule == "vehicle_lane":
        return ped_y >= params.lane_width + params.ped_radius
    return abs(ped_y - params.road_width) < params.finish_tolerance


def accepts_gap(percept: PedestrianPercept) -> bool:
    """Wait -> cross: the gap is accepted (or the vehicle has passed) and it is not across x_p."""
    vehicle = percept.vehicle
    rear, front = vehicle.rear, vehicle.front
    passed = rear > CROSSING_X
    return (vehicle.gap > percept.gap_threshold or passed) and not (rear < percept.x < front)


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
        p = self.params
        phase = self.phase
        px, py = percept.x, percept.y
        speed = percept.desired_speed
        vehicle = percept.vehicle
        if phase is CROSS:
            speed = crossing_desired_speed(
                px, py, speed, vehicle.front, vehicle.speed, p.lane_width, p.ped_radius
            )
        fx, fy = destination_force(
            px,
            py,
            percept.vx,
            percept.vy,
            CROSSING_X,
            self.dest_y,
            speed,
            self.softening,
            p.k_des,
        )
        if phase is CROSS:
            rx, ry = vehicle_repulsion(
                px, py, vehicle.box(), p.repulsion_strength, p.repulsion_decay, self.buffer
            )
            fx += rx
            fy += ry
        if phase is APPROACH:
            if inside_wait(py, p):
                self.phase = WAIT
        elif phase is WAIT:
            if accepts_gap(percept):
                self.phase = CROSS
                self.dest_y = p.destination_y
        elif phase is CROSS and leaves_lane(py, p):
            self.phase = FINISH
        return fx, fy


@hookimpl
def register_pedestrian_models(register: Register) -> None:
    """Register ``social_force``."""
    register("social_force", SocialForcePedestrian)
