"""The host side of the plugin system: the plugin manager, the registry and the CLI listing.

Every test here starts and ends with :func:`vpi_marl.plugins.reset_plugins` (an autouse
fixture), every test that registers a plugin unregisters it again, and every test that
fakes entry points or sets ``VPI_MARL_DISABLE_PLUGIN_AUTOLOAD`` does so through
``monkeypatch``, so the other tests see the real manager, with the built-in layers (and,
where autoloading is on, the installed example plugin). Only the public API of
:mod:`vpi_marl.plugins` and :mod:`vpi_marl.registry` is used.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import re
import subprocess
import sys
import types
import warnings
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

import vpi_marl
from vpi_marl import crossing_v0, hookimpl, plugins, registry
from vpi_marl.cli import main
from vpi_marl.cli.demo import built_in_controllers
from vpi_marl.experiments.config import ExperimentConfig, controller_conditions
from vpi_marl.hookspecs import HOOK_OF_KIND
from vpi_marl.kinds import DEFAULT_LAYERS
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.params import Params, make_params
from vpi_marl.simulation import build_layers

#: Every built-in layer: (kind, name) -> the DEFAULT_PLUGINS module that registers it.
BUILTIN_LAYERS: dict[tuple[str, str], str] = {
    ("predictor", "constant_velocity"): "vpi_marl.layers.constant_velocity",
    ("predictor", "kalman"): "vpi_marl.layers.kalman",
    ("gap_estimator", "time_gap"): "vpi_marl.layers.time_gap",
    ("pedestrian", "social_force"): "vpi_marl.layers.social_force",
    ("pedestrian", "learned"): "vpi_marl.layers.learned",
    ("pedestrian", "policy"): "vpi_marl.policies",
    ("pedestrian", "ppo"): "vpi_marl.policies",
    ("vehicle", "vkc"): "vpi_marl.layers.controllers",
    ("vehicle", "oac"): "vpi_marl.layers.controllers",
    ("vehicle", "mpc"): "vpi_marl.layers.mpc",
    ("vehicle", "idm"): "vpi_marl.layers.idm",
    ("vehicle", "learned"): "vpi_marl.layers.learned",
    ("vehicle", "policy"): "vpi_marl.policies",
    ("vehicle", "ppo"): "vpi_marl.policies",
    ("pedestrian", "crowd_policy"): "vpi_marl.crowd.policy",
    ("vehicle", "crowd_policy"): "vpi_marl.crowd.policy",
    ("pedestrian_dynamics", "point_mass"): "vpi_marl.layers.pedestrian_motion",
    ("vehicle_dynamics", "longitudinal"): "vpi_marl.layers.vehicle_motion",
    ("gap_estimator", "learned"): "vpi_marl.layers.learned",
    ("predictor", "learned"): "vpi_marl.layers.learned",
    ("pedestrian_dynamics", "learned"): "vpi_marl.layers.learned",
    ("vehicle_dynamics", "learned"): "vpi_marl.layers.learned",
    ("scenario", "paper_crossing"): "vpi_marl.layers.scenarios",
    ("pedestrian", "ncap_target"): "vpi_marl.layers.ncap_target",
    ("scenario", "ncap_cpna_25"): "vpi_marl.ncap.scenarios",
    ("scenario", "ncap_cpna_50"): "vpi_marl.ncap.scenarios",
    ("scenario", "ncap_cpna_75"): "vpi_marl.ncap.scenarios",
    ("scenario", "ncap_cpfa_50"): "vpi_marl.ncap.scenarios",
    ("scenario", "ncap_cpnco_50"): "vpi_marl.ncap.scenarios",
    ("scenario", "ncap_cpla_50"): "vpi_marl.ncap.scenarios",
    ("scenario", "crowd_crossing"): "vpi_marl.crowd.scenario",
}

EXAMPLE_LAYER = "constant_acceleration"
EXAMPLE_DISTRIBUTION = "vpi-marl-example-predictor"


# -- helpers ---------------------------------------------------------------------------
class StandingStillPredictor:
    """A third-party predictor: the pedestrian stays where it is now."""

    def __init__(self, params: Params) -> None:
        self.params = params
        self.calls = 0
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        self.calls += 1
        out = np.repeat(history[-1:], horizon, axis=0)
        out[:, 2:] = 0.0
        return out


def _hook(*layers: tuple[str, Any], error: Exception | None = None) -> Callable[..., None]:
    """A hook implementation that registers ``layers`` in order, then raises ``error``."""

    @hookimpl
    def hook(register: Callable[..., None]) -> None:
        for name, factory in layers:
            register(name, factory)
        if error is not None:
            raise error

    return hook


def _plugin(**hooks: Any) -> types.SimpleNamespace:
    """A plugin object: ``kind=hook`` for each layer kind it provides."""
    return types.SimpleNamespace(**{HOOK_OF_KIND[kind]: hook for kind, hook in hooks.items()})


@pytest.fixture
def add_plugin() -> Iterator[Callable[[str, object], str]]:
    """Register plugins at run time; every one is unregistered at teardown."""
    registered: list[tuple[str, object]] = []  # keeps the objects alive until teardown

    def add(name: str, plugin: object) -> str:
        registered.append((plugin_name := plugins.register_plugin(plugin, name=name), plugin))
        return plugin_name

    try:
        yield add
    finally:
        manager = plugins.get_plugin_manager()
        for name, _ in reversed(registered):
            if manager.has_plugin(name):
                plugins.unregister_plugin(name)


@pytest.fixture(autouse=True)
def fresh_plugins() -> Iterator[None]:
    """Each test gets a new plugin manager; the next user gets a new one again.

    ``reset_plugins()`` is lazy: the manager is rebuilt on next use, so a test's
    ``monkeypatch`` (undone before this teardown) is gone by then. The registry is
    collected once up front, so a failure a previous test left in the last collection
    does not count as already warned about.
    """
    plugins.reset_plugins()
    try:
        registry.layers()
        yield
    finally:
        plugins.reset_plugins()


def _assert_builtins_intact() -> None:
    for (kind, name), module in BUILTIN_LAYERS.items():
        entry = registry.resolve(kind, name)
        assert (entry.plugin, entry.distribution) == (module, plugins.BUILTIN_DISTRIBUTION)


# -- a third-party layer registered at run time ----------------------------------------
def test_runtime_predictor_is_resolvable_usable_and_removable(
    add_plugin: Callable[[str, object], str],
) -> None:
    built: list[StandingStillPredictor] = []

    def factory(params: Params) -> StandingStillPredictor:
        built.append(StandingStillPredictor(params))
        return built[-1]

    name = "standing_still"
    assert name not in registry.names("predictor")
    plugin_name = add_plugin("third_party_predictor", _plugin(predictor=_hook((name, factory))))
    assert plugin_name == "third_party_predictor"

    entry = registry.resolve("predictor", name)
    assert entry.factory is factory
    assert (entry.kind, entry.name, entry.plugin) == ("predictor", name, plugin_name)
    assert entry.distribution == "<runtime>"
    assert name in registry.names("predictor")
    _assert_builtins_intact()

    # run_episode builds it with the resolved Params and asks it for predictions (OAC).
    result = vpi_marl.run_episode(predictor=name, vehicle="oac", seed=0)
    assert result.metrics["predictor_layer"] == name
    assert len(built) == 1
    assert isinstance(built[0].params, Params)
    assert built[0].resets == 1
    assert built[0].calls > 0

    # The environment builds it too; the learned vehicle observes its prediction.
    env = crossing_v0.parallel_env(predictor=name)
    try:
        assert env.layers.predictor is built[1]
        assert env.layers.names["predictor"] == name
        env.reset(seed=0)
        assert built[1].calls > 0
    finally:
        env.close()

    plugins.unregister_plugin(plugin_name)
    assert name not in registry.names("predictor")
    with pytest.raises(ValueError, match=rf"predictor = '{name}' is not registered"):
        registry.resolve("predictor", name)
    with pytest.raises(ValueError, match=name):
        vpi_marl.run_episode(predictor=name, seed=0)
    with pytest.raises(ValueError, match=name):
        crossing_v0.parallel_env(predictor=name)
    assert plugins.distribution_of(plugin_name) == "<runtime>"
    _assert_builtins_intact()


def test_registering_a_plugin_twice_or_unregistering_an_unknown_one_fails(
    add_plugin: Callable[[str, object], str],
) -> None:
    plugin = _plugin(predictor=_hook(("twice_predictor", StandingStillPredictor)))
    add_plugin("twice_plugin", plugin)
    with pytest.raises(ValueError):
        plugins.register_plugin(_plugin(), name="twice_plugin")
    with pytest.raises(ValueError, match="no plugin named 'never_registered'"):
        plugins.unregister_plugin("never_registered")


# -- the built-ins are plugins like any other ------------------------------------------
@pytest.mark.parametrize("module_name", plugins.DEFAULT_PLUGINS)
def test_builtin_modules_are_registered_plugins(module_name: str) -> None:
    manager = plugins.get_plugin_manager()
    module = importlib.import_module(module_name)
    assert manager.get_plugin(module_name) is module
    assert plugins.distribution_of(module_name) == plugins.BUILTIN_DISTRIBUTION == "vpi-marl"
    provided = {key for key, owner in BUILTIN_LAYERS.items() if owner == module_name}
    assert provided, f"{module_name} provides no layer"
    for kind in {kind for kind, _ in provided}:
        hook_name = HOOK_OF_KIND[kind]
        # Through the same hook a third party implements...
        assert module in [impl.plugin for impl in getattr(manager.hook, hook_name).get_hookimpls()]
        # ...and that hook registers exactly these names.
        seen: list[str] = []
        getattr(module, hook_name)(
            register=lambda name, factory, settings=None, seen=seen: seen.append(name)
        )
        assert sorted(seen) == sorted(name for k, name in provided if k == kind)


def test_builtin_layers_come_from_the_default_plugins() -> None:
    builtin = {
        (entry.kind, entry.name): entry.plugin
        for entries in registry.layers().values()
        for entry in entries.values()
        if entry.distribution == plugins.BUILTIN_DISTRIBUTION
    }
    assert builtin == BUILTIN_LAYERS
    assert set(BUILTIN_LAYERS.values()) == set(plugins.DEFAULT_PLUGINS)
    for kind, name in DEFAULT_LAYERS.items():
        assert (kind, name) in BUILTIN_LAYERS
    assert registry.resolve("predictor", "constant_velocity").factory is ConstantVelocityPredictor


# -- unknown names -----------------------------------------------------------------------
@pytest.mark.parametrize("kind", registry.LAYER_KINDS)
def test_unknown_name_lists_the_registered_names_of_its_kind(kind: str) -> None:
    registered = registry.names(kind)
    assert registered
    with pytest.raises(ValueError) as info:
        registry.resolve(kind, "no_such_layer")
    message = str(info.value)
    assert f"{kind} = 'no_such_layer' is not registered" in message
    assert str(registered) in message
    for name in registered:
        assert repr(name) in message
    # The same message from everything that builds layers by name.
    with pytest.raises(ValueError, match="registered: " + str(registered).replace("[", r"\[")):
        build_layers(make_params("paper"), **{kind: "no_such_layer"})
    with pytest.raises(ValueError, match="is not registered"):
        unknown: dict[str, Any] = {kind: "no_such_layer"}
        vpi_marl.run_episode(seed=0, **unknown)


def test_unknown_kind_lists_the_kinds() -> None:
    with pytest.raises(ValueError) as info:
        registry.resolve("no_such_kind", "constant_velocity")
    for kind in registry.LAYER_KINDS:
        assert repr(kind) in str(info.value)


# -- broken plugins ----------------------------------------------------------------------
def _builtin_names(kind: str) -> list[str]:
    """The names of the built-in layers of ``kind``, sorted."""
    return sorted(
        name
        for name, entry in registry.layers()[kind].items()
        if entry.distribution == plugins.BUILTIN_DISTRIBUTION
    )


def test_duplicate_name_keeps_the_first_registration(
    add_plugin: Callable[[str, object], str],
) -> None:
    def first_factory(params: Params) -> StandingStillPredictor:
        return StandingStillPredictor(params)

    def second_factory(params: Params) -> StandingStillPredictor:
        return StandingStillPredictor(params)

    add_plugin("first_dup_plugin", _plugin(predictor=_hook(("shared_predictor", first_factory))))
    assert registry.resolve("predictor", "shared_predictor").factory is first_factory
    add_plugin("second_dup_plugin", _plugin(predictor=_hook(("shared_predictor", second_factory))))
    with pytest.warns(RuntimeWarning, match="'second_dup_plugin'"):
        entry = registry.resolve("predictor", "shared_predictor")
    assert (entry.factory, entry.plugin) == (first_factory, "first_dup_plugin")

    failures = registry.failed_plugins()
    assert [f.plugin for f in failures] == ["second_dup_plugin"]
    assert failures[0].distribution == "<runtime>"
    assert "shared_predictor" in failures[0].error
    assert "first_dup_plugin" in failures[0].error
    _assert_builtins_intact()

    # Once the first is gone, the second one's registration is no longer a failure.
    plugins.unregister_plugin("first_dup_plugin")
    entry = registry.resolve("predictor", "shared_predictor")
    assert (entry.factory, entry.plugin) == (second_factory, "second_dup_plugin")
    assert registry.failed_plugins() == []


def test_duplicate_of_a_builtin_name_keeps_the_builtin(
    add_plugin: Callable[[str, object], str],
) -> None:
    shadow = _plugin(
        predictor=_hook(("constant_velocity", StandingStillPredictor)),
        vehicle=_hook(("oac", StandingStillPredictor)),
    )
    add_plugin("shadowing_plugin", shadow)
    with pytest.warns(RuntimeWarning, match="'shadowing_plugin'") as record:
        registry.layers()
    assert len([w for w in record if "shadowing_plugin" in str(w.message)]) == 2
    _assert_builtins_intact()
    assert registry.resolve("predictor", "constant_velocity").factory is ConstantVelocityPredictor
    failures = registry.failed_plugins()
    assert [f.plugin for f in failures] == ["shadowing_plugin", "shadowing_plugin"]
    assert any("'constant_velocity' is already registered" in f.error for f in failures)
    assert any("'oac' is already registered" in f.error for f in failures)
    assert vpi_marl.run_episode(seed=0).metrics["predictor_layer"] == "constant_velocity"


def test_two_hookimpls_of_one_hook_in_one_plugin_both_register(
    add_plugin: Callable[[str, object], str],
) -> None:
    @hookimpl(specname="register_predictors")
    def first(register: Callable[..., None]) -> None:
        register("first_of_two", StandingStillPredictor)

    @hookimpl(specname="register_predictors")
    def second(register: Callable[..., None]) -> None:
        register("second_of_two", StandingStillPredictor)

    add_plugin("two_impls_plugin", types.SimpleNamespace(first=first, second=second))
    assert {"first_of_two", "second_of_two"} <= set(registry.names("predictor"))
    assert registry.failed_plugins() == []


def test_a_raising_second_hookimpl_drops_the_plugins_layers_of_that_kind(
    add_plugin: Callable[[str, object], str],
) -> None:
    @hookimpl(specname="register_predictors")
    def first(register: Callable[..., None]) -> None:
        register("kept_of_two", StandingStillPredictor)

    @hookimpl(specname="register_predictors")
    def second(register: Callable[..., None]) -> None:
        raise RuntimeError("second")

    add_plugin("raising_second_plugin", types.SimpleNamespace(first=first, second=second))
    with pytest.warns(RuntimeWarning, match="'raising_second_plugin'"):
        assert registry.names("predictor") == _builtin_names("predictor")
    (failure,) = registry.failed_plugins()
    assert (failure.kind, failure.error) == (
        "predictor",
        "register_predictors: RuntimeError: second",
    )


def test_an_unknown_hook_is_reported_with_a_close_match(
    add_plugin: Callable[[str, object], str],
) -> None:
    @hookimpl
    def register_vehicle_controller(register: Callable[..., None]) -> None:  # misspelt
        register("misspelt_vehicle", StandingStillPredictor)

    plugin = types.SimpleNamespace(
        register_vehicle_controller=register_vehicle_controller,
        register_predictors=_hook(("beside_misspelt", StandingStillPredictor)),
    )
    add_plugin("misspelt_plugin", plugin)
    with pytest.warns(RuntimeWarning) as record:
        registry.layers()
    assert [str(w.message) for w in record] == [
        "vpi_marl plugin 'misspelt_plugin' from distribution '<runtime>' failed (unknown "
        "hook(s) ['register_vehicle_controller'] ('register_vehicle_controller': did you "
        "mean 'register_vehicle_controllers'?); valid hooks: "
        + ", ".join(HOOK_OF_KIND.values())
        + "); that hook is never called"
    ]
    (failure,) = registry.failed_plugins()
    assert (failure.plugin, failure.kind) == ("misspelt_plugin", None)
    assert failure.consequence == "that hook is never called"
    # Its other hooks are called.
    assert registry.resolve("predictor", "beside_misspelt").plugin == "misspelt_plugin"
    assert "misspelt_vehicle" not in registry.names("vehicle")


def test_an_optional_unknown_hook_is_not_a_failure(
    add_plugin: Callable[[str, object], str],
) -> None:
    @hookimpl(optionalhook=True)
    def register_future_layers(register: Callable[..., None]) -> None:
        pass

    plugin = types.SimpleNamespace(
        register_future_layers=register_future_layers,
        register_predictors=_hook(("beside_optional", StandingStillPredictor)),
    )
    add_plugin("optional_hook_plugin", plugin)
    assert "beside_optional" in registry.names("predictor")
    assert registry.failed_plugins() == []


def test_a_hook_without_hookimpl_is_reported(add_plugin: Callable[[str, object], str]) -> None:
    def register_vehicle_controllers(register: Callable[..., None]) -> None:
        register("unmarked_vehicle", StandingStillPredictor)

    plugin = types.SimpleNamespace(
        register_vehicle_controllers=register_vehicle_controllers,
        register_predictors=_hook(("beside_unmarked", StandingStillPredictor)),
    )
    add_plugin("unmarked_plugin", plugin)
    with pytest.warns(RuntimeWarning, match="'unmarked_plugin'.*not marked @hookimpl"):
        assert "unmarked_vehicle" not in registry.names("vehicle")
    assert registry.failed_plugins() == [
        plugins.PluginFailure(
            "unmarked_plugin",
            "<runtime>",
            "register_vehicle_controllers is not marked @hookimpl (from vpi_marl import hookimpl)",
            consequence="that function is never called",
        )
    ]
    assert "beside_unmarked" in registry.names("predictor")


def test_a_plugin_that_implements_no_hook_is_reported(
    add_plugin: Callable[[str, object], str],
) -> None:
    def register_vehicle_controller(register: Callable[..., None]) -> None:  # neither
        register("lost_vehicle", StandingStillPredictor)

    add_plugin(
        "hookless_plugin",
        types.SimpleNamespace(register_vehicle_controller=register_vehicle_controller),
    )
    with pytest.warns(RuntimeWarning, match="'hookless_plugin'.*it registers no layers"):
        registry.layers()
    (failure,) = registry.failed_plugins()
    assert failure.plugin == "hookless_plugin"
    assert failure.consequence == "it registers no layers"
    assert "it implements none of the hooks register_gap_estimators, " in failure.error
    assert "without @hookimpl" in failure.error
    _assert_builtins_intact()


@pytest.mark.parametrize("flag", ["trylast", "tryfirst"])
def test_an_ordering_flag_does_not_let_a_plugin_take_a_builtin_name(
    add_plugin: Callable[[str, object], str], flag: str
) -> None:
    # Collection is in registration order, built-ins first, whatever pluggy's call
    # order for the hook (``trylast`` implementations are listed first by pluggy).
    @hookimpl(**{flag: True})
    def register_predictors(register: Callable[..., None]) -> None:
        register("constant_velocity", StandingStillPredictor)
        register("ordered_predictor", StandingStillPredictor)

    add_plugin("ordered_plugin", types.SimpleNamespace(register_predictors=register_predictors))
    with pytest.warns(RuntimeWarning, match="'ordered_plugin'"):
        entry = registry.resolve("predictor", "constant_velocity")
    assert entry.factory is ConstantVelocityPredictor
    assert (entry.plugin, entry.distribution) == ("vpi_marl.layers.constant_velocity", "vpi-marl")
    _assert_builtins_intact()

    assert registry.failed_plugins() == [
        plugins.PluginFailure(
            plugin="ordered_plugin",
            distribution="<runtime>",
            error=(
                "register_predictors: ValueError: predictor 'constant_velocity' is already "
                "registered by plugin 'vpi_marl.layers.constant_velocity' (vpi-marl)"
            ),
            kind="predictor",
        )
    ]
    # The failing hook's other layers of that kind are dropped with it.
    assert registry.names("predictor") == _builtin_names("predictor")
    assert vpi_marl.run_episode(seed=0).metrics["predictor_layer"] == "constant_velocity"


@pytest.mark.parametrize(
    ("layers", "error", "reported"),
    [
        ((), RuntimeError("boom"), "RuntimeError: boom"),
        ((("half_registered_gap", StandingStillPredictor),), KeyError("x"), "KeyError"),
        ((("", StandingStillPredictor),), None, "non-empty string"),
        ((("not_callable_gap", 42),), None, "factory must be callable"),
    ],
    ids=["raises", "raises-after-registering", "empty-name", "not-callable"],
)
def test_a_raising_hook_is_reported_and_the_other_layers_load(
    add_plugin: Callable[[str, object], str],
    layers: tuple[tuple[str, Any], ...],
    error: Exception | None,
    reported: str,
) -> None:
    broken = _plugin(
        predictor=_hook(("healthy_predictor", StandingStillPredictor)),
        gap_estimator=_hook(*layers, error=error),
        vehicle=_hook(("healthy_vehicle", StandingStillPredictor)),
    )
    add_plugin("raising_plugin", broken)
    with pytest.warns(RuntimeWarning, match="'raising_plugin'"):
        gap_names = registry.names("gap_estimator")
    failures = registry.failed_plugins()
    assert len(failures) == 1
    assert failures[0].plugin == "raising_plugin"
    assert failures[0].distribution == "<runtime>"
    assert failures[0].error.startswith("register_gap_estimators: ")
    assert reported in failures[0].error
    # The failing hook registers nothing of its kind; the plugin's layers of the other
    # kinds and every other plugin's layers load.
    assert gap_names == _builtin_names("gap_estimator")
    assert registry.resolve("predictor", "healthy_predictor").plugin == "raising_plugin"
    assert registry.resolve("vehicle", "healthy_vehicle").plugin == "raising_plugin"
    _assert_builtins_intact()
    assert vpi_marl.run_episode(seed=0).metrics["gap_estimator_layer"] == "time_gap"


def test_a_registration_failure_is_warned_once_and_listed_once(
    add_plugin: Callable[[str, object], str],
) -> None:
    add_plugin("once_broken_plugin", _plugin(gap_estimator=_hook(error=RuntimeError("once"))))
    with pytest.warns(RuntimeWarning) as record:
        registry.layers()
    assert [str(w.message) for w in record] == [
        "vpi_marl plugin 'once_broken_plugin' from distribution '<runtime>' failed "
        "(register_gap_estimators: RuntimeError: once); its layers of that kind were dropped"
    ]
    expected = [
        plugins.PluginFailure(
            "once_broken_plugin",
            "<runtime>",
            "register_gap_estimators: RuntimeError: once",
            "gap_estimator",
        )
    ]
    assert registry.failed_plugins() == expected

    # Re-collections (plugins registered and unregistered) neither warn about it again
    # nor pile it up: each collection's list replaces the previous one.
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        for i in range(3):
            name = f"bystander_{i}"
            add_plugin(name, _plugin(predictor=_hook((name, StandingStillPredictor))))
            assert name in registry.names("predictor")
            assert registry.failed_plugins() == expected
        plugins.unregister_plugin("bystander_0")
        assert "bystander_0" not in registry.names("predictor")
        assert registry.failed_plugins() == expected

    # A new, distinct failure is warned about; the known one is not.
    add_plugin("twice_broken_plugin", _plugin(vehicle=_hook(error=RuntimeError("twice"))))
    with pytest.warns(RuntimeWarning) as record:
        failures = registry.failed_plugins()
    assert len(record) == 1
    assert "'twice_broken_plugin'" in str(record[0].message)
    assert [f.plugin for f in failures] == ["once_broken_plugin", "twice_broken_plugin"]

    plugins.unregister_plugin("once_broken_plugin")
    assert [f.plugin for f in registry.failed_plugins()] == ["twice_broken_plugin"]
    plugins.unregister_plugin("twice_broken_plugin")
    assert registry.failed_plugins() == []
    _assert_builtins_intact()


class FakeDistribution:
    def __init__(self, name: str) -> None:
        self.name = name


class FakeEntryPoint:
    """What ``importlib.metadata.entry_points`` yields, as far as the host uses it."""

    def __init__(self, name: str, dist: str | None, load: Callable[[], object]) -> None:
        self.name = name
        self.dist = None if dist is None else FakeDistribution(dist)
        self.group = plugins.ENTRY_POINT_GROUP
        self._load = load

    def load(self) -> object:
        return self._load()


def _install_fake_entry_points(
    mp: pytest.MonkeyPatch, entry_points: list[FakeEntryPoint], disable: str | None = None
) -> None:
    """Make the next ``get_plugin_manager()`` build a new manager from fake entry points.

    ``disable`` is the value of ``VPI_MARL_DISABLE_PLUGIN_AUTOLOAD`` (None: unset). ``mp``
    undoes the patches; ``reset_plugins()`` after that brings the real manager back.
    """
    real = importlib.metadata.entry_points

    def fake(**kwargs: Any) -> Any:
        if kwargs.get("group") != plugins.ENTRY_POINT_GROUP:
            return real(**kwargs)
        return list(entry_points)

    mp.setattr(importlib.metadata, "entry_points", fake)
    if disable is None:
        mp.delenv(plugins.DISABLE_AUTOLOAD_ENV, raising=False)
    else:
        mp.setenv(plugins.DISABLE_AUTOLOAD_ENV, disable)
    plugins.reset_plugins()


def test_an_entry_point_that_fails_to_import_is_reported_and_the_rest_load(
    capsys: pytest.CaptureFixture[str],
) -> None:
    real_manager = plugins.get_plugin_manager()
    real_plugins = sorted(name for name, _ in real_manager.list_name_plugin())
    real_names = {kind: registry.names(kind) for kind in registry.LAYER_KINDS}
    real_failures = registry.failed_plugins()
    real_entry_points = importlib.metadata.entry_points

    good = types.ModuleType("fake_good_plugin")
    good.register_predictors = _hook(("good_predictor", StandingStillPredictor))  # type: ignore[attr-defined]

    @hookimpl
    def register_predictors(reg: Callable[..., None]) -> None:  # misnamed argument
        reg("misnamed_predictor", StandingStillPredictor)

    misnamed = types.ModuleType("fake_misnamed_plugin")
    misnamed.register_predictors = register_predictors  # type: ignore[attr-defined]

    # Loads, but one of its hooks takes a built-in name: a registration failure.
    shadow = types.ModuleType("fake_shadow_plugin")
    shadow.register_predictors = _hook(("constant_velocity", StandingStillPredictor))  # type: ignore[attr-defined]
    shadow.register_gap_estimators = _hook(("shadow_gap", StandingStillPredictor))  # type: ignore[attr-defined]

    fakes = [
        FakeEntryPoint(
            "broken_plugin", "broken-dist", lambda: importlib.import_module("vpi_marl_no_such_mod")
        ),
        FakeEntryPoint("good_plugin", "good-dist", lambda: good),
        FakeEntryPoint("shadow_plugin", "shadow-dist", lambda: shadow),
        FakeEntryPoint("misnamed_plugin", "misnamed-dist", lambda: misnamed),
        FakeEntryPoint("orphan_plugin", None, lambda: 1 / 0),
    ]
    with pytest.MonkeyPatch.context() as mp:
        _install_fake_entry_points(mp, fakes)
        assert plugins.autoload_enabled()
        with pytest.warns(RuntimeWarning) as record:
            manager = plugins.get_plugin_manager()
        messages = [str(w.message) for w in record]
        assert len(messages) == 3
        assert "'broken_plugin' from distribution 'broken-dist'" in messages[0]
        assert "'misnamed_plugin' from distribution 'misnamed-dist'" in messages[1]
        assert "'orphan_plugin' from distribution '<unknown>'" in messages[2]
        assert manager is not real_manager

        load_failures = plugins.load_failures()
        assert [(f.plugin, f.distribution) for f in load_failures] == [
            ("broken_plugin", "broken-dist"),
            ("misnamed_plugin", "misnamed-dist"),
            ("orphan_plugin", "<unknown>"),
        ]
        assert load_failures[0].error.startswith("ModuleNotFoundError: ")
        assert "vpi_marl_no_such_mod" in load_failures[0].error
        assert load_failures[1].error.startswith("PluginValidationError: ")
        assert load_failures[2].error.startswith("ZeroDivisionError: ")
        assert not manager.has_plugin("broken_plugin")
        assert not manager.has_plugin("misnamed_plugin")
        assert manager.get_plugin("shadow_plugin") is shadow
        assert plugins.distribution_of("shadow_plugin") == "shadow-dist"

        # The registry lists the load failures, then those of the collection (warned
        # about when it is collected, once).
        with pytest.warns(RuntimeWarning, match="'shadow_plugin' from distribution 'shadow-dist'"):
            failures = registry.failed_plugins()
        assert failures[:3] == load_failures
        assert [(f.plugin, f.distribution) for f in failures[3:]] == [
            ("shadow_plugin", "shadow-dist")
        ]
        assert failures[3].error.startswith("register_predictors: ValueError: ")
        assert "'constant_velocity' is already registered" in failures[3].error
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            assert registry.failed_plugins() == failures
            assert plugins.load_failures() == load_failures

        # The rest load: the good entry point, the shadowing one's other layers and every
        # built-in.
        entry = registry.resolve("predictor", "good_predictor")
        assert (entry.plugin, entry.distribution) == ("good_plugin", "good-dist")
        assert registry.names("predictor") == sorted(
            [*_builtin_names("predictor"), "good_predictor"]
        )
        entry = registry.resolve("gap_estimator", "shadow_gap")
        assert (entry.plugin, entry.distribution) == ("shadow_plugin", "shadow-dist")
        _assert_builtins_intact()
        assert vpi_marl.run_episode(predictor="good_predictor", seed=0).metrics["steps"] > 0

        # `vpi-marl plugins` reports every failure with its distribution, in that order.
        assert main(["plugins"]) == 0
        out = capsys.readouterr().out
        assert "\n\nplugins that failed:\n" in out
        failed = out.split("\n\nplugins that failed:\n", 1)[1]
        # One "  plugin (distribution): error" each; an error may span several lines.
        assert re.findall(r"^  (\S+) \(([^)]*)\): ", failed, flags=re.MULTILINE) == [
            (f.plugin, f.distribution) for f in failures
        ]
        assert "  broken_plugin (broken-dist): not loaded: ModuleNotFoundError" in out
        assert "  orphan_plugin (<unknown>): not loaded: ZeroDivisionError" in out
        assert (
            "  shadow_plugin (shadow-dist): its predictor layers are not registered: "
            "register_predictors: ValueError"
        ) in out

    # With the patches undone, a reset brings the real manager back.
    plugins.reset_plugins()
    assert importlib.metadata.entry_points is real_entry_points
    manager = plugins.get_plugin_manager()
    assert manager is not real_manager
    assert sorted(name for name, _ in manager.list_name_plugin()) == real_plugins
    assert {kind: registry.names(kind) for kind in registry.LAYER_KINDS} == real_names
    assert registry.failed_plugins() == real_failures
    _assert_builtins_intact()


def test_an_entry_point_whose_name_is_taken_is_a_load_failure() -> None:
    loaded: list[str] = []

    def loader(name: str, module: types.ModuleType) -> Callable[[], object]:
        def load() -> object:
            loaded.append(name)
            return module

        return load

    first_twin = types.ModuleType("fake_first_twin")
    first_twin.register_predictors = _hook(("twin_predictor", StandingStillPredictor))  # type: ignore[attr-defined]
    second_twin = types.ModuleType("fake_second_twin")
    second_twin.register_predictors = _hook(("second_twin_predictor", StandingStillPredictor))  # type: ignore[attr-defined]
    squatter = types.ModuleType("fake_squatter")
    squatter.register_predictors = _hook(("squatter_predictor", StandingStillPredictor))  # type: ignore[attr-defined]

    builtin = "vpi_marl.layers.constant_velocity"
    fakes = [
        FakeEntryPoint(builtin, "squatter-dist", loader("squatter", squatter)),
        FakeEntryPoint("twin_plugin", "first-twin-dist", loader("first", first_twin)),
        FakeEntryPoint("twin_plugin", "second-twin-dist", loader("second", second_twin)),
    ]
    with pytest.MonkeyPatch.context() as mp:
        _install_fake_entry_points(mp, fakes)
        with pytest.warns(RuntimeWarning) as record:
            manager = plugins.get_plugin_manager()
        assert len(record) == 2
        assert f"{builtin!r} from distribution 'squatter-dist'" in str(record[0].message)
        assert "'twin_plugin' from distribution 'second-twin-dist'" in str(record[1].message)

        expected = [
            plugins.PluginFailure(
                builtin,
                "squatter-dist",
                "ValueError: the plugin name is already taken by 'vpi-marl'",
            ),
            plugins.PluginFailure(
                "twin_plugin",
                "second-twin-dist",
                "ValueError: the plugin name is already taken by 'first-twin-dist'",
            ),
        ]
        assert plugins.load_failures() == expected
        assert registry.failed_plugins() == expected
        assert loaded == ["first"]  # a taken name is not even imported

        assert manager.get_plugin(builtin) is importlib.import_module(builtin)
        assert plugins.distribution_of(builtin) == plugins.BUILTIN_DISTRIBUTION
        assert manager.get_plugin("twin_plugin") is first_twin
        assert plugins.distribution_of("twin_plugin") == "first-twin-dist"
        assert registry.names("predictor") == sorted(
            [*_builtin_names("predictor"), "twin_predictor"]
        )
        entry = registry.resolve("predictor", "twin_predictor")
        assert (entry.plugin, entry.distribution) == ("twin_plugin", "first-twin-dist")
        _assert_builtins_intact()


# -- VPI_MARL_DISABLE_PLUGIN_AUTOLOAD ----------------------------------------------------
ENABLING_VALUES = [None, "", "0", "false", "FALSE", "No", " no "]
DISABLING_VALUES = ["1", "true", "yes", "on", "False!", "2"]


@pytest.mark.parametrize(
    ("value", "enabled"),
    [(value, True) for value in ENABLING_VALUES] + [(value, False) for value in DISABLING_VALUES],
)
def test_autoload_is_disabled_by_any_value_but_empty_0_false_no(
    monkeypatch: pytest.MonkeyPatch, value: str | None, enabled: bool
) -> None:
    good = types.ModuleType("fake_autoloaded_plugin")
    good.register_predictors = _hook(("autoloaded_predictor", StandingStillPredictor))  # type: ignore[attr-defined]
    _install_fake_entry_points(
        monkeypatch, [FakeEntryPoint("autoloaded_plugin", "autoloaded-dist", lambda: good)], value
    )
    assert plugins.autoload_enabled() is enabled
    manager = plugins.get_plugin_manager()
    assert manager.has_plugin("autoloaded_plugin") is enabled
    assert ("autoloaded_predictor" in registry.names("predictor")) is enabled
    assert registry.failed_plugins() == []
    _assert_builtins_intact()


def _run(args: list[str], disable: str | None) -> str:
    env = {k: v for k, v in os.environ.items() if k != plugins.DISABLE_AUTOLOAD_ENV}
    if disable is not None:
        env[plugins.DISABLE_AUTOLOAD_ENV] = disable
    proc = subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, env=env, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def _listed(out: str, kind: str) -> list[str]:
    return [line.split()[1] for line in out.splitlines() if line.split()[:1] == [kind]]


def test_autoload_can_be_disabled_by_the_environment() -> None:
    installed = [
        ep.dist.name
        for ep in importlib.metadata.entry_points(group=plugins.ENTRY_POINT_GROUP)
        if ep.dist is not None
    ]
    assert EXAMPLE_DISTRIBUTION in installed, (
        "the example plugin is not installed: pip install -e plugins/vpi-marl-example-predictor"
    )
    listing = ["-m", "vpi_marl.cli", "plugins"]

    for disable in (None, "0", "False"):
        enabled = _run(listing, disable=disable)
        assert EXAMPLE_LAYER in _listed(enabled, "predictor"), disable
        assert EXAMPLE_DISTRIBUTION in enabled, disable

    for disable in ("1", "yes"):
        disabled = _run(listing, disable=disable)
        assert EXAMPLE_LAYER not in _listed(disabled, "predictor"), disable
        assert "constant_velocity" in _listed(disabled, "predictor"), disable
        assert EXAMPLE_DISTRIBUTION not in disabled, disable

    script = (
        "from vpi_marl import plugins, registry\n"
        "manager = plugins.get_plugin_manager()\n"
        "print(sorted(name for name, _ in manager.list_name_plugin()))\n"
        "print(plugins.autoload_enabled(), registry.failed_plugins())\n"
    )
    assert _run(["-c", script], disable="1").splitlines() == [
        str(sorted(plugins.DEFAULT_PLUGINS)),
        "False []",
    ]


# -- which layers take RL actions -----------------------------------------------------------
def test_takes_actions_judges_built_layers_whatever_the_factory(
    add_plugin: Callable[[str, object], str],
) -> None:
    from vpi_marl.layers.controllers import VelocityKeepingControl
    from vpi_marl.layers.learned import LearnedVehicle

    def learned_by_function(params: Params) -> LearnedVehicle:
        return LearnedVehicle(params)

    def vkc_by_function(params: Params) -> VelocityKeepingControl:
        return VelocityKeepingControl(params)

    @hookimpl
    def register_vehicle_controllers(register: Callable[..., None]) -> None:
        register("learned_fn", learned_by_function)
        register("vkc_fn", vkc_by_function)

    add_plugin("function-factories", _plugin(vehicle=register_vehicle_controllers))
    assert registry.takes_actions("vehicle", "learned")
    assert registry.takes_actions("pedestrian", "learned")
    assert registry.takes_actions("vehicle", "learned_fn")
    assert not registry.takes_actions("vehicle", "vkc_fn")
    assert not registry.takes_actions("vehicle", "mpc")
    assert not registry.takes_actions("pedestrian", "social_force")
    assert "learned_fn" not in built_in_controllers()
    assert "vkc_fn" in built_in_controllers()
    with pytest.raises(
        ValueError, match="condition 'learned_fn': vehicle = 'learned_fn' takes RL actions"
    ):
        ExperimentConfig(conditions=controller_conditions(["learned_fn"])).resolved()
    with pytest.raises(ValueError, match="vehicle = 'nope' is not registered"):
        registry.takes_actions("vehicle", "nope")


def test_takes_actions_agrees_with_the_env_agents() -> None:
    def by_name(kind: str) -> list[str]:
        return [n for n, e in registry.layers()[kind].items() if not e.required_settings]

    for pedestrian in by_name("pedestrian"):
        for vehicle in by_name("vehicle"):
            learned = [
                role
                for role, name in (("pedestrian", pedestrian), ("vehicle", vehicle))
                if registry.takes_actions(role, name)
            ]
            layers = build_layers(make_params(), pedestrian=pedestrian, vehicle=vehicle)
            assert list(layers.learned()) == learned
