"""Pedestrian perception, eq. 1: t_gap = d_front / v_veh, and the vehicle estimate."""

import math

import pytest

from tests.helpers import close, make_world
from vpi_marl.layers.time_gap import TimeGapEstimator, time_gap
from vpi_marl.percepts import VehicleEstimate

# ---------------------------------------------------------------------------------------
# Eq. 1: t_gap = d_front / v_veh
# ---------------------------------------------------------------------------------------


def test_time_gap_normal():
    # front bumper at x = -20 m, 5 m/s: 20 / 5 = 4 s
    assert time_gap(-20.0, 5.0) == close(4.0)


def test_time_gap_estimator_uses_front_bumper():
    # s = -25 -> front = -21.5; d_front = 21.5 m at 10 m/s -> 2.15 s
    world = make_world(veh_s=-25.0, veh_v=10.0)
    assert TimeGapEstimator(world.params).estimate(world).gap == close(21.5 / 10.0)


def test_time_gap_negative_after_passing():
    # front bumper 3 m past the crossing line at 2 m/s: -3 / 2 = -1.5 s
    assert time_gap(3.0, 2.0) == close(-1.5)
    world = make_world(veh_s=1.0, veh_v=4.0)  # front = 4.5
    assert TimeGapEstimator(world.params).estimate(world).gap == close(-4.5 / 4.0)


@pytest.mark.parametrize("speed", [0.0, 1e-12])
def test_time_gap_infinite_when_stopped(speed):
    assert time_gap(-20.0, speed) == math.inf
    world = make_world(veh_s=-25.0, veh_v=speed)
    assert TimeGapEstimator(world.params).estimate(world).gap == math.inf


def test_the_estimate_is_the_vehicle_as_it_is():
    # s = -25: front -21.5, rear -26, body y in [0.6, 2.6]; 10 m/s, last command 0.3
    world = make_world(veh_s=-25.0, veh_v=10.0, veh_u=0.3)
    estimate = TimeGapEstimator(world.params).estimate(world)
    assert type(estimate) is VehicleEstimate
    assert estimate == close((-21.5, -26.0, 0.6, 2.6, 10.0, 0.3, 2.15))
    assert estimate.box() == close(world.vehicle_box())
