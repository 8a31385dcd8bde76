"""Vehicle motion, eq. 9, and the actuator limits.

v(k+1) = (1 - alpha dt / M) v + dt u, s(k+1) = s + dt v.
"""

from tests.helpers import close, make_world
from vpi_marl.layers.vehicle_motion import LongitudinalVehicle
from vpi_marl.params import make_params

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


def test_vehicle_speed_stays_in_its_bounds_despite_rounding():
    # landing exactly on v_min = 0 by the speed clip can round to -1e-18 m/s; the motion
    # layer keeps the speed in [v_min, v_max]
    vehicle, world = _vehicle(veh_v=0.017, veh_u=-0.2)
    for _ in range(50):
        vehicle.advance(world, vehicle.limit(world, -7.0))
        assert 0.0 <= world.veh_v <= 22.5
    assert world.veh_v == 0.0
