"""The shared world: the vehicle contour and the initial position convention."""

from tests.helpers import close, make_world
from vpi_marl.params import make_params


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
