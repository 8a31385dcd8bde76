"""The multi-state social force pedestrian (paper Sec. III-B), equation by equation.

Every expected number is written out from the paper's formula (or the reference-code
fact in reference-notes.md) with plain arithmetic; the code under test is never used to
produce an expected value. The model sees the vehicle only through its percept (built
here by ``time_gap`` from a hand-made world, the gap set by the test).
"""

import math

import pytest

from tests.helpers import close, make_world, pedestrian_percept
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
from vpi_marl.params import make_params
from vpi_marl.phases import Phase

# Table I / reference-notes constants, written out once for the hand computations.
K_DES = 300.0
A_VEH = 200.0
B_VEH = 2.6
R_P = 0.27
L_E = 0.2


def force(model, world, gap):
    """The model's force on its percept of ``world``, the gap estimate set to ``gap``."""
    return model.force(pedestrian_percept(world, gap))


def test_phases_are_the_contract_phases():
    assert (APPROACH, WAIT, CROSS, FINISH) == tuple(Phase)
    model = SocialForcePedestrian(make_params())
    model.reset(pedestrian_percept(make_world()))
    assert model.phase is Phase.APPROACH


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
    model.reset(pedestrian_percept(world))
    root = math.sqrt(1.0**2 + 2.0**2 + c)
    expected = (300.0 * (1.5 * 1.0 / root - 0.2), 300.0 * (1.5 * 2.0 / root - 0.3))
    assert force(model, world, math.inf) == close(expected)
    assert model.phase == APPROACH


def test_reference_preset_uses_unsquared_sigma():
    # reference code: sigma_des un-squared under the root -> c = 2 when sigma_des = 2
    params = make_params("reference", sigma_des=2.0)
    world = make_world(params, ped_x=-1.0, ped_y=-2.5, ped_desired_speed=1.5)
    model = SocialForcePedestrian(params)
    model.reset(pedestrian_percept(world))
    root = math.sqrt(7.0)
    assert force(model, world, 0.0) == close((300.0 * 1.5 / root, 300.0 * 3.0 / root))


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
# The phases of the multi-state social force model
# ---------------------------------------------------------------------------------------


def _model(params=None, **attrs):
    params = params if params is not None else make_params()
    world = make_world(params, **attrs)
    model = SocialForcePedestrian(params)
    model.reset(pedestrian_percept(world))
    return model, world


def _to_cross(model, world):
    """Drive the model approach -> wait -> cross (one transition per call)."""
    y, s, v = world.ped_y, world.veh_s, world.veh_v
    world.ped_y, world.veh_s, world.veh_v = -0.5, -100.0, 0.0
    force(model, world, math.inf)
    assert model.phase == WAIT
    force(model, world, math.inf)
    assert model.phase == CROSS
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
    force(model, world, math.inf)
    assert model.phase == state


def test_wait_to_cross_when_gap_exceeds_threshold():
    model, world = _model(ped_y=-0.5, veh_s=-25.0, veh_v=10.0, gap_threshold=4.0)
    force(model, world, 2.15)
    assert model.phase == WAIT
    force(model, world, 4.0)  # strict: t_gap > tau_gap
    assert model.phase == WAIT
    force(model, world, 4.5)
    assert model.phase == CROSS
    assert model.dest_y == 10.0


def test_wait_to_cross_when_rear_passed():
    # s = 1.5: rear = 0.5 > 0; the gap is negative but the vehicle has passed
    model, world = _model(ped_y=-0.5, veh_s=1.5, veh_v=10.0, gap_threshold=4.0)
    force(model, world, -0.5)  # to WAIT
    force(model, world, (0.0 - 5.0) / 10.0)
    assert model.phase == CROSS


def test_no_cross_while_vehicle_body_spans_pedestrian_x():
    # s = 0, stopped: rear = -1 < x_p = 0 < front = 3.5; gap infinite but blocked
    model, world = _model(ped_y=-0.5, veh_s=0.0, veh_v=0.0)
    force(model, world, math.inf)
    assert model.phase == WAIT
    force(model, world, math.inf)
    assert model.phase == WAIT
    # rear passed x = 0 (rear = 0.5) but the body still spans x_p = 1.0 (front = 5.0)
    world.veh_s, world.ped_x = 1.5, 1.0
    force(model, world, math.inf)
    assert model.phase == WAIT
    world.ped_x = 5.5  # beyond the front bumper
    force(model, world, math.inf)
    assert model.phase == CROSS


def test_at_most_one_transition_per_step():
    # in the waiting area with an infinite gap: approach -> wait only, then wait -> cross
    model, world = _model(ped_y=-0.5, veh_s=-100.0, veh_v=0.0)
    force(model, world, math.inf)
    assert model.phase == WAIT
    force(model, world, math.inf)
    assert model.phase == CROSS


@pytest.mark.parametrize(
    ("y", "state"), [(3.48, FINISH), (6.85, FINISH), (3.46, CROSS), (1.0, CROSS)]
)
def test_cross_to_finish_when_the_body_leaves_the_vehicle_lane(y, state):
    # the paper: leaves the vehicle's lane, y >= 3.2 + 0.27
    model, world = _model(ped_y=y, veh_s=-100.0, veh_v=0.0)
    _to_cross(model, world)
    force(model, world, math.inf)
    assert model.phase == state


@pytest.mark.parametrize(
    ("y", "state"), [(5.95, FINISH), (6.85, FINISH), (5.8, CROSS), (3.0, CROSS)]
)
def test_cross_to_finish_at_the_far_road_edge_in_the_reference_preset(y, state):
    # the reference code: |y - 6.4| < 0.5
    model, world = _model(ped_y=y, veh_s=-100.0, veh_v=0.0, params=make_params("reference"))
    _to_cross(model, world)
    force(model, world, math.inf)
    assert model.phase == state


def test_destination_switch_applies_from_next_step():
    # at the waiting point, at rest: the transition step still uses s_des = (0, -0.5),
    # where v_d = 0, so f = (0, 0)
    model, world = _model(ped_y=-0.5, veh_s=-25.0, veh_v=0.0, ped_desired_speed=1.4)
    force(model, world, math.inf)  # approach -> wait
    assert force(model, world, math.inf) == close((0.0, 0.0))  # wait -> cross
    assert model.phase == CROSS
    # next step: s_des = (0, 10), dy = 10.5, c = 1; vehicle stopped -> v0 kept;
    # repulsion from s_inf = (-21.5, 0.6): offset (21.5, -1.1)
    dist = math.sqrt(21.5**2 + 1.1**2)
    mag = 200.0 * math.exp(-2.6 * (dist - 0.47)) / dist
    f_des_y = 300.0 * 1.4 * 10.5 / math.sqrt(10.5**2 + 1.0)
    assert force(model, world, math.inf) == close((mag * 21.5, f_des_y + mag * -1.1))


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
    assert force(model, world, -0.5) == close((f_veh_x, f_des_y))
    assert model.phase == CROSS


def test_crossing_force_without_speed_adjustment():
    # TTC = 2.5 > TTF = 1.764 -> v0 = 1.4
    model, world = _crossing_world(2.0)
    f_des_y = 300.0 * (1.4 * 9.0 / math.sqrt(82.0) - 1.2)
    f_veh_x = 200.0 * math.exp(-2.6 * (5.27 - 0.47))
    assert force(model, world, -2.5) == close((f_veh_x, f_des_y))


def test_no_repulsion_outside_crossing_state():
    # approaching right next to the vehicle: only f_des (dest (0, -0.5), dy = 0.5)
    model, world = _model(ped_y=-1.0, veh_s=0.0, veh_v=5.0, ped_desired_speed=1.4)
    expected = (0.0, 300.0 * 1.4 * 0.5 / math.sqrt(0.25 + 1.0))
    assert force(model, world, -0.7) == close(expected)
    # finishing next to the vehicle: only f_des toward (0, 10), dy = 4.0
    model, world = _model(ped_y=6.0, veh_s=-100.0, veh_v=0.0, ped_desired_speed=1.4)
    _to_cross(model, world)
    force(model, world, math.inf)
    assert model.phase == FINISH
    world.veh_s, world.veh_v = -1.0, 10.0
    assert force(model, world, -0.25) == close((0.0, 300.0 * 1.4 * 4.0 / math.sqrt(17.0)))
