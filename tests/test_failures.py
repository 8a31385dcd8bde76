"""Which layer an exception came from: kind, label and distribution, read off the traceback."""

import numpy as np
import pytest

from tests.broken_plugins import registered
from vpi_marl.failures import describe_layer, layer_failure
from vpi_marl.layers.time_gap import TimeGapEstimator
from vpi_marl.params import make_params
from vpi_marl.runner import run_episode
from vpi_marl.scenario import Scenario
from vpi_marl.simulation import Simulation, build_layers

HERE = __file__


def _deep_trouble():
    raise ZeroDivisionError("lost in a helper")


class Helper:
    """Not a layer: an object a layer calls."""

    def work(self):
        _deep_trouble()


class HelpedEstimator(TimeGapEstimator):
    """A gap estimator whose helper raises once the episode is under way."""

    def __init__(self, params):
        super().__init__(params)
        self.helper = Helper()

    def estimate(self, world):
        if world.t > 0.25:
            self.helper.work()
        return super().estimate(world)


class MalformedPredictor:
    def __init__(self, params):
        pass

    def reset(self):
        pass

    def predict(self, history, horizon, dt):
        return np.zeros((horizon, 2))


def _bad_factory(error):
    def factory(params):
        raise error

    return factory


@pytest.fixture
def failing_layers():
    with registered(
        "failing_layers",
        ("gap_estimator", "helped", HelpedEstimator),
        ("predictor", "malformed", MalformedPredictor),
        ("predictor", "unbuildable", _bad_factory(OSError("weights.pt missing"))),
        ("vehicle", "refuses_settings", _bad_factory(ValueError("horizon must be >= 1"))),
    ):
        yield


def _raised(**layers):
    with pytest.raises(Exception) as info:
        run_episode(seed=0, **layers)
    return info.value


def test_describe_layer_names_the_kind_the_label_and_the_distribution(failing_layers):
    assert describe_layer("vehicle", "mpc", "mpc") == "vehicle 'mpc' (distribution 'vpi-marl')"
    # the label (the spec with its settings) is shown, the distribution is the type's
    assert (
        describe_layer("predictor", "kalman(sigma_a=0.5)", "kalman")
        == "predictor 'kalman(sigma_a=0.5)' (distribution 'vpi-marl')"
    )
    assert (
        describe_layer("gap_estimator", "helped", "helped")
        == "gap_estimator 'helped' (distribution '<runtime>')"
    )


def test_a_failure_in_an_object_a_layer_calls_is_the_layers_placed_where_raised(failing_layers):
    error = _raised(gap_estimator="helped")
    assert isinstance(error, ZeroDivisionError)
    failure = layer_failure(error)
    line = _deep_trouble.__code__.co_firstlineno + 1
    assert failure == (
        "gap_estimator 'helped' (distribution '<runtime>') raised ZeroDivisionError: lost in a "
        f"helper (at {HERE}:{line}, in _deep_trouble)"
    )


def test_a_prediction_the_track_refuses_is_blamed_on_the_predictor_not_the_controller(
    failing_layers,
):
    error = _raised(vehicle="oac", predictor="malformed")
    assert isinstance(error, ValueError)
    failure = layer_failure(error)
    assert failure is not None
    assert failure.startswith(
        "predictor 'malformed' (distribution '<runtime>') raised ValueError: predictor "
        "'malformed' returned a float64 array of shape (15, 2)"
    )
    assert "in check_array)" in failure


def test_a_layer_that_cannot_be_built_is_named_with_where_it_failed(failing_layers):
    error = _raised(predictor="unbuildable")
    failure = layer_failure(error)
    assert failure is not None
    assert failure.startswith(
        "predictor 'unbuildable' (distribution '<runtime>') could not be built: OSError: "
        "weights.pt missing (at "
    )
    assert failure.endswith(", in factory)")


def test_a_value_error_while_building_is_reported_without_the_place(failing_layers):
    error = _raised(vehicle="refuses_settings")
    assert layer_failure(error) == (
        "vehicle 'refuses_settings' (distribution '<runtime>') could not be built: "
        "ValueError: horizon must be >= 1"
    )


def test_an_error_never_raised_or_raised_by_the_core_names_no_layer():
    assert layer_failure(RuntimeError("never raised")) is None
    with pytest.raises(ValueError) as info:
        run_episode(seed=0, options={"vehicle_speed": 99.0})  # refused by the scenario
    assert layer_failure(info.value) is None


def test_a_step_past_the_time_limit_is_the_cores_error_not_a_layers():
    params = make_params(time_limit=0.2)
    sim = Simulation(params, build_layers(params, vehicle="vkc"))  # VKC never asks for it
    sim.reset(Scenario(d_front=36.5, vehicle_speed=2.0, gap_threshold=1.0, ped_desired_speed=1.4))
    assert sim.run() is False
    k, s = sim.world.k, sim.world.veh_s
    with pytest.raises(RuntimeError, match=r"the episode is over: 2 steps of 2") as info:
        sim.step()  # one step past the time limit
    assert layer_failure(info.value) is None
    assert (sim.world.k, sim.world.veh_s) == (k, s)  # nothing moved
