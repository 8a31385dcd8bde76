"""The learned layers, one per kind: each layer's output is the action it was given."""

import math

import numpy as np
import pytest

from tests.helpers import FakeFeed, close, make_world, pedestrian_percept, vehicle_percept
from vpi_marl import registry
from vpi_marl.kinds import STEP_KINDS
from vpi_marl.layers.learned import (
    LearnedGapEstimator,
    LearnedPedestrian,
    LearnedPedestrianMotion,
    LearnedPredictor,
    LearnedVehicle,
    LearnedVehicleMotion,
)
from vpi_marl.layers.pedestrian_motion import PointMassPedestrian
from vpi_marl.layers.vehicle_motion import LongitudinalVehicle
from vpi_marl.params import make_params
from vpi_marl.phases import Phase
from vpi_marl.protocols import ActionDriven


@pytest.mark.parametrize("kind", [kind.name for kind in STEP_KINDS])
def test_every_kind_has_a_learned_layer_that_takes_actions(kind):
    assert registry.takes_actions(kind, "learned")
    layer = registry.resolve(kind, "learned").build(make_params())
    assert isinstance(layer, ActionDriven)
    assert layer.action_space.dtype == np.float32


def test_learned_pedestrian_follows_its_desired_velocity():
    params = make_params()
    model = LearnedPedestrian(params)
    percept = pedestrian_percept(make_world(params, ped_vx=0.2, ped_vy=0.3, ped_y=1.0))
    model.reset(percept)
    assert model.force(percept) == close((0.0, 0.0))  # keeps the initial velocity
    assert model.phase is Phase.CROSS
    model.set_action([1.0, -0.5])
    assert model.force(percept) == close((300.0 * (1.0 - 0.2), 300.0 * (-0.5 - 0.3)))
    assert model.action_space.low.tolist() == [-2.5, -2.5]
    assert model.action_space.high.tolist() == [2.5, 2.5]
    percept.y = 4.0  # the host updates the percept in place: the phase follows it
    assert model.phase is Phase.FINISH


def test_learned_vehicle_commands_its_action():
    params = make_params()
    model = LearnedVehicle(params)
    percept = vehicle_percept(make_world(params))
    model.reset(percept)
    assert model.command(percept) == 0.0
    model.set_action([-2.5])
    assert model.command(percept) == -2.5
    assert model.action_space.low.tolist() == [-7.0]
    assert model.action_space.high.tolist() == [7.0]


def test_learned_gap_estimator_reports_its_action_as_the_gap():
    params = make_params()
    estimator = LearnedGapEstimator(params)
    world = make_world(params, veh_s=-25.0, veh_v=10.0)
    estimator.reset()
    assert estimator.estimate(world).gap == close(2.15)  # eq. 1 until the first action
    estimator.set_action([7.5])
    estimate = estimator.estimate(world)
    assert estimate.gap == 7.5
    assert (estimate.front, estimate.rear, estimate.speed) == close((-21.5, -26.0, 10.0))
    estimator.reset()
    assert estimator.estimate(world).gap == close(2.15)
    assert (estimator.action_space.low.tolist(), estimator.action_space.high.tolist()) == (
        [-100.0],
        [100.0],
    )


def test_learned_predictor_predicts_its_action_relative_to_now():
    params = make_params(prediction_steps=30)
    predictor = LearnedPredictor(params)
    space = predictor.action_space
    assert space.shape == (30, 4)
    # row n: positions within 2.5 m/s * n * 0.1 s, velocities within 2.5 m/s
    assert space.high[:, 0].tolist() == pytest.approx(list(np.arange(1, 31) * 0.25))
    assert space.high[:, 2:].tolist() == [[2.5, 2.5]] * 30
    history = np.array([[0.0, -2.0, 0.0, 1.4], [0.5, -1.8, 0.1, 1.3]])
    predictor.reset()
    assert predictor.predict(history, 30, 0.1) == close(np.tile([0.5, -1.8, 0.0, 0.0], (30, 1)))
    action = np.zeros((30, 4))
    action[:, 1] = np.arange(1, 31) * 0.1  # 1 m/s along y
    action[:, 3] = 1.0
    predictor.set_action(action.tolist())
    out = predictor.predict(history, 15, 0.1)
    assert out.shape == (15, 4)
    assert out[:, 0] == close(np.full(15, 0.5))
    assert out[:, 1] == close(-1.8 + np.arange(1, 16) * 0.1)
    with pytest.raises(ValueError, match=r"horizon = 31: .*1\.\.30"):
        predictor.predict(history, 31, 0.1)


def test_learned_pedestrian_motion_applies_its_action_not_the_force():
    params = make_params()
    learned, point_mass = LearnedPedestrianMotion(params), PointMassPedestrian(params)
    world, expected = make_world(params, ped_vy=1.0), make_world(params, ped_vy=1.0)
    learned.reset()
    learned.set_action([1.0, -2.0])
    learned.advance(world, 1e6, 1e6)  # the interaction layer's force is ignored
    point_mass.advance(expected, 80.0 * 1.0, 80.0 * -2.0)
    assert (world.ped_x, world.ped_y, world.ped_vx, world.ped_vy) == close(
        (expected.ped_x, expected.ped_y, expected.ped_vx, expected.ped_vy)
    )


def test_learned_vehicle_motion_applies_its_action_through_the_limits():
    params = make_params()
    learned, longitudinal = LearnedVehicleMotion(params), LongitudinalVehicle(params)
    world = make_world(params, veh_v=10.0, veh_u=0.0)
    learned.reset()
    assert learned.limit(world, 5.0) == 0.0  # no action yet: u = 0, not the controller's
    learned.set_action([3.0])
    assert learned.limit(world, -7.0) == longitudinal.limit(world, 3.0) == close(0.5)
    assert math.isfinite(learned.limit(world, math.nan))


def test_learned_layers_in_an_episode_need_an_env():
    from vpi_marl import run_episode

    with pytest.raises(ValueError, match=r"predictor = 'learned' takes RL actions"):
        run_episode(predictor="learned", seed=0)
    feed = FakeFeed([0.0, -2.0, 0.0, 1.4], [[0.0, -1.9, 0.0, 1.4]])
    assert LearnedVehicle(make_params()).command(vehicle_percept(make_world(), feed)) == 0.0
