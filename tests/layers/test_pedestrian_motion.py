"""Pedestrian motion, eq. 2 discretised.

The force is clipped to m a_max, then to the speed limit, then integrated semi-implicitly.
"""

from tests.helpers import close, make_world
from vpi_marl.layers.pedestrian_motion import PointMassPedestrian, limit_force
from vpi_marl.params import make_params

M_P = 80.0
DT = 0.1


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
    assert limit_force(3000.0, 4000.0, 0.0, 0.0, M_P, 5.0, 2.5, DT)[:2] == close((240.0, 320.0))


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
