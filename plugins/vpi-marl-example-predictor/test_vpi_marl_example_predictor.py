"""Tests of the example constant-acceleration predictor and its entry point.

Expected values are hand-computed from x + n dt v + 0.5 (n dt)^2 a, v + n dt a.
"""

from __future__ import annotations

import importlib.metadata
import math
import warnings
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import vpi_marl_example_predictor as plugin
from vpi_marl_example_predictor import ConstantAccelerationPredictor, ConstantAccelerationSettings

import vpi_marl
from vpi_marl import crossing_v0, plugins, registry
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.params import make_params
from vpi_marl.simulation import build_layers
from vpi_marl.specs import LayerSpec, parse_spec_text
from vpi_marl.testing import check_predictor

DISTRIBUTION = "vpi-marl-example-predictor"
ENTRY_POINT = "example_predictor"


def _history(*rows: list[float]) -> np.ndarray:
    return np.array(rows, dtype=float)


def _bounded(max_accel: float) -> ConstantAccelerationPredictor:
    """The predictor with ``max_accel`` [m/s^2], built as the host builds it."""
    return ConstantAccelerationPredictor(
        make_params("paper"), ConstantAccelerationSettings(max_accel=max_accel)
    )


# -- the Predictor contract ------------------------------------------------------------
@pytest.mark.parametrize("preset", ["paper", "reference"])
def test_keeps_the_predictor_contract(preset: str) -> None:
    # Shapes and dtypes over the horizon, history untouched, determinism and reset,
    # NaN input, and closed-loop episodes (vpi_marl.testing).
    check_predictor(ConstantAccelerationPredictor, preset)


@pytest.mark.parametrize("max_accel", [0.0, 0.5, 10.0])
def test_keeps_the_contract_with_any_setting(max_accel: float) -> None:
    settings = ConstantAccelerationSettings(max_accel=max_accel)
    check_predictor(ConstantAccelerationPredictor, settings=settings, episodes=2)


@pytest.mark.parametrize("horizon", [1, 30])
@pytest.mark.parametrize("k", [1, 2, 5])
def test_shape_is_horizon_by_4(k: int, horizon: int) -> None:
    rng = np.random.default_rng(k)
    history = rng.normal(size=(k, 4))
    before = history.copy()
    out = ConstantAccelerationPredictor(make_params("paper")).predict(history, horizon, 0.1)
    assert isinstance(out, np.ndarray)
    assert out.shape == (horizon, 4)
    assert out.dtype == np.float64
    assert np.isfinite(out).all()
    np.testing.assert_array_equal(history, before)  # read only
    assert not np.shares_memory(out, history)


def test_factory_is_called_with_params_and_settings_and_reset_is_a_no_op() -> None:
    predictor = ConstantAccelerationPredictor(make_params("paper"), ConstantAccelerationSettings())
    history = _history([0.0, -2.0, 0.0, 1.0], [0.0, -1.9, 0.0, 1.1])
    first = predictor.predict(history, 30, 0.1)
    predictor.reset()
    np.testing.assert_array_equal(predictor.predict(history, 30, 0.1), first)
    assert isinstance(ConstantAccelerationPredictor(), ConstantAccelerationPredictor)


# -- hand-computed values ---------------------------------------------------------------
def test_known_acceleration_exact_binary_values() -> None:
    # dt = 0.5, v from (0.5, 1.0) to (0.75, 1.0): a = (0.25 / 0.5, 0) = (0.5, 0).
    history = _history([1.0, 2.0, 0.5, 1.0], [1.25, 2.5, 0.75, 1.0])
    out = ConstantAccelerationPredictor().predict(history, 2, 0.5)
    expected = [
        # n = 1, t = 0.5: x = 1.25 + 0.5 * 0.75 + 0.5 * 0.25 * 0.5, y = 2.5 + 0.5 * 1.0
        [1.6875, 3.0, 1.0, 1.0],
        # n = 2, t = 1.0: x = 1.25 + 1.0 * 0.75 + 0.5 * 1.0 * 0.5, y = 2.5 + 1.0 * 1.0
        [2.25, 3.5, 1.25, 1.0],
    ]
    np.testing.assert_array_equal(out, expected)


def test_known_acceleration_in_both_axes() -> None:
    # dt = 0.1, v from (0.0, 1.0) to (0.1, 1.1): a = (1, 1), |a| = 1.41 < 1.5.
    history = _history([0.0, -2.0, 0.0, 1.0], [0.0, -1.9, 0.1, 1.1])
    out = ConstantAccelerationPredictor().predict(history, 3, 0.1)
    expected = [
        # t = 0.1: x = 0.01 + 0.005, y = -1.9 + 0.11 + 0.005
        [0.015, -1.785, 0.2, 1.2],
        # t = 0.2: x = 0.02 + 0.02, y = -1.9 + 0.22 + 0.02
        [0.04, -1.66, 0.3, 1.3],
        # t = 0.3: x = 0.03 + 0.045, y = -1.9 + 0.33 + 0.045
        [0.075, -1.525, 0.4, 1.4],
    ]
    np.testing.assert_allclose(out, expected, rtol=0.0, atol=1e-12)


def test_only_the_last_two_states_are_used() -> None:
    last_two = [[0.0, -2.0, 0.0, 1.0], [0.0, -1.9, 0.1, 1.1]]
    older = [[5.0, 5.0, -3.0, 7.0], [9.0, -9.0, 2.0, -4.0]]
    predictor = ConstantAccelerationPredictor()
    np.testing.assert_array_equal(
        predictor.predict(_history(*older, *last_two), 30, 0.1),
        predictor.predict(_history(*last_two), 30, 0.1),
    )


# -- clipping ---------------------------------------------------------------------------
def test_default_bound_is_the_settings_default() -> None:
    assert ConstantAccelerationSettings().max_accel == 1.5
    assert ConstantAccelerationPredictor().max_accel == 1.5
    assert _bounded(3.0).max_accel == 3.0
    doc = "bound on the magnitude of the estimated acceleration"
    assert ConstantAccelerationSettings.describe() == [
        ("max_accel", 1.5, "m/s^2", "a finite number, >= 0", doc)
    ]


def test_clipping_keeps_the_direction() -> None:
    # dv = (0.3, 0.4) over 0.1 s: a = (3, 4), |a| = 5 -> (3, 4) * 1.5 / 5 = (0.9, 1.2).
    history = _history([0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.3, 0.4])
    predictor = ConstantAccelerationPredictor()
    np.testing.assert_allclose(predictor.acceleration(history, 0.1), [0.9, 1.2], atol=1e-12)
    out = predictor.predict(history, 2, 0.1)
    # t = 0.1: x = 0.03 + 0.005 * 0.9, y = 0.04 + 0.005 * 1.2, v = (0.39, 0.52)
    # t = 0.2: x = 0.06 + 0.02 * 0.9, y = 0.08 + 0.02 * 1.2, v = (0.48, 0.64)
    expected = [[0.0345, 0.046, 0.39, 0.52], [0.078, 0.104, 0.48, 0.64]]
    np.testing.assert_allclose(out, expected, rtol=0.0, atol=1e-12)
    assert math.hypot(*predictor.acceleration(history, 0.1)) == pytest.approx(1.5)


def test_clipping_a_pedestrian_starting_to_cross() -> None:
    # From standing to 1.4 m/s in one step: a = 14 m/s^2, clipped to 1.5.
    history = _history([0.0, -0.5, 0.0, 0.0], [0.0, -0.36, 0.0, 1.4])
    out = ConstantAccelerationPredictor().predict(history, 30, 0.1)
    t = np.arange(1, 31) * 0.1
    np.testing.assert_allclose(out[:, 3], 1.4 + 1.5 * t, atol=1e-12)
    np.testing.assert_allclose(out[:, 1], -0.36 + 1.4 * t + 0.75 * t**2, atol=1e-12)
    np.testing.assert_array_equal(out[:, 0], 0.0)
    np.testing.assert_array_equal(out[:, 2], 0.0)


def test_acceleration_below_the_bound_is_not_clipped() -> None:
    history = _history([0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.3, 0.4])  # |a| = 5
    predictor = _bounded(6.0)
    np.testing.assert_allclose(predictor.acceleration(history, 0.1), [3.0, 4.0], atol=1e-12)


def test_custom_bound() -> None:
    history = _history([0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.3, 0.4])  # a = (3, 4)
    predictor = _bounded(2.0)
    np.testing.assert_allclose(predictor.acceleration(history, 0.1), [1.2, 1.6], atol=1e-12)


def test_zero_bound_is_constant_velocity() -> None:
    history = _history([0.0, -2.0, 0.0, 1.0], [0.0, -1.9, 0.3, 1.4])
    np.testing.assert_array_equal(
        _bounded(0.0).predict(history, 30, 0.1),
        ConstantVelocityPredictor().predict(history, 30, 0.1),
    )


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (-0.1, r"max_accel = -0.1: must be >= 0 \[m/s\^2\]"),
        (math.inf, r"max_accel = inf: expected a finite number \[m/s\^2\]"),
        (math.nan, r"max_accel = nan: expected a finite number \[m/s\^2\]"),
        ("fast", r"max_accel = 'fast': expected a finite number \[m/s\^2\]"),
        (True, r"max_accel = True: expected a finite number \[m/s\^2\]"),
    ],
)
def test_invalid_bound(bad: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ConstantAccelerationSettings(max_accel=bad)  # type: ignore[arg-type]


# -- fallback on the first step ---------------------------------------------------------
def test_single_state_falls_back_to_constant_velocity() -> None:
    history = _history([0.0, -2.0, 0.2, 1.4])
    out = ConstantAccelerationPredictor().predict(history, 3, 0.5)
    # x + n dt v, v unchanged
    expected = [[0.1, -1.3, 0.2, 1.4], [0.2, -0.6, 0.2, 1.4], [0.3, 0.1, 0.2, 1.4]]
    np.testing.assert_allclose(out, expected, rtol=0.0, atol=1e-12)
    np.testing.assert_array_equal(
        ConstantAccelerationPredictor().predict(history, 30, 0.1),
        ConstantVelocityPredictor().predict(history, 30, 0.1),
    )
    np.testing.assert_array_equal(ConstantAccelerationPredictor().acceleration(history, 0.1), 0.0)


def test_horizon_and_dt_changes_are_honoured() -> None:
    predictor = ConstantAccelerationPredictor()
    history = _history([0.0, 0.0, 0.0, 1.0], [0.0, 0.1, 0.0, 1.1])
    assert predictor.predict(history, 30, 0.1).shape == (30, 4)
    out = predictor.predict(history, 5, 0.2)  # the cached time vector is rebuilt
    assert out.shape == (5, 4)
    # a = (1.1 - 1.0) / 0.2 = 0.5; vy after 5 steps of 0.2 s: 1.1 + 1.0 * 0.5
    assert out[-1, 3] == pytest.approx(1.6)


# -- installation: the entry point and the host ----------------------------------------
@pytest.fixture
def autoload_env() -> Iterator[Callable[[str | None], None]]:
    """Set ``VPI_MARL_DISABLE_PLUGIN_AUTOLOAD`` (None: unset) and rebuild the host's plugins.

    A test suite may turn autoloading off for its own process (the host's conftest sets
    the variable, read when the manager is built), so each call rebuilds the manager with
    ``reset_plugins()``. At teardown the variable is restored first, then the plugins are
    reset again, so the next user gets the host as the suite configured it.
    """
    try:
        with pytest.MonkeyPatch.context() as mp:

            def set_env(value: str | None) -> None:
                if value is None:
                    mp.delenv(plugins.DISABLE_AUTOLOAD_ENV, raising=False)
                else:
                    mp.setenv(plugins.DISABLE_AUTOLOAD_ENV, value)
                plugins.reset_plugins()

            yield set_env
    finally:
        plugins.reset_plugins()


@pytest.fixture
def autoloaded(autoload_env: Callable[[str | None], None]) -> None:
    """The host as in a user's process: installed entry points autoloaded."""
    autoload_env(None)


def test_hook_registers_the_predictor_with_its_settings() -> None:
    registered: list[tuple[str, object, object]] = []

    def register(name: str, factory: object, settings: object = None) -> None:
        registered.append((name, factory, settings))

    plugin.register_predictors(register=register)
    assert registered == [
        ("constant_acceleration", ConstantAccelerationPredictor, ConstantAccelerationSettings)
    ]


def test_entry_point_is_installed() -> None:
    found = [
        ep
        for ep in importlib.metadata.entry_points(group=plugins.ENTRY_POINT_GROUP)
        if ep.name == ENTRY_POINT
    ]
    assert found, f"not installed: pip install -e plugins/{DISTRIBUTION}"
    (entry_point,) = found
    assert entry_point.value == "vpi_marl_example_predictor"
    assert entry_point.dist is not None
    assert entry_point.dist.name == DISTRIBUTION
    assert entry_point.load() is plugin


def test_entry_point_registers_constant_acceleration(autoloaded: None) -> None:
    assert "constant_acceleration" in registry.names("predictor")
    entry = registry.resolve("predictor", "constant_acceleration")
    assert entry.distribution == DISTRIBUTION
    assert entry.plugin == ENTRY_POINT
    assert entry.factory is ConstantAccelerationPredictor
    assert entry.settings is ConstantAccelerationSettings
    assert entry.required_settings == ()
    assert plugins.distribution_of(ENTRY_POINT) == DISTRIBUTION
    assert plugins.autoload_enabled()
    assert not [f for f in registry.failed_plugins() if f.distribution == DISTRIBUTION]
    assert not [f for f in registry.failed_plugins() if f.plugin == ENTRY_POINT]
    built = entry.build(make_params("paper"))
    assert isinstance(built, ConstantAccelerationPredictor)
    assert built.max_accel == 1.5


@pytest.mark.parametrize(
    ("value", "loaded"),
    [
        ("1", False),
        ("true", False),
        ("YES", False),
        ("off", False),
        ("", True),
        ("0", True),
        ("false", True),
        ("No", True),
    ],
)
def test_autoload_env_value_shows_or_hides_constant_acceleration(
    autoload_env: Callable[[str | None], None], value: str, loaded: bool
) -> None:
    # Only "", "0", "false" and "no" (any case) leave autoloading on.
    autoload_env(value)
    assert plugins.autoload_enabled() is loaded
    assert plugins.get_plugin_manager().has_plugin(ENTRY_POINT) is loaded
    assert ("constant_acceleration" in registry.names("predictor")) is loaded
    assert "constant_velocity" in registry.names("predictor")


def test_run_episode_with_constant_acceleration(
    autoloaded: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[int] = []
    predict = ConstantAccelerationPredictor.predict

    def spy(self: ConstantAccelerationPredictor, history: np.ndarray, *args: float) -> np.ndarray:
        calls.append(len(history))
        return predict(self, history, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(ConstantAccelerationPredictor, "predict", spy)
    result = vpi_marl.run_episode(predictor="constant_acceleration", vehicle="oac", seed=0)
    metrics = result.metrics
    assert metrics["predictor_layer"] == "constant_acceleration"
    assert metrics["steps"] > 0
    assert math.isfinite(metrics["min_distance"])
    assert calls, "OAC never asked for a prediction"
    assert calls[0] == 1  # the first step sees a single observed state
    assert calls == sorted(calls)


def test_parallel_env_with_constant_acceleration(autoloaded: None) -> None:
    env = crossing_v0.parallel_env(predictor="constant_acceleration")
    try:
        assert isinstance(env.layers.predictor, ConstantAccelerationPredictor)
        observations, _ = env.reset(seed=0)
        for _ in range(5):
            if not env.agents:
                break
            spaces = {agent: env.action_space(agent) for agent in env.agents}
            actions = {agent: (s.low + s.high) / 2 for agent, s in spaces.items()}
            observations, *_ = env.step(actions)
        assert all(np.isfinite(obs).all() for obs in observations.values())
    finally:
        env.close()


# -- settings through specs: env, run_episode, the command line -------------------------
def test_a_spec_with_settings_reaches_the_layer(autoloaded: None) -> None:
    spec = LayerSpec.of("predictor", {"type": "constant_acceleration", "max_accel": 0.5})
    assert spec.label == "constant_acceleration(max_accel=0.5)"
    assert spec.as_config() == {"type": "constant_acceleration", "max_accel": 0.5}
    assert spec.settings() == ConstantAccelerationSettings(max_accel=0.5)
    assert spec.build(make_params("paper")).max_accel == 0.5
    assert (
        LayerSpec.of("predictor", "constant_acceleration").build(make_params("paper")).max_accel
        == 1.5
    )
    layers = build_layers(make_params("paper"), predictor=spec.as_config())
    assert layers.predictor.max_accel == 0.5
    assert layers.names["predictor"] == "constant_acceleration(max_accel=0.5)"
    env = crossing_v0.parallel_env(predictor={"type": "constant_acceleration", "max_accel": 0.5})
    assert env.layers.predictor.max_accel == 0.5
    env.close()


def test_the_setting_changes_the_episode(autoloaded: None) -> None:
    def episode(max_accel: float) -> dict[str, object]:
        spec = {"type": "constant_acceleration", "max_accel": max_accel}
        return vpi_marl.run_episode(predictor=spec, vehicle="mpc", seed=0).metrics

    zero, default = episode(0.0), episode(1.5)
    constant_velocity = vpi_marl.run_episode(predictor="constant_velocity", vehicle="mpc", seed=0)
    assert zero["predictor_layer"] == "constant_acceleration(max_accel=0.0)"
    # No acceleration: the constant-velocity episode, exactly.
    drop = ("predictor_layer",)
    assert {k: v for k, v in zero.items() if k not in drop} == {
        k: v for k, v in constant_velocity.metrics.items() if k not in drop
    }
    assert default["mean_speed"] != zero["mean_speed"]


def test_keeps_the_contract_by_spec(autoloaded: None) -> None:
    check_predictor({"type": "constant_acceleration", "max_accel": 0.5}, "reference", episodes=2)


def test_the_command_line_form(autoloaded: None) -> None:
    text = "constant_acceleration:max_accel=0.5"
    assert parse_spec_text("predictor", text) == {"type": "constant_acceleration", "max_accel": 0.5}
    assert (
        LayerSpec.of("predictor", parse_spec_text("predictor", text))
        .build(make_params("paper"))
        .max_accel
        == 0.5
    )


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        (
            {"type": "constant_acceleration", "max_accel": -1.0},
            r"predictor 'constant_acceleration': max_accel = -1.0: must be >= 0 \[m/s\^2\]",
        ),
        (
            {"type": "constant_acceleration", "max_accel": "fast"},
            r"predictor 'constant_acceleration': max_accel = 'fast': expected a finite number",
        ),
        (
            {"type": "constant_acceleration", "max_acel": 0.5},
            r"predictor 'constant_acceleration': unknown setting\(s\) \['max_acel'\] "
            r"\('max_acel': did you mean 'max_accel'\?\); valid settings: max_accel "
            r"\[m/s\^2\] \(default 1.5\)",
        ),
        ({"max_accel": 0.5}, r"a spec mapping needs 'type'"),
        ("constant_acceleratio", r"predictor = 'constant_acceleratio' is not registered"),
    ],
)
def test_bad_settings_are_clear_errors(autoloaded: None, spec: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        LayerSpec.of("predictor", spec)
    with pytest.raises(ValueError, match=message):  # before anything runs
        crossing_v0.parallel_env(predictor=spec)


def test_runs_in_the_batched_engine_through_the_adapter(autoloaded: None) -> None:
    # No batched form: the batched engine runs one copy per episode (with a one-time
    # notice, tested in the core) and gives the single engine's episodes.
    from vpi_marl.batched.adapter import PerEpisodeAdapterWarning
    from vpi_marl.testing import check_batched_form

    assert not hasattr(ConstantAccelerationPredictor, "batched")
    check_batched_form("predictor", {"type": "constant_acceleration", "max_accel": 0.5}, atol=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PerEpisodeAdapterWarning)
        env = crossing_v0.batched_env(
            3, predictor="constant_acceleration", pedestrian="social_force", vehicle="learned"
        )
    observations, _ = env.reset(seed=0)
    assert observations["vehicle"].shape == (3, 11)
