"""The plugin manager: built-in layers first, then the ``vpi_marl`` entry points.

Built-in layers are plugins like any third party's (:data:`DEFAULT_PLUGINS`). Entry
points in the group ``vpi_marl`` are loaded once, lazily; one that fails to import, or
whose name is already taken, is reported (with its distribution's name) in
:func:`load_failures` and a ``RuntimeWarning``, and the rest still load. Set
``VPI_MARL_DISABLE_PLUGIN_AUTOLOAD=1`` to skip entry points, for tests and reproducible
runs; :func:`reset_plugins` rebuilds everything on next use.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import warnings
from dataclasses import dataclass, field

import pluggy

from vpi_marl import hookspecs

ENTRY_POINT_GROUP = "vpi_marl"
DISABLE_AUTOLOAD_ENV = "VPI_MARL_DISABLE_PLUGIN_AUTOLOAD"

#: Modules whose hook implementations provide the built-in layers.
DEFAULT_PLUGINS: tuple[str, ...] = (
    "vpi_marl.layers.constant_velocity",
    "vpi_marl.layers.kalman",
    "vpi_marl.layers.time_gap",
    "vpi_marl.layers.social_force",
    "vpi_marl.layers.controllers",
    "vpi_marl.layers.mpc",
    "vpi_marl.layers.idm",
    "vpi_marl.layers.learned",
    "vpi_marl.layers.pedestrian_motion",
    "vpi_marl.layers.vehicle_motion",
    "vpi_marl.layers.scenarios",
    "vpi_marl.crowd.scenario",
    "vpi_marl.layers.ncap_target",
    "vpi_marl.ncap.scenarios",
    "vpi_marl.policies",
    "vpi_marl.crowd.policy",
)

BUILTIN_DISTRIBUTION = "vpi-marl"
RUNTIME_DISTRIBUTION = "<runtime>"


@dataclass(frozen=True)
class PluginFailure:
    """A plugin that did not load, one of whose registrations failed, or an uncalled hook.

    ``kind`` is the layer kind whose registration failed (its layers of that kind were
    dropped); None for the others. ``consequence`` says what a failure without a kind
    cost, None for a plugin that did not load at all.
    """

    plugin: str
    distribution: str
    error: str
    kind: str | None = None
    consequence: str | None = None


@dataclass
class _PluginState:
    manager: pluggy.PluginManager
    distribution_of: dict[str, str] = field(default_factory=dict)
    load_failures: list[PluginFailure] = field(default_factory=list)
    warned: set[PluginFailure] = field(default_factory=set)


_state: _PluginState | None = None
_generation = 0


def autoload_enabled() -> bool:
    """False when ``VPI_MARL_DISABLE_PLUGIN_AUTOLOAD`` is set to anything but 0/false/no."""
    value = os.environ.get(DISABLE_AUTOLOAD_ENV, "").strip().lower()
    return value in ("", "0", "false", "no")


def _get_state() -> _PluginState:
    global _state
    if _state is None:
        manager = pluggy.PluginManager(hookspecs.PROJECT_NAME)
        manager.add_hookspecs(hookspecs.HookSpecs)
        state = _PluginState(manager)
        for module_name in DEFAULT_PLUGINS:
            manager.register(importlib.import_module(module_name), name=module_name)
            state.distribution_of[module_name] = BUILTIN_DISTRIBUTION
        if autoload_enabled():
            _load_entry_points(state)
        _state = state
    return _state


def _load_entry_points(state: _PluginState) -> None:
    for entry_point in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        dist = entry_point.dist.name if entry_point.dist is not None else "<unknown>"
        try:
            if state.manager.has_plugin(entry_point.name):
                owner = state.distribution_of.get(entry_point.name, RUNTIME_DISTRIBUTION)
                raise ValueError(f"the plugin name is already taken by {owner!r}")
            state.manager.register(entry_point.load(), name=entry_point.name)
        except Exception as error:  # a broken plugin must not take the others down
            failure = PluginFailure(entry_point.name, dist, f"{type(error).__name__}: {error}")
            state.load_failures.append(failure)
            _warn(state, failure, "it was not loaded")
            continue
        state.distribution_of[entry_point.name] = dist


def _warn(state: _PluginState, failure: PluginFailure, consequence: str) -> None:
    if failure in state.warned:
        return
    state.warned.add(failure)
    warnings.warn(
        f"vpi_marl plugin {failure.plugin!r} from distribution {failure.distribution!r} "
        f"failed ({failure.error}); {consequence}",
        RuntimeWarning,
        stacklevel=2,
    )


def warn_failure(failure: PluginFailure, consequence: str) -> None:
    """Warn about ``failure`` once for the current plugin manager."""
    _warn(_get_state(), failure, consequence)


def get_plugin_manager() -> pluggy.PluginManager:
    """The process-wide plugin manager, created and loaded on first use."""
    return _get_state().manager


def generation() -> int:
    """A counter that changes whenever plugins are registered, unregistered or reset."""
    return _generation


def load_failures() -> list[PluginFailure]:
    """Entry points that failed to load, in order.

    Failures of individual registrations are in :func:`vpi_marl.registry.failed_plugins`.
    """
    return list(_get_state().load_failures)


def distribution_of(plugin_name: str) -> str:
    """The distribution that provided a plugin; ``"<runtime>"`` if registered in code."""
    return _get_state().distribution_of.get(plugin_name, RUNTIME_DISTRIBUTION)


def register_plugin(plugin: object, name: str | None = None) -> str:
    """Register a plugin object or module at run time; returns its name."""
    global _generation
    registered = get_plugin_manager().register(plugin, name=name)
    if registered is None:
        raise ValueError(f"plugin {name or plugin!r} is already registered")
    _generation += 1
    return registered


def unregister_plugin(name: str) -> None:
    """Unregister a plugin registered with :func:`register_plugin`."""
    global _generation
    state = _get_state()
    if state.manager.unregister(name=name) is None:
        raise ValueError(f"no plugin named {name!r} is registered")
    state.distribution_of.pop(name, None)
    _generation += 1


def reset_plugins() -> None:
    """Forget the manager and every plugin; the next use loads them again.

    For tests, and after installing a plugin distribution in a running process.
    """
    global _state, _generation
    _state = None
    _generation += 1
