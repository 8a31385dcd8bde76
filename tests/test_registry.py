"""Registering a layer with its settings class, and building it from a spec."""

import types
import warnings
from dataclasses import dataclass

import numpy as np
import pytest

from tests.broken_plugins import registered
from vpi_marl import hookimpl, plugins, registry, run_episode
from vpi_marl.params import Params, make_params
from vpi_marl.settings import REQUIRED, Settings, check_declaration, setting
from vpi_marl.specs import LayerSpec


@dataclass(frozen=True)
class DriftSettings(Settings):
    """How far the predicted pedestrian drifts."""

    drift: float = setting(0.5, "m/s", "lateral drift added to the observed velocity", ge=0.0)


class DriftingPredictor:
    """Constant velocity with a lateral drift (a layer with settings)."""

    def __init__(self, params: Params, settings: DriftSettings) -> None:
        self.params, self.settings = params, settings

    def reset(self) -> None:
        pass

    def predict(self, history, horizon, dt):
        now = history[-1].copy()
        now[3] += self.settings.drift
        steps = np.arange(1, horizon + 1)[:, None] * dt
        return np.hstack([now[:2] + steps * now[2:], np.tile(now[2:], (horizon, 1))])


@dataclass(frozen=True)
class NeedsFile(Settings):
    """A setting without a default."""

    path: str = setting(REQUIRED, "-", "a file")


@hookimpl
def register_predictors(register):
    register("test_drifting", DriftingPredictor, settings=DriftSettings)
    register("test_needs_file", DriftingPredictor, settings=NeedsFile)


@pytest.fixture
def drifting():
    plugins.reset_plugins()
    name = plugins.register_plugin(
        types.SimpleNamespace(register_predictors=register_predictors), name="drifting"
    )
    try:
        yield
    finally:
        plugins.unregister_plugin(name)
        plugins.reset_plugins()


def test_a_layer_registered_with_settings_is_built_with_them(drifting):
    entry = registry.resolve("predictor", "test_drifting")
    assert entry.settings is DriftSettings and entry.required_settings == ()
    default = entry.build(make_params())
    assert isinstance(default.params, Params) and default.settings == DriftSettings()
    spec = LayerSpec.of("predictor", {"type": "test_drifting", "drift": 1.2})
    assert spec.build(make_params()).settings.drift == 1.2
    result = run_episode(predictor={"type": "test_drifting", "drift": 1.2}, seed=0)
    assert result.metrics["predictor_layer"] == "test_drifting(drift=1.2)"
    with pytest.raises(ValueError, match=r"predictor 'test_drifting': drift = -1: must be >= 0"):
        run_episode(predictor={"type": "test_drifting", "drift": -1}, seed=0)


def test_settings_change_what_the_layer_does(drifting):
    options = {"d_front": 26.5, "vehicle_speed": 8.0, "gap_threshold": 100.0}
    still = run_episode(
        vehicle="oac", predictor={"type": "test_drifting", "drift": 0.0}, options=options
    )
    drifting_fast = run_episode(
        vehicle="oac", predictor={"type": "test_drifting", "drift": 3.0}, options=options
    )
    assert still.metrics["min_vehicle_speed"] != drifting_fast.metrics["min_vehicle_speed"]


def test_a_layer_with_a_required_setting_cannot_be_built_by_name(drifting):
    entry = registry.resolve("predictor", "test_needs_file")
    assert entry.required_settings == ("path",)
    with pytest.raises(ValueError, match=r"cannot be built without its setting\(s\) \['path'\]"):
        registry.takes_actions("predictor", "test_needs_file")
    with pytest.raises(ValueError, match="predictor 'test_needs_file': path is required"):
        LayerSpec.of("predictor", "test_needs_file")
    assert LayerSpec.of("predictor", {"type": "test_needs_file", "path": "x"}).label


def test_a_settings_class_that_is_not_settings_is_the_plugins_failure():
    @hookimpl
    def register_bad(register):
        register("test_bad_settings", DriftingPredictor, settings=dict)

    plugins.reset_plugins()
    name = plugins.register_plugin(
        types.SimpleNamespace(register_predictors=register_bad), name="bad_settings"
    )
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert "test_bad_settings" not in registry.names("predictor")
        assert any("must be a vpi_marl.settings.Settings" in str(w.message) for w in caught)
        (failure,) = [f for f in registry.failed_plugins() if f.plugin == "bad_settings"]
        assert "settings must be a vpi_marl.settings.Settings dataclass" in failure.error
    finally:
        plugins.unregister_plugin(name)
        plugins.reset_plugins()


def test_a_settings_field_without_a_unit_and_a_doc_is_the_plugins_failure():
    @dataclass(frozen=True)
    class Bare(Settings):
        """A field declared without setting()."""

        sigma: float = 1.0

    @hookimpl
    def register_bare(register):
        register("test_bare_settings", DriftingPredictor, settings=Bare)

    plugins.reset_plugins()
    name = plugins.register_plugin(
        types.SimpleNamespace(register_predictors=register_bare), name="bare_settings"
    )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            assert "test_bare_settings" not in registry.names("predictor")
        (failure,) = [f for f in registry.failed_plugins() if f.plugin == "bare_settings"]
        assert failure.kind == "predictor"
        assert "field(s) ['sigma'] must be declared with vpi_marl.settings.setting(" in (
            failure.error
        )
    finally:
        plugins.unregister_plugin(name)
        plugins.reset_plugins()


@dataclass(frozen=True)
class ListSetting(Settings):
    gains: list[float] = setting((1.0,), "-", "gains")  # noqa: RUF009 (the unsupported type)


@dataclass(frozen=True)
class DictSetting(Settings):
    table: dict = setting(None, "-", "a table")  # noqa: RUF009 (the unsupported type)


@dataclass(frozen=True)
class TextTuple(Settings):
    modes: tuple[str, ...] = setting(("a",), "-", "modes")


@dataclass(frozen=True)
class TextOrInt(Settings):
    mode: str | int = setting("a", "-", "a mode")


@dataclass(frozen=True)
class DefaultOutOfRange(Settings):
    max_accel: float = setting(-1.0, "m/s^2", "the bound", ge=0.0)


@dataclass(frozen=True)
class DefaultOfTheWrongType(Settings):
    max_accel: float = setting("fast", "m/s^2", "the bound")


@dataclass(frozen=True)
class DefaultNotAChoice(Settings):
    order: int = setting(3, "-", "the order", choices=(1, 2))


@pytest.mark.parametrize(
    ("settings", "reported"),
    [
        (ListSetting, "field 'gains': type list[float] is not supported; supported: bool, int"),
        (DictSetting, "field 'table': type dict is not supported"),
        (TextTuple, "field 'modes': type tuple[str, ...] is not supported"),
        (TextOrInt, "field 'mode': type str | int is not supported"),
        (
            DefaultOutOfRange,
            "field 'max_accel': the default -1.0 is not allowed by the field (max_accel = "
            "-1.0: must be >= 0 [m/s^2]); allowed: a finite number, >= 0",
        ),
        (
            DefaultOfTheWrongType,
            "field 'max_accel': the default 'fast' is not allowed by the field (max_accel = "
            "'fast': expected a finite number [m/s^2]); allowed: a finite number",
        ),
        (DefaultNotAChoice, "field 'order': the default 3 is not allowed"),
    ],
    ids=lambda value: value.__name__ if isinstance(value, type) else "",
)
def test_a_bad_settings_declaration_is_the_plugins_failure_at_registration(settings, reported):
    layer = ("predictor", "test_badly_declared", DriftingPredictor, settings)
    with registered("badly_declared", layer):
        with pytest.warns(RuntimeWarning, match="'badly_declared'"):
            assert "test_badly_declared" not in registry.names("predictor")
        (failure,) = registry.failed_plugins()
    assert (failure.plugin, failure.kind) == ("badly_declared", "predictor")
    prefix = "register_predictors: TypeError: predictor 'test_badly_declared': settings "
    assert failure.error.startswith(prefix + f"{settings.__name__} {reported}")


def test_every_built_in_settings_declaration_is_allowed():
    check_declaration(Params)
    declared = [e.settings for es in registry.layers().values() for e in es.values()]
    for settings in filter(None, declared):
        check_declaration(settings)
