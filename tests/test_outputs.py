"""What a plugin layer returns each step is checked, in both engines, naming the layer."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from tests.broken_plugins import registered
from vpi_marl.batched.adapter import PerEpisodeAdapterWarning
from vpi_marl.batched.engine import BatchedSimulation
from vpi_marl.failures import layer_failure
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.layers.controllers import VelocityKeepingControl
from vpi_marl.layers.social_force import SocialForcePedestrian
from vpi_marl.params import make_params
from vpi_marl.runner import run_episode
from vpi_marl.scenario import sample_scenario
from vpi_marl.simulation import build_layers

COMMAND = "expected a finite number [m/s^2]"


def returning(value):
    """A per-episode controller (VKC) that returns ``value`` after one second."""

    class Returning(VelocityKeepingControl):
        batched = None

        def command(self, percept):
            return value if percept.t > 1.0 else super().command(percept)

    return Returning


class NanForce(SocialForcePedestrian):
    """The social force pedestrian, whose fy is NaN after one second."""

    def force(self, percept):
        fx, fy = super().force(percept)
        return fx, math.nan if percept.t > 1.0 else fy


class RowOne:
    """A batched form whose output is NaN in row 1: a command, or a force pair."""

    def __init__(self, num_envs):
        self.num_envs = num_envs
        self.phase = np.zeros((num_envs, 1), dtype=np.int8)

    def reset(self, rows, percept):
        pass

    def out(self):
        out = np.zeros((self.num_envs, 1))
        out[1] = np.nan
        return out

    def command(self, percept):
        return self.out()

    def force(self, percept):
        return np.zeros((self.num_envs, 1)), self.out()


class RowOneController(VelocityKeepingControl):
    def batched(self, num_envs):
        return RowOne(num_envs)


class RowOnePedestrian(SocialForcePedestrian):
    def batched(self, num_envs):
        return RowOne(num_envs)


def batched_predictor(prediction):
    """A predictor whose batched form returns ``prediction(shape)``."""

    class Form:
        def reset(self, rows):
            pass

        def predict(self, history, length, horizon, dt):
            return prediction((len(length), 1, horizon, 4))

    class Predictor(ConstantVelocityPredictor):
        def batched(self, num_envs):
            return Form()

    return Predictor


class WrongShape(ConstantVelocityPredictor):
    batched = None

    def predict(self, history, horizon, dt):
        return np.zeros((horizon, 2))


@pytest.fixture(scope="module", autouse=True)
def layers():
    with registered(
        "output_checks",
        ("vehicle", "nan", returning(math.nan)),
        ("vehicle", "inf", returning(math.inf)),
        ("vehicle", "none", returning(None)),
        ("vehicle", "array", returning(np.array([1.0]))),
        ("vehicle", "text", returning("fast")),
        ("vehicle", "yes", returning(True)),
        ("vehicle", "float32", returning(np.float32(-0.5))),
        ("vehicle", "int", returning(-1)),
        ("vehicle", "row_one", RowOneController),
        ("pedestrian", "nan_force", NanForce),
        ("pedestrian", "row_one", RowOnePedestrian),
        ("predictor", "all_nan", batched_predictor(lambda shape: np.full(shape, np.nan))),
        ("predictor", "integers", batched_predictor(lambda shape: np.zeros(shape, dtype=int))),
        ("predictor", "audit_wrong_shape", WrongShape),
    ):
        yield


def run_batched(**layers):
    """Three episodes of ``layers`` on the batched engine, to the end."""
    params = make_params("paper")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PerEpisodeAdapterWarning)
        sim = BatchedSimulation(params, build_layers(params, **layers), 3)
    rngs = [np.random.default_rng([5, n]) for n in range(3)]
    sim.reset(range(3), [sample_scenario(params, rng) for rng in rngs], rngs)
    while sim.running.any():
        sim.step()


@pytest.mark.parametrize(
    ("name", "returned"),
    [
        ("nan", "float nan"),
        ("inf", "float inf"),
        ("none", "NoneType None"),
        ("array", "a float64 array of shape (1,) with finite values"),
        ("text", "str 'fast'"),
        ("yes", "bool True"),
    ],
)
def test_a_command_that_is_not_a_finite_number_is_refused_naming_the_controller(name, returned):
    with pytest.raises(ValueError) as single:
        run_episode(seed=0, vehicle=name)
    assert str(single.value) == f"vehicle {name!r} returned {returned}; {COMMAND}"
    with pytest.raises(ValueError) as batched:  # the adapter: each copy's command
        run_batched(vehicle=name)
    assert str(batched.value) == f"vehicle {name!r} in row 0 returned {returned}; {COMMAND}"


@pytest.mark.parametrize("name", ["float32", "int"])
def test_a_finite_number_of_another_type_is_a_command(name):
    assert run_episode(seed=0, vehicle=name).metrics["mean_speed"] < 10.0
    run_batched(vehicle=name)


def test_a_non_finite_force_is_refused_naming_the_pedestrian():
    expected = "returned float nan; expected a finite number [N]"
    with pytest.raises(ValueError) as single:
        run_episode(seed=0, pedestrian="nan_force")
    assert str(single.value) == f"pedestrian 'nan_force' {expected}"
    with pytest.raises(ValueError) as batched:
        run_batched(pedestrian="nan_force")
    assert str(batched.value) == f"pedestrian 'nan_force' in row 0 {expected}"


@pytest.mark.parametrize(
    ("layers", "label", "unit"),
    [
        ({"vehicle": "row_one"}, "vehicle 'row_one'", "m/s^2"),
        ({"pedestrian": "row_one"}, "pedestrian 'row_one'", "N"),
    ],
)
def test_a_batched_form_returning_nan_in_a_row_is_refused_naming_the_row(layers, label, unit):
    with pytest.raises(ValueError) as info:
        run_batched(**layers)
    assert str(info.value) == (
        f"{label} returned a float64 array of shape (3, 1) with non-finite values (the first "
        f"in row 1); expected a finite float array of shape (3, 1) [{unit}]"
    )


@pytest.mark.parametrize(
    ("name", "values"),
    [
        (
            "all_nan",
            "float64 array of shape (3, 1, 15, 4) with non-finite values (the first in row 0)",
        ),
        ("integers", "int64 array of shape (3, 1, 15, 4) with finite values"),
    ],
)
def test_a_batched_predictor_is_checked_as_the_per_episode_one(name, values):
    with pytest.raises(ValueError) as info:
        run_batched(predictor=name)
    assert str(info.value) == (
        f"predictor {name!r} returned a {values}; expected a finite float array of shape "
        "(3, 1, 15, 4)"
    )


def test_the_adapter_names_the_predictor_by_its_registered_name():
    with pytest.raises(ValueError, match=r"^predictor 'audit_wrong_shape' in row 0 returned a "):
        run_batched(predictor="audit_wrong_shape")


def test_a_refused_command_is_blamed_on_the_controller():
    with pytest.raises(ValueError) as info:
        run_episode(seed=0, vehicle="nan")
    failure = layer_failure(info.value)
    assert failure is not None
    assert failure.startswith(
        f"vehicle 'nan' (distribution '<runtime>') raised ValueError: vehicle 'nan' returned "
        f"float nan; {COMMAND} (at "
    )


def test_only_built_in_layers_built_from_their_specs_go_unchecked():
    params = make_params("paper")
    layers = build_layers(params, vehicle="mpc", predictor="kalman")
    assert all(layers.built_in(kind) for kind in layers.specs)
    plugin = build_layers(params, vehicle="int")
    assert not plugin.built_in("vehicle") and plugin.built_in("pedestrian")
    replaced = layers.replaced({"vehicle": "mine"}, vehicle=VelocityKeepingControl(params))
    assert not replaced.built_in("vehicle")
    with registered("copied", ("vehicle", "copied_vkc", VelocityKeepingControl)):
        assert not build_layers(params, vehicle="copied_vkc").built_in("vehicle")
