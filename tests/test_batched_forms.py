"""Every built-in layer's batched form agrees with its per-episode form (vpi_marl.testing)."""

from __future__ import annotations

import warnings

import pytest

from vpi_marl.batched.adapter import PerEpisodeAdapterWarning
from vpi_marl.batched.engine import BatchedSimulation
from vpi_marl.layers.controllers import BatchedVelocityKeeping, VelocityKeepingControl
from vpi_marl.params import make_params
from vpi_marl.simulation import build_layers
from vpi_marl.testing import check_batched_form

BUILT_IN = [
    ("gap_estimator", "time_gap"),
    ("gap_estimator", "learned"),
    ("pedestrian", "social_force"),
    ("pedestrian", "learned"),
    ("pedestrian_dynamics", "point_mass"),
    ("pedestrian_dynamics", "learned"),
    ("predictor", "constant_velocity"),
    ("predictor", "kalman"),
    ("predictor", "learned"),
    ("vehicle", "vkc"),
    ("vehicle", "oac"),
    ("vehicle", "mpc"),
    ("vehicle", "learned"),
    ("vehicle_dynamics", "longitudinal"),
    ("vehicle_dynamics", "learned"),
]


@pytest.mark.parametrize("preset", ["paper", "reference"])
@pytest.mark.parametrize(("kind", "name"), BUILT_IN)
def test_the_batched_form_agrees_with_the_per_episode_form(kind, name, preset):
    check_batched_form(kind, name, preset, num_envs=3 if name == "mpc" else 5, atol=0.0)


def test_every_built_in_layer_has_a_batched_form():
    params = make_params("paper")
    for kind, name in BUILT_IN:
        layer = build_layers(params, **{kind: name}).built[kind]
        assert callable(getattr(layer, "batched", None)), f"{kind} {name!r}"


def test_the_example_plugin_predictor_runs_through_the_adapter():
    plugin = pytest.importorskip("vpi_marl_example_predictor")
    assert not hasattr(plugin.ConstantAccelerationPredictor, "batched")
    check_batched_form(
        "predictor",
        plugin.ConstantAccelerationPredictor,
        num_envs=3,
        settings=plugin.ConstantAccelerationSettings,
    )


def test_the_adapter_says_once_that_it_is_slower():
    params = make_params("paper")

    class Unbatched(VelocityKeepingControl):
        batched = None

    def layers():
        return build_layers(params).replaced({"vehicle": "unbatched"}, vehicle=Unbatched(params))

    from vpi_marl.batched import adapter

    adapter._warned.discard(("vehicle", "unbatched"))
    with pytest.warns(PerEpisodeAdapterWarning, match="one copy per episode"):
        BatchedSimulation(params, layers(), 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PerEpisodeAdapterWarning)
        BatchedSimulation(params, layers(), 2)


def test_the_check_finds_a_batched_form_that_disagrees():
    class Wrong(BatchedVelocityKeeping):
        def command(self, percept):
            return super().command(percept) + 1e-6

    class Drifting(VelocityKeepingControl):
        def batched(self, num_envs):
            return Wrong(self, num_envs, 1)

    with pytest.raises(AssertionError, match=r"Drifting.*episode 0"):
        check_batched_form("vehicle", Drifting)


def test_a_layer_that_cannot_be_batched_or_built_per_episode_is_refused():
    params = make_params("paper")

    class Unbatched(VelocityKeepingControl):
        batched = None

        def __deepcopy__(self, memo):
            raise TypeError("not copyable")

    layers = build_layers(params).replaced({"vehicle": "stuck"}, vehicle=Unbatched(params))
    with pytest.raises(ValueError, match="vehicle = 'stuck' has no batched form"):
        BatchedSimulation(params, layers, 2)


def test_bad_arguments_to_the_check_are_refused():
    with pytest.raises(ValueError, match="kind = 'wheel'"):
        check_batched_form("wheel", "oac")
    with pytest.raises(ValueError, match="num_envs = 0"):
        check_batched_form("vehicle", "oac", num_envs=0)


def test_a_subclass_that_changes_a_method_but_not_the_batched_form_runs_per_episode():
    from vpi_marl.batched import adapter
    from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor

    class Slower(ConstantVelocityPredictor):
        def predict(self, history, horizon, dt):
            return 0.5 * super().predict(history, horizon, dt)

    params = make_params("paper")
    layers = build_layers(params).replaced({"predictor": "slower"}, predictor=Slower())
    adapter._warned.discard(("predictor", "slower"))
    with pytest.warns(PerEpisodeAdapterWarning, match="overrides predict but inherits"):
        sim = BatchedSimulation(params, layers, 2, {"predictor": Slower})
    assert isinstance(sim.batched["predictor"], adapter.PredictorAdapter)
    check_batched_form("predictor", Slower, num_envs=2, atol=0.0)
