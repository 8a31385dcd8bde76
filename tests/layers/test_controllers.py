"""VKC and OAC: the PI law (eq. 10) and obstacle-avoidance braking (eq. 11), by hand.

The controllers see the pedestrian only through their percept: the observed track and
its prediction (a fixed feed here).
"""

import itertools

from tests.helpers import FakeFeed, close, make_world, vehicle_percept
from vpi_marl import run_episode
from vpi_marl.layers.controllers import (
    ObstacleAvoidanceControl,
    PIVelocityLaw,
    VelocityKeepingControl,
    oac_deceleration,
)
from vpi_marl.params import make_params

#: Eq. 10 as printed: the sum of errors without dt, no anti-windup (0.1.0's paper preset).
LITERAL = {"integral_includes_dt": False, "pi_anti_windup": False}

# ---------------------------------------------------------------------------------------
# Eq. 10: PI law, I accumulating (v_ref - v) dt
# ---------------------------------------------------------------------------------------


def test_pi_law_sums_the_errors_as_printed_in_eq_10():
    params = make_params("paper", **LITERAL)
    law = PIVelocityLaw(params)
    world = make_world(params, veh_desired_speed=10.0, veh_v=8.0)
    # I(k) = sum of (v_0,veh - v), the current step included: I = 2, then 3
    assert law(vehicle_percept(world)) == close(1.0 * 2.0 + 0.1 * 2.0)
    world.veh_v = 9.0
    assert law(vehicle_percept(world)) == close(1.0 * 1.0 + 0.1 * (2.0 + 1.0))


def test_pi_law_accumulates_integral_with_dt_in_the_reference_preset():
    params = make_params("reference")
    law = PIVelocityLaw(params)
    world = make_world(params, veh_desired_speed=10.0, veh_v=8.0)
    # step 1: e = 2, I = 0.2, u = 1.0 * 2 + 0.1 * 0.2
    assert law(vehicle_percept(world)) == close(1.0 * 2.0 + 0.1 * (2.0 * 0.1))
    world.veh_v = 9.0
    # step 2: e = 1, I = 0.2 + 0.1 = 0.3, u = 1 + 0.03
    assert law(vehicle_percept(world)) == close(1.0 * 1.0 + 0.1 * (2.0 * 0.1 + 1.0 * 0.1))
    world.veh_v = 11.0
    # step 3: e = -1, I = 0.2
    assert law(vehicle_percept(world)) == close(1.0 * -1.0 + 0.1 * (0.2 + 0.1 - 0.1))
    law.reset()
    world.veh_v = 10.0
    assert law(vehicle_percept(world)) == close(0.0)


def test_with_anti_windup_a_command_the_actuator_cannot_apply_holds_the_integral():
    params = make_params(integral_includes_dt=True, pi_anti_windup=True)
    law = PIVelocityLaw(params)
    world = make_world(params, veh_desired_speed=10.0, veh_v=9.8, veh_u=0.0)
    # e = 0.2, I = 0.02, u = 0.202: within 0 +- 0.5 (the rate limit 5 m/s^3 * dt)
    assert law(vehicle_percept(world)) == close(0.2 + 0.1 * 0.02)
    assert law.integral == close(0.02)
    world.veh_v = 9.0  # e = 1: u = 1.0 + 0.1 * 0.12 > 0 + 0.5, beyond the rate limit
    assert law(vehicle_percept(world)) == close(1.0 + 0.1 * 0.02)  # the held integral
    assert law.integral == close(0.02)
    world.veh_u = 0.8  # from 0.8 the command 1.012 is reachable: integrated again
    assert law(vehicle_percept(world)) == close(1.0 + 0.1 * 0.12)
    assert law.integral == close(0.12)
    world.veh_v, world.veh_u = 0.0, 7.0  # e = 10: u = 10.1 > u_max = 7
    law(vehicle_percept(world))
    assert law.integral == close(0.12)
    without = PIVelocityLaw(make_params(integral_includes_dt=True, pi_anti_windup=False))
    without(vehicle_percept(world))
    assert without.integral == close(1.0)  # e dt, whatever the actuator can do


def test_with_anti_windup_oac_braking_holds_the_integral():
    for anti_windup in (False, True):
        params = make_params(integral_includes_dt=True, pi_anti_windup=anti_windup)
        controller, world = _oac(params, veh_v=8.0)
        feed = FakeFeed([0.0, -0.5, 0.0, 1.0], PREDICTION)
        controller.command(vehicle_percept(world, feed))  # braking for the pedestrian
        expected = 0.0 if anti_windup else (10.0 - 8.0) * 0.1
        assert controller.pi.integral == close(expected)


def test_vkc_is_the_pi_law():
    params = make_params(**LITERAL)
    controller = VelocityKeepingControl(params)
    world = make_world(params, veh_desired_speed=6.0, veh_v=4.0, veh_s=-10.0, ped_y=1.0)
    feed = FakeFeed([0.0, 1.0, 0.0, 1.4], [[0.0, 1.0, 0.0, 1.4]])
    controller.reset(vehicle_percept(world))
    # I = 2, then 4 (eq. 10's sum of errors)
    assert controller.command(vehicle_percept(world, feed)) == close(2.0 + 0.1 * 2.0)
    assert controller.command(vehicle_percept(world, feed)) == close(2.0 + 0.1 * 4.0)
    controller.reset(vehicle_percept(world))
    assert controller.command(vehicle_percept(world, feed)) == close(2.0 + 0.1 * 2.0)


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
    controller.reset(vehicle_percept(world))
    return controller, world


def test_oac_uses_first_obstructing_predicted_point():
    controller, world = _oac()
    feed = FakeFeed([0.0, -0.5, 0.0, 1.0], PREDICTION)
    # front = -21.5; d_dec = 0.23 - (-21.5) - 3.0 = 18.73
    d_dec = (0.5 - 0.27) + 21.5 - 3.0
    assert controller.command(vehicle_percept(world, feed)) == close(-(10.0**2) / (2.0 * d_dec))


def test_oac_u_min_when_too_close():
    # front = -5 + 3.5 = -1.5; d_dec = 0.23 + 1.5 - 3.0 = -1.27 < 0
    controller, world = _oac(veh_s=-5.0)
    feed = FakeFeed([0.0, -0.5, 0.0, 1.0], PREDICTION)
    assert controller.command(vehicle_percept(world, feed)) == -7.0


def test_oac_falls_back_to_pi_without_obstruction():
    controller, world = _oac(make_params(**LITERAL), veh_desired_speed=12.0)
    feed = FakeFeed([0.0, -2.0, 0.0, 1.0], [[0.0, -1.0, 0.0, 1.0], [0.0, -0.3, 0.0, 1.0]])
    assert controller.command(vehicle_percept(world, feed)) == close(
        2.0 + 0.1 * 2.0
    )  # eq. 10 as printed: I = 2


def test_oac_ignores_prediction_once_front_reaches_pedestrian_x():
    # front = -3.5 + 3.5 = 0 = x_p: the prediction is not used, PI law instead
    controller, world = _oac(make_params(**LITERAL), veh_s=-3.5, veh_desired_speed=12.0)
    feed = FakeFeed([0.0, -0.5, 0.0, 1.0], PREDICTION)
    assert controller.command(vehicle_percept(world, feed)) == close(2.0 + 0.1 * 2.0)


def test_oac_paper_ignores_current_state():
    # the current state is in the lane but the paper configuration tests predictions only
    controller, world = _oac(ped_y=0.1)
    feed = FakeFeed([0.0, 0.1, 0.02, 1.2], PREDICTION)
    d_dec = (0.5 - 0.27) + 21.5 - 3.0
    assert controller.command(vehicle_percept(world, feed)) == close(-100.0 / (2.0 * d_dec))


def test_oac_reference_uses_current_state_and_vx_radius():
    # reference: current [0, 0.1, vx = 0.02] obstructs (0.1 + 0.02 > 0), target = -0.02
    controller, world = _oac(make_params("reference"), ped_y=0.1)
    feed = FakeFeed([0.0, 0.1, 0.02, 1.2], PREDICTION)
    d_dec = (0.0 - 0.02) + 21.5 - 3.0
    assert controller.command(vehicle_percept(world, feed)) == close(-100.0 / (2.0 * d_dec))


def test_oac_reference_vx_radius_on_predictions():
    # reference radius = v_x = 0 for these rows: row 1 (y = -0.2) no longer obstructs,
    # row 2 (y = 0.5) does, with target 1.0 - 0.0
    controller, world = _oac(make_params("reference"))
    feed = FakeFeed([0.0, -0.5, 0.0, 1.0], PREDICTION)
    d_dec = 1.0 + 21.5 - 3.0
    assert controller.command(vehicle_percept(world, feed)) == close(-100.0 / (2.0 * d_dec))


def _worst_overshoot(vehicle, **overrides):
    """The largest speed above the desired one [m/s] over 300 seeded paper-grid episodes."""
    params = make_params("paper", **overrides)
    cells = list(itertools.product(params.d_front_grid, params.speed_grid))
    worst = 0.0
    for seed in range(300):
        d_front, speed = cells[seed % len(cells)]
        steps = run_episode(
            params,
            seed=seed,
            options={"d_front": d_front, "vehicle_speed": speed},
            record=True,
            vehicle=vehicle,
        ).trajectory
        worst = max(worst, max(step["veh"][1] for step in steps) - speed)
    return worst


def test_in_the_paper_preset_no_controller_overshoots_its_desired_speed_after_braking():
    # the paper preset reads eq. 10 as a physical PI law: integral x dt, anti-windup
    for vehicle in ("vkc", "oac", "mpc"):
        assert _worst_overshoot(vehicle) <= 0.5, vehicle
    # the literal eq. 10 (0.1.0's paper preset) winds up while OAC brakes
    assert _worst_overshoot("oac", **LITERAL) > 10.0
