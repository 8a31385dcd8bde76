"""Equation-by-equation unit tests against hand-computed values.

Every expected number is written out from the paper's formula (or the reference-code
fact in reference-notes.md) with plain arithmetic; the code under test is never used
to produce an expected value.

Default (``paper``) geometry used throughout: dt = 0.1 s, W_lane = 3.2 m, road width
6.4 m, vehicle centre line y = 1.6, vehicle width 2.0 (so y in [0.6, 2.6]), the
reference point s is 1.0 m ahead of the rear bumper and 3.5 m behind the front bumper.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from vpi_marl.geometry import closest_point, distance_to_rectangle, inside_inflated
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.layers.controllers import (
    ObstacleAvoidanceControl,
    PIVelocityLaw,
    VelocityKeepingControl,
    oac_deceleration,
)
from vpi_marl.layers.learned import LearnedPedestrian, LearnedVehicle, PhaseOfPosition
from vpi_marl.layers.pedestrian_motion import PointMassPedestrian, limit_force
from vpi_marl.layers.social_force import (
    APPROACH,
    CROSS,
    FINISH,
    WAIT,
    SocialForcePedestrian,
    crossing_desired_speed,
    destination_force,
    vehicle_repulsion,
)
from vpi_marl.layers.time_gap import TimeGapEstimator, time_gap
from vpi_marl.layers.vehicle_motion import LongitudinalVehicle
from vpi_marl.obstruction import ObstructionTest
from vpi_marl.params import PRESETS, Params, make_params
from vpi_marl.world import World

REL = 1e-12
ABS = 1e-12

# Table I / reference-notes constants, written out once for the hand computations.
K_DES = 300.0
A_VEH = 200.0
B_VEH = 2.6
R_P = 0.27
L_E = 0.2
M_P = 80.0
DT = 0.1


def close(value):
    """Tight comparison for hand-computed values (scalars or sequences)."""
    return pytest.approx(value, rel=REL, abs=ABS)


def make_world(params: Params | None = None, **attrs: float) -> World:
    world = World(params if params is not None else make_params())
    for name, value in attrs.items():
        setattr(world, name, value)
    return world


class FakeFeed:
    """A minimal PredictionFeed: fixed current state and prediction."""

    def __init__(self, current: list[float], predicted: list[list[float]]) -> None:
        self._current = np.array(current, dtype=float)
        self._predicted = np.array(predicted, dtype=float).reshape(-1, 4)

    def current(self) -> np.ndarray:
        return self._current

    def predicted(self) -> np.ndarray:
        return self._predicted


# ---------------------------------------------------------------------------------------
# World geometry (reference-notes: front bumper = s + 3.5, rear bumper = s - 1.0)
# ---------------------------------------------------------------------------------------


def test_world_vehicle_contour():
    world = make_world(veh_s=-25.0)
    assert world.vehicle_front == close(-25.0 + 3.5)
    assert world.vehicle_rear == close(-25.0 - 1.0)
    assert world.vehicle_box() == close((-26.0, -21.5, 1.6 - 1.0, 1.6 + 1.0))


def test_initial_position_convention():
    # d_front,0 = 21.5 m <=> s0 = -(21.5 + 3.5) = -25
    params = make_params()
    assert params.front_overhang == close(3.5)
    assert params.road_width == close(6.4)
    assert params.lane_centre_y == close(1.6)
    assert params.n_steps == 100


# ---------------------------------------------------------------------------------------
# Eq. 1: t_gap = d_front / v_veh
# ---------------------------------------------------------------------------------------


def test_time_gap_normal():
    # front bumper at x = -20 m, 5 m/s: 20 / 5 = 4 s
    assert time_gap(-20.0, 5.0) == close(4.0)


def test_time_gap_estimator_uses_front_bumper():
    # s = -25 -> front = -21.5; d_front = 21.5 m at 10 m/s -> 2.15 s
    world = make_world(veh_s=-25.0, veh_v=10.0)
    assert TimeGapEstimator(world.params).estimate(world) == close(21.5 / 10.0)


def test_time_gap_negative_after_passing():
    # front bumper 3 m past the crossing line at 2 m/s: -3 / 2 = -1.5 s
    assert time_gap(3.0, 2.0) == close(-1.5)
    world = make_world(veh_s=1.0, veh_v=4.0)  # front = 4.5
    assert TimeGapEstimator(world.params).estimate(world) == close(-4.5 / 4.0)


@pytest.mark.parametrize("speed", [0.0, 1e-12])
def test_time_gap_infinite_when_stopped(speed):
    assert time_gap(-20.0, speed) == math.inf
    world = make_world(veh_s=-25.0, veh_v=speed)
    assert TimeGapEstimator(world.params).estimate(world) == math.inf


# ---------------------------------------------------------------------------------------
# Eq. 4: f_des = k_des (v_d - v_p), v_d = v0 (s_des - s_p) / sqrt(|s_des - s_p|^2 + c)
# ---------------------------------------------------------------------------------------


def test_destination_force_c_equal_sigma_squared():
    # s_des - s_p = (1, 2), c = 2^2 = 4 -> sqrt(1 + 4 + 4) = 3; v0 = 1.5
    # v_d = 1.5 * (1, 2) / 3 = (0.5, 1.0); v_p = (0.2, 0.3)
    fx, fy = destination_force(-1.0, -2.5, 0.2, 0.3, 0.0, -0.5, 1.5, 4.0, K_DES)
    assert (fx, fy) == close((300.0 * (0.5 - 0.2), 300.0 * (1.0 - 0.3)))


def test_destination_force_c_equal_sigma():
    # same geometry, c = sigma_des = 2 -> sqrt(1 + 4 + 2) = sqrt(7)
    fx, fy = destination_force(-1.0, -2.5, 0.2, 0.3, 0.0, -0.5, 1.5, 2.0, K_DES)
    root = math.sqrt(7.0)
    assert (fx, fy) == close((300.0 * (1.5 / root - 0.2), 300.0 * (3.0 / root - 0.3)))


def test_destination_force_points_toward_goal():
    # the sign that drives the pedestrian to its goal: k_des (v_d - v_p), at rest
    fx, fy = destination_force(0.0, 0.0, 0.0, 0.0, 0.0, 5.0, 1.0, 1.0, K_DES)
    assert fx == close(0.0)
    assert fy == close(300.0 * 1.0 * 5.0 / math.sqrt(26.0))
    assert fy > 0.0


def test_destination_force_zero_at_destination_when_at_rest():
    assert destination_force(0.0, -0.5, 0.0, 0.0, 0.0, -0.5, 1.4, 1.0, K_DES) == close((0.0, 0.0))


@pytest.mark.parametrize(
    ("squared", "c"),
    [(True, 2.0**2), (False, 2.0)],
    ids=["c=sigma^2", "c=sigma"],
)
def test_social_force_softening_sigma_des_2(squared, c):
    # approaching: destination = waiting point (0, -0.5); pedestrian at (-1, -2.5)
    params = make_params(sigma_des=2.0, sigma_des_squared=squared)
    world = make_world(
        params, ped_x=-1.0, ped_y=-2.5, ped_vx=0.2, ped_vy=0.3, ped_desired_speed=1.5
    )
    model = SocialForcePedestrian(params)
    model.reset(world)
    root = math.sqrt(1.0**2 + 2.0**2 + c)
    expected = (300.0 * (1.5 * 1.0 / root - 0.2), 300.0 * (1.5 * 2.0 / root - 0.3))
    assert model.force(world, math.inf) == close(expected)
    assert model.state == APPROACH


def test_reference_preset_uses_unsquared_sigma():
    # reference code: sigma_des un-squared under the root -> c = 2 when sigma_des = 2
    params = make_params("reference", sigma_des=2.0)
    world = make_world(params, ped_x=-1.0, ped_y=-2.5, ped_desired_speed=1.5)
    model = SocialForcePedestrian(params)
    model.reset(world)
    root = math.sqrt(7.0)
    assert model.force(world, 0.0) == close((300.0 * 1.5 / root, 300.0 * 3.0 / root))


# ---------------------------------------------------------------------------------------
# Eq. 5: f_veh = A exp(-b d) n, d = |s_p - s_inf| - R_p - l_e
# ---------------------------------------------------------------------------------------

BOX = (-1.0, 3.5, 0.6, 2.6)  # the vehicle at s = 0


def test_repulsion_side():
    # pedestrian below the rectangle: s_inf = (1, 0.6), |s_p - s_inf| = 0.5, n = (0, -1)
    d = 0.5 - R_P - L_E
    fx, fy = vehicle_repulsion(1.0, 0.1, BOX, A_VEH, B_VEH, R_P + L_E)
    assert (fx, fy) == close((0.0, -200.0 * math.exp(-2.6 * d)))


def test_repulsion_front_side():
    # in front of the vehicle: s_inf = (3.5, 1.6), distance 2.0, n = (1, 0)
    d = 2.0 - 0.47
    fx, fy = vehicle_repulsion(5.5, 1.6, BOX, A_VEH, B_VEH, 0.47)
    assert (fx, fy) == close((200.0 * math.exp(-2.6 * d), 0.0))


def test_repulsion_corner():
    # beyond the front-near corner (3.5, 0.6): offset (3, -4), distance 5, n = (0.6, -0.8)
    d = 5.0 - R_P - L_E
    magnitude = 200.0 * math.exp(-2.6 * d)
    fx, fy = vehicle_repulsion(6.5, -3.4, BOX, A_VEH, B_VEH, R_P + L_E)
    assert (fx, fy) == close((0.6 * magnitude, -0.8 * magnitude))


@pytest.mark.parametrize("point", [(1.0, 1.6), (-1.0, 0.6), (3.5, 2.0)])
def test_repulsion_zero_inside_or_on_contour(point):
    assert vehicle_repulsion(*point, BOX, A_VEH, B_VEH, 0.47) == (0.0, 0.0)


# ---------------------------------------------------------------------------------------
# Crossing: desired-speed adjustment from TTC and TTF
# ---------------------------------------------------------------------------------------


def test_crossing_speed_triggers():
    # TTC = (0 - 0.27 - (-5.27)) / 10 = 0.5 s; d_rem = 3.2 + 0.27 - 1.0 = 2.47 m
    # TTF = 2.47 / 1.4 = 1.764 s > TTC -> v0' = 2.47 / 0.5 = 4.94 m/s
    speed = crossing_desired_speed(0.0, 1.0, 1.4, -5.27, 10.0, 3.2, R_P)
    assert speed == close(2.47 / 0.5)


def test_crossing_speed_does_not_trigger_when_ttc_exceeds_ttf():
    # TTC = 5.0 / 2 = 2.5 s > TTF = 1.764 s -> v0 unchanged
    assert crossing_desired_speed(0.0, 1.0, 1.4, -5.27, 2.0, 3.2, R_P) == 1.4


def test_crossing_speed_does_not_trigger_when_vehicle_past():
    # TTC = (0 - 0.27 - 1.0) / 10 < 0 -> v0 unchanged
    assert crossing_desired_speed(0.0, 1.0, 1.4, 1.0, 10.0, 3.2, R_P) == 1.4


def test_crossing_speed_does_not_trigger_when_vehicle_stopped():
    assert crossing_desired_speed(0.0, 1.0, 1.4, -5.27, 0.0, 3.2, R_P) == 1.4


# ---------------------------------------------------------------------------------------
# Eq. 2 discretised: force clip to m a_max, speed limit v_max, semi-implicit update
# ---------------------------------------------------------------------------------------


def _pedestrian_step(fx, fy, vx, vy, x=0.0, y=-2.0):
    params = make_params()
    world = make_world(params, ped_x=x, ped_y=y, ped_vx=vx, ped_vy=vy)
    PointMassPedestrian(params).advance(world, fx, fy)
    return world


def test_pedestrian_integration_unclipped():
    # |F| = |(40, 80)| < 80 * 5 = 400; v' = v + F dt / m; s' = s + v dt + F dt^2 / (2 m)
    world = _pedestrian_step(40.0, 80.0, 0.0, 1.4)
    assert (world.ped_vx, world.ped_vy) == close((40.0 * 0.1 / 80.0, 1.4 + 80.0 * 0.1 / 80.0))
    assert (world.ped_x, world.ped_y) == close(
        (0.0 + 0.0 * 0.1 + 40.0 * 0.01 / 160.0, -2.0 + 1.4 * 0.1 + 80.0 * 0.01 / 160.0)
    )


def test_pedestrian_force_clipped_to_m_amax():
    # |F| = |(3000, 4000)| = 5000 > 400 -> F = (240, 320); from rest
    world = _pedestrian_step(3000.0, 4000.0, 0.0, 0.0, x=1.0, y=-2.0)
    assert (world.ped_vx, world.ped_vy) == close((240.0 * 0.1 / 80.0, 320.0 * 0.1 / 80.0))
    assert (world.ped_x, world.ped_y) == close(
        (1.0 + 240.0 * 0.01 / 160.0, -2.0 + 320.0 * 0.01 / 160.0)
    )
    assert limit_force(3000.0, 4000.0, 0.0, 0.0, M_P, 5.0, 2.5, DT) == close((240.0, 320.0))


def test_pedestrian_speed_limit_1d():
    # v = (0, 2.3), F = (0, 400): 2.3 + 0.5 = 2.8 > 2.5 -> F = (2.5 - 2.3) * 80 / 0.1 = 160
    world = _pedestrian_step(0.0, 400.0, 0.0, 2.3)
    f = (2.5 - 2.3) * 80.0 / 0.1
    assert world.ped_vy == close(2.5)
    assert world.ped_vx == close(0.0)
    assert world.ped_y == close(-2.0 + 2.3 * 0.1 + f * 0.01 / 160.0)


def test_pedestrian_speed_limit_2d():
    # v = (1.5, 2.0) (|v| = 2.5), F = (240, 320) (|F| = 400, not clipped):
    # v' = (1.8, 2.4), |v'| = 3 -> scaled to (1.5, 2.0) -> effective F = (0, 0)
    world = _pedestrian_step(240.0, 320.0, 1.5, 2.0, x=0.0, y=0.0)
    assert (world.ped_vx, world.ped_vy) == close((1.5, 2.0))
    assert (world.ped_x, world.ped_y) == close((1.5 * 0.1, 2.0 * 0.1))


# ---------------------------------------------------------------------------------------
# Eq. 9: v(k+1) = (1 - alpha dt / M) v + dt u, s(k+1) = s + dt v, actuator limits
# ---------------------------------------------------------------------------------------

DECAY = 1.0 - 100.0 * 0.1 / 2000.0  # 0.995


def _vehicle(**attrs):
    params = make_params()
    return LongitudinalVehicle(params), make_world(params, **attrs)


def test_vehicle_dynamics_step():
    vehicle, world = _vehicle(veh_s=-25.0, veh_v=10.0)
    vehicle.advance(world, 1.0)
    assert world.veh_s == close(-25.0 + 0.1 * 10.0)  # uses v(k), not v(k+1)
    assert world.veh_v == close(DECAY * 10.0 + 0.1 * 1.0)
    assert world.veh_u == 1.0


def test_vehicle_dynamics_two_steps():
    vehicle, world = _vehicle(veh_s=0.0, veh_v=5.0)
    vehicle.advance(world, -2.0)
    vehicle.advance(world, 0.0)
    v1 = DECAY * 5.0 + 0.1 * -2.0
    assert world.veh_s == close(0.0 + 0.1 * 5.0 + 0.1 * v1)
    assert world.veh_v == close(DECAY * v1)


def test_vehicle_limit_passes_feasible_command():
    vehicle, world = _vehicle(veh_v=10.0, veh_u=0.3)
    assert vehicle.limit(world, 0.5) == close(0.5)


def test_vehicle_rate_limit_up():
    # u_prev = 0, du_max dt = 5 * 0.1 = 0.5 -> 3.0 becomes 0.5
    vehicle, world = _vehicle(veh_v=10.0, veh_u=0.0)
    assert vehicle.limit(world, 3.0) == close(0.5)


def test_vehicle_rate_limit_down_relative_to_previous():
    # u_prev = 0.2 -> lowest allowed 0.2 - 0.5 = -0.3
    vehicle, world = _vehicle(veh_v=10.0, veh_u=0.2)
    assert vehicle.limit(world, -7.0) == close(0.2 - 0.5)


def test_vehicle_rate_limit_follows_applied_command():
    vehicle, world = _vehicle(veh_v=10.0, veh_u=0.0)
    u = vehicle.limit(world, 7.0)
    vehicle.advance(world, u)
    assert vehicle.limit(world, 7.0) == close(0.5 + 0.5)


def test_vehicle_command_upper_bound():
    # u_prev = 6.8 -> rate window up to 7.3, then u_max = 7.0
    vehicle, world = _vehicle(veh_v=5.0, veh_u=6.8)
    assert vehicle.limit(world, 10.0) == close(7.0)


def test_vehicle_command_lower_bound():
    vehicle, world = _vehicle(veh_v=10.0, veh_u=-6.8)
    assert vehicle.limit(world, -10.0) == close(-7.0)


def test_vehicle_speed_clipped_at_v_max():
    # v = 22.5, u = 1.5: 0.995 * 22.5 + 0.15 = 22.5375 > 22.5
    # -> u = (22.5 - 0.995 * 22.5) / 0.1 = 1.125
    vehicle, world = _vehicle(veh_v=22.5, veh_u=1.5)
    u = vehicle.limit(world, 1.5)
    assert u == close((22.5 - DECAY * 22.5) / 0.1)
    vehicle.advance(world, u)
    assert world.veh_v == close(22.5)


def test_vehicle_speed_clipped_at_v_min():
    # v = 0.2, u = -3: 0.199 - 0.3 < 0 -> u = (0 - 0.995 * 0.2) / 0.1 = -1.99
    vehicle, world = _vehicle(veh_v=0.2, veh_u=-3.0)
    u = vehicle.limit(world, -3.0)
    assert u == close((0.0 - DECAY * 0.2) / 0.1)
    vehicle.advance(world, u)
    assert world.veh_v == close(0.0)


def test_vehicle_stopped_stays_stopped():
    # v = 0, u_prev = 0, request -7: rate -> -0.5, then speed clip -> 0
    vehicle, world = _vehicle(veh_v=0.0, veh_u=0.0)
    assert vehicle.limit(world, -7.0) == close(0.0)


# ---------------------------------------------------------------------------------------
# Eq. 10: PI law, I accumulating (v_ref - v) dt
# ---------------------------------------------------------------------------------------


def test_pi_law_sums_the_errors_as_printed_in_eq_10():
    law = PIVelocityLaw(make_params("paper"))
    world = make_world(make_params(), veh_desired_speed=10.0, veh_v=8.0)
    # I(k) = sum of (v_0,veh - v), the current step included: I = 2, then 3
    assert law(world) == close(1.0 * 2.0 + 0.1 * 2.0)
    world.veh_v = 9.0
    assert law(world) == close(1.0 * 1.0 + 0.1 * (2.0 + 1.0))


def test_pi_law_accumulates_integral_with_dt_in_the_reference_preset():
    params = make_params("reference")
    law = PIVelocityLaw(params)
    world = make_world(params, veh_desired_speed=10.0, veh_v=8.0)
    # step 1: e = 2, I = 0.2, u = 1.0 * 2 + 0.1 * 0.2
    assert law(world) == close(1.0 * 2.0 + 0.1 * (2.0 * 0.1))
    world.veh_v = 9.0
    # step 2: e = 1, I = 0.2 + 0.1 = 0.3, u = 1 + 0.03
    assert law(world) == close(1.0 * 1.0 + 0.1 * (2.0 * 0.1 + 1.0 * 0.1))
    world.veh_v = 11.0
    # step 3: e = -1, I = 0.2
    assert law(world) == close(1.0 * -1.0 + 0.1 * (0.2 + 0.1 - 0.1))
    law.reset()
    world.veh_v = 10.0
    assert law(world) == close(0.0)


def test_vkc_is_the_pi_law():
    params = make_params()
    controller = VelocityKeepingControl(params)
    world = make_world(params, veh_desired_speed=6.0, veh_v=4.0, veh_s=-10.0, ped_y=1.0)
    feed = FakeFeed([0.0, 1.0, 0.0, 1.4], [[0.0, 1.0, 0.0, 1.4]])
    controller.reset(world)
    # paper preset: I = 2, then 4 (eq. 10's sum of errors)
    assert controller.command(world, feed) == close(2.0 + 0.1 * 2.0)
    assert controller.command(world, feed) == close(2.0 + 0.1 * 4.0)
    controller.reset(world)
    assert controller.command(world, feed) == close(2.0 + 0.1 * 2.0)


# ---------------------------------------------------------------------------------------
# Eq. 11: OAC u = -v^2 / (2 d_dec), d_dec = target - front - d_safe; u_min if d_dec < 0
# ---------------------------------------------------------------------------------------


def test_oac_deceleration_formula():
    assert oac_deceleration(10.0, 20.0, -7.0) == close(-(10.0**2) / (2.0 * 20.0))
    assert oac_deceleration(4.0, 0.5, -7.0) == close(-16.0 / 1.0)


def test_oac_deceleration_negative_distance_gives_u_min():
    assert oac_deceleration(10.0, -0.01, -7.0) == -7.0
    assert oac_deceleration(0.0, -1.0, -7.0) == -7.0


def test_oac_deceleration_zero_distance_while_moving_gives_u_min():
    # -v^2 / (2 * 0) -> -inf, i.e. the strongest braking u_min
    assert oac_deceleration(5.0, 0.0, -7.0) == -7.0


# Prediction rows [x, y, vx, vy]; with R_p = 0.27 the first obstructing one is row 1
# (y + R_p = -0.2 + 0.27 > 0), whose target is 0.5 - 0.27 = 0.23.
PREDICTION = [
    [0.0, -0.4, 0.0, 1.0],
    [0.5, -0.2, 0.0, 1.0],
    [1.0, 0.5, 0.0, 1.0],
]


def _oac(params=None, **attrs):
    params = params if params is not None else make_params()
    base = {"veh_s": -25.0, "veh_v": 10.0, "veh_desired_speed": 10.0, "ped_y": -0.5}
    base.update(attrs)
    controller = ObstacleAvoidanceControl(params)
    world = make_world(params, **base)
    controller.reset(world)
    return controller, world


def test_oac_uses_first_obstructing_predicted_point():
    controller, world = _oac()
    feed = FakeFeed([0.0, -0.5, 0.0, 1.0], PREDICTION)
    # front = -21.5; d_dec = 0.23 - (-21.5) - 3.0 = 18.73
    d_dec = (0.5 - 0.27) + 21.5 - 3.0
    assert controller.command(world, feed) == close(-(10.0**2) / (2.0 * d_dec))


def test_oac_u_min_when_too_close():
    # front = -5 + 3.5 = -1.5; d_dec = 0.23 + 1.5 - 3.0 = -1.27 < 0
    controller, world = _oac(veh_s=-5.0)
    feed = FakeFeed([0.0, -0.5, 0.0, 1.0], PREDICTION)
    assert controller.command(world, feed) == -7.0


def test_oac_falls_back_to_pi_without_obstruction():
    controller, world = _oac(veh_desired_speed=12.0)
    feed = FakeFeed([0.0, -2.0, 0.0, 1.0], [[0.0, -1.0, 0.0, 1.0], [0.0, -0.3, 0.0, 1.0]])
    assert controller.command(world, feed) == close(2.0 + 0.1 * 2.0)  # paper: I = 2


def test_oac_ignores_prediction_once_front_reaches_pedestrian_x():
    # front = -3.5 + 3.5 = 0 = x_p: the prediction is not used, PI law instead
    controller, world = _oac(veh_s=-3.5, veh_desired_speed=12.0)
    feed = FakeFeed([0.0, -0.5, 0.0, 1.0], PREDICTION)
    assert controller.command(world, feed) == close(2.0 + 0.1 * 2.0)


def test_oac_paper_ignores_current_state():
    # the current state is in the lane but the paper configuration tests predictions only
    controller, world = _oac(ped_y=0.1)
    feed = FakeFeed([0.0, 0.1, 0.02, 1.2], PREDICTION)
    d_dec = (0.5 - 0.27) + 21.5 - 3.0
    assert controller.command(world, feed) == close(-100.0 / (2.0 * d_dec))


def test_oac_reference_uses_current_state_and_vx_radius():
    # reference: current [0, 0.1, vx = 0.02] obstructs (0.1 + 0.02 > 0), target = -0.02
    controller, world = _oac(make_params("reference"), ped_y=0.1)
    feed = FakeFeed([0.0, 0.1, 0.02, 1.2], PREDICTION)
    d_dec = (0.0 - 0.02) + 21.5 - 3.0
    assert controller.command(world, feed) == close(-100.0 / (2.0 * d_dec))


def test_oac_reference_vx_radius_on_predictions():
    # reference radius = v_x = 0 for these rows: row 1 (y = -0.2) no longer obstructs,
    # row 2 (y = 0.5) does, with target 1.0 - 0.0
    controller, world = _oac(make_params("reference"))
    feed = FakeFeed([0.0, -0.5, 0.0, 1.0], PREDICTION)
    d_dec = 1.0 + 21.5 - 3.0
    assert controller.command(world, feed) == close(-100.0 / (2.0 * d_dec))


# ---------------------------------------------------------------------------------------
# Lane-obstruction test
# ---------------------------------------------------------------------------------------

POINTS = np.array(
    [
        [1.0, -0.3, 0.0, 1.0],  # -0.3 + 0.27 < 0: outside with R_p
        [2.0, -0.2, 0.3, 1.0],  # -0.2 + 0.27 > 0: inside with R_p; -0.2 + 0.3 > 0 with v_x
        [3.0, 3.4, 0.0, 1.0],  # 3.4 - 0.27 < 3.2: inside with R_p; 3.4 - 0 > 3.2 with v_x
        [4.0, 3.5, 0.0, 1.0],  # 3.5 - 0.27 > 3.2: outside
        [5.0, -0.2, 0.1, 1.0],  # R_p: inside; v_x: -0.2 + 0.1 < 0 outside
    ]
)


def test_obstruction_with_pedestrian_radius():
    test = ObstructionTest(make_params())
    assert test.mask(POINTS).tolist() == [False, True, True, False, True]
    assert test.targets(POINTS) == close(
        [1.0 - 0.27, 2.0 - 0.27, 3.0 - 0.27, 4.0 - 0.27, 5.0 - 0.27]
    )
    assert test.first(FakeFeed(POINTS[0], POINTS)) == (2, close(2.0 - 0.27))


def test_obstruction_with_velocity_x_radius():
    test = ObstructionTest(make_params(obstruction_radius="velocity_x"))
    assert test.mask(POINTS).tolist() == [False, True, False, False, False]
    assert test.targets(POINTS) == close([1.0, 2.0 - 0.3, 3.0, 4.0, 5.0 - 0.1])
    assert test.first(FakeFeed(POINTS[0], POINTS)) == (2, close(2.0 - 0.3))


def test_obstruction_boundaries_are_strict():
    # dyadic numbers, exact arithmetic: W = 3.25, r = v_x = 0.25
    # y + r = 0 (touching the near edge) and y - r = W (touching the far edge) do not
    # obstruct; 0.125 m further inside does
    test = ObstructionTest(make_params(lane_width=3.25, obstruction_radius="velocity_x"))
    points = np.array(
        [
            [0.0, -0.25, 0.25, 1.0],  # y + r = 0
            [0.0, -0.125, 0.25, 1.0],  # y + r = 0.125 > 0
            [0.0, 3.5, 0.25, 1.0],  # y - r = 3.25 = W
            [0.0, 3.375, 0.25, 1.0],  # y - r = 3.125 < W
        ]
    )
    assert test.mask(points).tolist() == [False, True, False, True]
    with_current = ObstructionTest(
        make_params(
            lane_width=3.25, obstruction_radius="velocity_x", obstruction_includes_current=True
        )
    )
    assert with_current.first(FakeFeed(points[0], points[[0, 2]])) is None
    assert with_current.first(FakeFeed(points[2], points[[0, 2]])) is None
    assert with_current.first(FakeFeed(points[1], points[[0, 2]])) == (0, close(0.0 - 0.25))


def test_obstruction_none():
    test = ObstructionTest(make_params())
    assert test.first(FakeFeed(POINTS[0], POINTS[[0, 3]])) is None


def test_obstruction_includes_current():
    current = np.array([-0.5, 1.0, 0.4, 1.0])  # in the lane
    paper = ObstructionTest(make_params())
    with_current = ObstructionTest(make_params(obstruction_includes_current=True))
    ref = ObstructionTest(make_params("reference"))
    assert paper.first(FakeFeed(current, POINTS)) == (2, close(2.0 - 0.27))
    assert with_current.first(FakeFeed(current, POINTS)) == (0, close(-0.5 - 0.27))
    assert ref.first(FakeFeed(current, POINTS)) == (0, close(-0.5 - 0.4))
    # a current state outside the lane falls through to the predictions
    outside = np.array([0.0, -2.0, 0.0, 1.0])
    assert with_current.first(FakeFeed(outside, POINTS)) == (2, close(2.0 - 0.27))


# ---------------------------------------------------------------------------------------
# Constant-velocity predictor: x(k+n) = x(k) + n dt v(k)
# ---------------------------------------------------------------------------------------


def test_constant_velocity_prediction():
    history = np.array([[9.0, 9.0, 9.0, 9.0], [0.0, -2.0, 0.1, 1.4]])
    out = ConstantVelocityPredictor().predict(history, 3, 0.1)
    expected = [[n * 0.1 * 0.1, -2.0 + n * 0.1 * 1.4, 0.1, 1.4] for n in (1, 2, 3)]
    assert out.shape == (3, 4)
    assert out == close(np.array(expected))


# ---------------------------------------------------------------------------------------
# State machine of the multi-state social force model
# ---------------------------------------------------------------------------------------


def _model(params=None, **attrs):
    params = params if params is not None else make_params()
    world = make_world(params, **attrs)
    model = SocialForcePedestrian(params)
    model.reset(world)
    return model, world


def _to_cross(model, world):
    """Drive the model approach -> wait -> cross (one transition per call)."""
    y, s, v = world.ped_y, world.veh_s, world.veh_v
    world.ped_y, world.veh_s, world.veh_v = -0.5, -100.0, 0.0
    model.force(world, math.inf)
    assert model.state == WAIT
    model.force(world, math.inf)
    assert model.state == CROSS
    world.ped_y, world.veh_s, world.veh_v = y, s, v


@pytest.mark.parametrize(
    ("y", "state"),
    [
        (-0.9, WAIT),
        (-0.01, WAIT),
        (-0.99, WAIT),
        (-1.0, APPROACH),
        (0.0, WAIT),  # past the waiting area: still "reached" (one-sided test)
        (-2.0, APPROACH),
    ],
)
def test_approach_to_wait(y, state):
    # InsideWait(): y > -0.5 - 0.5
    model, world = _model(ped_y=y, veh_s=-100.0)
    model.force(world, math.inf)
    assert model.state == state


def test_wait_to_cross_when_gap_exceeds_threshold():
    model, world = _model(ped_y=-0.5, veh_s=-25.0, veh_v=10.0, gap_threshold=4.0)
    model.force(world, 2.15)
    assert model.state == WAIT
    model.force(world, 4.0)  # strict: t_gap > tau_gap
    assert model.state == WAIT
    model.force(world, 4.5)
    assert model.state == CROSS
    assert model.dest_y == 10.0


def test_wait_to_cross_when_rear_passed():
    # s = 1.5: rear = 0.5 > 0; the gap is negative but the vehicle has passed
    model, world = _model(ped_y=-0.5, veh_s=1.5, veh_v=10.0, gap_threshold=4.0)
    model.force(world, -0.5)  # to WAIT
    model.force(world, (0.0 - 5.0) / 10.0)
    assert model.state == CROSS


def test_no_cross_while_vehicle_body_spans_pedestrian_x():
    # s = 0, stopped: rear = -1 < x_p = 0 < front = 3.5; gap infinite but blocked
    model, world = _model(ped_y=-0.5, veh_s=0.0, veh_v=0.0)
    model.force(world, math.inf)
    assert model.state == WAIT
    model.force(world, math.inf)
    assert model.state == WAIT
    # rear passed x = 0 (rear = 0.5) but the body still spans x_p = 1.0 (front = 5.0)
    world.veh_s, world.ped_x = 1.5, 1.0
    model.force(world, math.inf)
    assert model.state == WAIT
    world.ped_x = 5.5  # beyond the front bumper
    model.force(world, math.inf)
    assert model.state == CROSS


def test_at_most_one_transition_per_step():
    # in the waiting area with an infinite gap: approach -> wait only, then wait -> cross
    model, world = _model(ped_y=-0.5, veh_s=-100.0, veh_v=0.0)
    model.force(world, math.inf)
    assert model.state == WAIT
    model.force(world, math.inf)
    assert model.state == CROSS


@pytest.mark.parametrize(
    ("y", "state"), [(3.48, FINISH), (6.85, FINISH), (3.46, CROSS), (1.0, CROSS)]
)
def test_cross_to_finish_when_the_body_leaves_the_vehicle_lane(y, state):
    # the paper: leaves the vehicle's lane, y >= 3.2 + 0.27
    model, world = _model(ped_y=y, veh_s=-100.0, veh_v=0.0)
    _to_cross(model, world)
    model.force(world, math.inf)
    assert model.state == state


@pytest.mark.parametrize(
    ("y", "state"), [(5.95, FINISH), (6.85, FINISH), (5.8, CROSS), (3.0, CROSS)]
)
def test_cross_to_finish_at_the_far_road_edge_in_the_reference_preset(y, state):
    # the reference code: |y - 6.4| < 0.5
    model, world = _model(ped_y=y, veh_s=-100.0, veh_v=0.0, params=make_params("reference"))
    _to_cross(model, world)
    model.force(world, math.inf)
    assert model.state == state


def test_destination_switch_applies_from_next_step():
    # at the waiting point, at rest: the transition step still uses s_des = (0, -0.5),
    # where v_d = 0, so f = (0, 0)
    model, world = _model(ped_y=-0.5, veh_s=-25.0, veh_v=0.0, ped_desired_speed=1.4)
    model.force(world, math.inf)  # approach -> wait
    assert model.force(world, math.inf) == close((0.0, 0.0))  # wait -> cross
    assert model.state == CROSS
    # next step: s_des = (0, 10), dy = 10.5, c = 1; vehicle stopped -> v0 kept;
    # repulsion from s_inf = (-21.5, 0.6): offset (21.5, -1.1)
    dist = math.sqrt(21.5**2 + 1.1**2)
    mag = 200.0 * math.exp(-2.6 * (dist - 0.47)) / dist
    f_des_y = 300.0 * 1.4 * 10.5 / math.sqrt(10.5**2 + 1.0)
    assert model.force(world, math.inf) == close((mag * 21.5, f_des_y + mag * -1.1))


def _crossing_world(veh_v):
    # pedestrian at (0, 1.0) moving (0, 1.2); front bumper at -8.77 + 3.5 = -5.27
    model, world = _model(veh_s=-8.77, veh_v=veh_v, ped_desired_speed=1.4)
    _to_cross(model, world)
    world.ped_x, world.ped_y, world.ped_vx, world.ped_vy = 0.0, 1.0, 0.0, 1.2
    return model, world


def test_crossing_force_with_speed_adjustment():
    # TTC = 0.5 < TTF = 2.47 / 1.4 -> v0' = 4.94; s_des - s_p = (0, 9), c = 1
    # repulsion: s_inf = (-5.27, 1.0), distance 5.27, d = 4.8, n = (1, 0)
    model, world = _crossing_world(10.0)
    f_des_y = 300.0 * (4.94 * 9.0 / math.sqrt(82.0) - 1.2)
    f_veh_x = 200.0 * math.exp(-2.6 * (5.27 - 0.47))
    assert model.force(world, -0.5) == close((f_veh_x, f_des_y))
    assert model.state == CROSS


def test_crossing_force_without_speed_adjustment():
    # TTC = 2.5 > TTF = 1.764 -> v0 = 1.4
    model, world = _crossing_world(2.0)
    f_des_y = 300.0 * (1.4 * 9.0 / math.sqrt(82.0) - 1.2)
    f_veh_x = 200.0 * math.exp(-2.6 * (5.27 - 0.47))
    assert model.force(world, -2.5) == close((f_veh_x, f_des_y))


def test_no_repulsion_outside_crossing_state():
    # approaching right next to the vehicle: only f_des (dest (0, -0.5), dy = 0.5)
    model, world = _model(ped_y=-1.0, veh_s=0.0, veh_v=5.0, ped_desired_speed=1.4)
    expected = (0.0, 300.0 * 1.4 * 0.5 / math.sqrt(0.25 + 1.0))
    assert model.force(world, -0.7) == close(expected)
    # finishing next to the vehicle: only f_des toward (0, 10), dy = 4.0
    model, world = _model(ped_y=6.0, veh_s=-100.0, veh_v=0.0, ped_desired_speed=1.4)
    _to_cross(model, world)
    model.force(world, math.inf)
    assert model.state == FINISH
    world.veh_s, world.veh_v = -1.0, 10.0
    assert model.force(world, -0.25) == close((0.0, 300.0 * 1.4 * 4.0 / math.sqrt(17.0)))


# ---------------------------------------------------------------------------------------
# Learned layers
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("y", "phase"),
    [
        (-2.0, APPROACH),
        (-1.0, APPROACH),  # not beyond wait_y - tol = -1.0
        (-0.99, WAIT),
        (-0.1, WAIT),
        (0.0, CROSS),
        (3.0, CROSS),
        (3.46, CROSS),
        (3.47, FINISH),  # the body has left the lane: 3.2 + 0.27
        (10.0, FINISH),
    ],
)
def test_phase_of(y, phase):
    assert PhaseOfPosition(make_params())(y) == phase


@pytest.mark.parametrize(("y", "phase"), [(5.89, CROSS), (5.91, FINISH)])
def test_phase_of_with_the_reference_finish_rule(y, phase):
    assert PhaseOfPosition(make_params("reference"))(y) == phase


def test_learned_pedestrian_force():
    params = make_params()
    model = LearnedPedestrian(params)
    world = make_world(params, ped_vx=0.2, ped_vy=0.3, ped_y=1.0)
    model.reset(world)
    assert model.force(world, 0.0) == close((0.0, 0.0))  # keeps the initial velocity
    assert model.state == CROSS
    model.set_action(np.array([1.0, -0.5]))
    assert model.force(world, 0.0) == close((300.0 * (1.0 - 0.2), 300.0 * (-0.5 - 0.3)))
    assert model.action_space.low.tolist() == [-2.5, -2.5]
    assert model.action_space.high.tolist() == [2.5, 2.5]


def test_learned_vehicle_command():
    params = make_params()
    model = LearnedVehicle(params)
    world = make_world(params)
    model.reset(world)
    assert model.command(world, FakeFeed([0.0] * 4, [[0.0] * 4])) == 0.0
    model.set_action(np.array([-2.5]))
    assert model.command(world, FakeFeed([0.0] * 4, [[0.0] * 4])) == -2.5
    assert model.action_space.low.tolist() == [-7.0]
    assert model.action_space.high.tolist() == [7.0]


# ---------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("point", "closest", "distance"),
    [
        ((2.0, 5.0), (2.0, 2.0), 3.0),  # above a side
        ((-3.0, 1.0), (0.0, 1.0), 3.0),  # left of a side
        ((7.0, 6.0), (4.0, 2.0), 5.0),  # corner: sqrt(3^2 + 4^2)
        ((-1.0, -1.0), (0.0, 0.0), math.sqrt(2.0)),  # corner
        ((1.0, 1.0), (1.0, 1.0), 0.0),  # inside
        ((4.0, 2.0), (4.0, 2.0), 0.0),  # on the corner
    ],
)
def test_distance_to_rectangle(point, closest, distance):
    box = (0.0, 4.0, 0.0, 2.0)
    assert closest_point(*point, *box) == close(closest)
    assert distance_to_rectangle(*point, *box) == close(distance)


@pytest.mark.parametrize(
    ("point", "inside"),
    [
        ((2.0, 1.0), True),
        ((4.49, 1.0), True),
        ((4.5, 1.0), False),  # strict
        ((-0.5, 1.0), False),
        ((2.0, -0.49), True),
        ((4.4, 2.4), True),  # the rectangle is grown per side, corners stay square
        ((5.0, 1.0), False),
    ],
)
def test_inside_inflated(point, inside):
    assert inside_inflated(*point, 0.0, 4.0, 0.0, 2.0, 0.5) is inside


# ---------------------------------------------------------------------------------------
# Parameters: validation and presets
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("dt", 0.0),
        ("dt", -0.1),
        ("dt", math.nan),
        ("lane_width", 0.0),
        ("lane_width", -3.2),
        ("gap_std", -1.0),
        ("ped_speed_std", -0.2),
        ("d_safe", -0.5),
        ("u_min", 1.0),
    ],
)
def test_invalid_value_names_parameter_and_value(name, value):
    pattern = re.escape(f"{name} = {value!r}")
    with pytest.raises(ValueError, match=pattern):
        make_params(**{name: value})
    with pytest.raises(ValueError, match=pattern):
        Params(**{name: value})


def test_u_min_not_below_u_max():
    with pytest.raises(ValueError, match=re.escape("u_min = 0.0 must be < u_max = 0.0")):
        make_params(u_min=0.0, u_max=0.0)


def test_unknown_parameter_name():
    with pytest.raises(ValueError, match="d_saf") as info:
        make_params(d_saf=1.0)
    assert "'d_safe'" in str(info.value)


def test_unknown_preset():
    with pytest.raises(ValueError, match=re.escape("preset = 'papr'")):
        make_params("papr")


def test_override_by_name():
    params = make_params("paper", d_safe=2.5)
    assert params.d_safe == 2.5
    assert make_params("paper").d_safe == 3.0


def test_paper_preset_is_table_one():
    p = make_params("paper")
    table = {
        "ped_max_speed": 2.5,
        "ped_max_accel": 5.0,
        "ped_mass": 80.0,
        "ped_radius": 0.27,
        "ped_speed_mean": 1.4,
        "ped_speed_std": 0.2,
        "gap_mean": 2.5,
        "gap_std": 4.0,
        "repulsion_strength": 200.0,
        "repulsion_decay": 2.6,
        "sigma_des": 1.0,
        "k_des": 300.0,
        "vehicle_mass": 2000.0,
        "drag": 100.0,
        "u_min": -7.0,
        "u_max": 7.0,
        "v_min": 0.0,
        "v_max": 22.5,
        "du_min": -5.0,
        "du_max": 5.0,
        "d_safe": 3.0,
        "mpc_horizon": 15,
        "k_p": 1.0,
        "k_i": 0.1,
        "w_v": 1.0,
        "w_u": 1.0,
        # reference-code geometry and timing
        "dt": 0.1,
        "time_limit": 10.0,
        "lane_width": 3.2,
        "num_lanes": 2,
        "ped_start_y": -2.0,
        "wait_y": -0.5,
        "wait_tolerance": 0.5,
        "destination_y": 10.0,
        "finish_tolerance": 0.5,
        "vehicle_length": 4.5,
        "vehicle_width": 2.0,
        "rear_overhang": 1.0,
        "contour_extension": 0.2,
        "prediction_steps": 30,
    }
    assert {name: getattr(p, name) for name in table} == table
    assert p.sigma_des_squared is True
    assert p.obstruction_radius == "pedestrian_radius"
    assert p.obstruction_includes_current is False
    assert p.d_front_grid == (11.5, 16.5, 21.5, 26.5, 31.5, 36.5)
    assert p.speed_grid == (2.0, 4.0, 6.0, 8.0, 10.0)


def test_reference_preset_differences():
    paper, ref = PRESETS["paper"], PRESETS["reference"]
    assert (paper.gap_mean, paper.gap_std) == (2.5, 4.0)
    assert (ref.gap_mean, ref.gap_std) == (4.0, 2.5)  # swapped
    assert (paper.mpc_horizon, ref.mpc_horizon) == (15, 30)
    assert ref.sigma_des_squared is False
    assert ref.obstruction_radius == "velocity_x"
    assert ref.obstruction_includes_current is True
    assert ref.collision_only_while_crossing is True
    # everything else is shared
    differing = {
        "gap_mean",
        "gap_std",
        "mpc_horizon",
        "sigma_des_squared",
        "obstruction_radius",
        "obstruction_includes_current",
        "collision_only_while_crossing",
        "finish_rule",
        "integral_includes_dt",
    }
    same = {f.name for f in dataclasses.fields(Params)} - differing
    assert {n: getattr(ref, n) for n in same} == {n: getattr(paper, n) for n in same}
    assert {n for n in differing if getattr(ref, n) != getattr(paper, n)} == differing
