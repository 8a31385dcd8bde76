"""The plugin manager: built-in layers first, then the ``vpi_marl`` entry points.

Built-in layers are plugins like any third party's (:data:`DEFAULT_PLUGINS`). Entry
points in the group ``vpi_marl`` are loaded once, lazily; one that fails to import is
reported (with its distribution's name) in :func:`failed_plugins` and a warning, and the
rest still load. Set ``VPI_MARL_DISABLE_PLUGIN_AUTOLOAD=1`` to skip entry points, for
tests and reproducible runs.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import warnings
from dataclasses import dataclass

import pluggy

from vpi_marl import hookspecs

ENTRY_POINT_GROUP = "vpi_marl"
DISABLE_AUTOLOAD_ENV = "VPI_MARL_DISABLE_PLUGIN_AUTOLOAD"

#: Modules whose hook implementations provide the built-in layers.
DEFAULT_PLUGINS: tuple[str, ...] = (
    "vpi_marl.layers.constant_velocity",
    "vpi_marl.layers.time_gap",
    "vpi_marl.layers.social_force",
    "vpi_marl.layers.controllers",
    "vpi_marl.layers.learned",
    "vpi_marl.layers.pedestrian_motion",
    "vpi_marl.layers.vehicle_motion",
)

BUILTIN_DISTRIBUTION = "vpi-marl"


@dataclass(frozen=True)
class PluginFailure:
    """An entry point that could not be loaded or registered."""

    entry_point: str
    distribution: str
    error: str


_manager: pluggy.PluginManager | None = None
_failures: list[PluginFailure] = []
_distribution_of: dict[str, str] = {}


def get_plugin_manager() -> pluggy.PluginManager:
    """The process-wide plugin manager, created and loaded on first use."""
    global _manager
    if _manager is None:
        manager = pluggy.PluginManager(hookspecs.PROJECT_NAME)
        manager.add_hookspecs(hookspecs)
        for module_name in DEFAULT_PLUGINS:
            module = importlib.import_module(module_name)
            manager.register(module, name=module_name)
            _distribution_of[module_name] = BUILTIN_DISTRIBUTION
        if not os.environ.get(DISABLE_AUTOLOAD_ENV):
            _load_entry_points(manager)
        _manager = manager
    return _manager


def _load_entry_points(manager: pluggy.PluginManager) -> None:
    for entry_point in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        dist = entry_point.dist.name if entry_point.dist is not None else "<unknown>"
        if manager.has_plugin(entry_point.name):
            continue
        try:
            plugin = entry_point.load()
            manager.register(plugin, name=entry_point.name)
        except Exception as error:  # a broken plugin must not take the others down
            record_failure(entry_point.name, dist, error)
            continue
        _distribution_of[entry_point.name] = dist


def record_failure(plugin_name: str, distribution: str, error: BaseException) -> None:
    """Remember (and warn about) a plugin that failed to load or register."""
    failure = PluginFailure(plugin_name, distribution, f"{type(error).__name__}: {error}")
    _failures.append(failure)
    warnings.warn(
        f"vpi_marl plugin {plugin_name!r} from distribution {distribution!r} failed to "
        f"load and was skipped: {failure.error}",
        RuntimeWarning,
        stacklevel=3,
    )


def failed_plugins() -> list[PluginFailure]:
    """Plugins that failed to load or register, in the order they failed."""
    get_plugin_manager()
    return list(_failures)


def distribution_of(plugin_name: str) -> str:
    """The distribution that provided a plugin; ``"<runtime>"`` if registered in code."""
    return _distribution_of.get(plugin_name, "<runtime>")


def register_plugin(plugin: object, name: str | None = None) -> str:
    """Register a plugin object or module at run time; returns its name."""
    manager = get_plugin_manager()
    registered = manager.register(plugin, name=name)
    if registered is None:
        raise ValueError(f"plugin {name or plugin!r} is already registered")
    return registered


def unregister_plugin(name: str) -> None:
    """Unregister a plugin registered with :func:`register_plugin`."""
    manager = get_plugin_manager()
    if manager.unregister(name=name) is None:
        raise ValueError(f"no plugin named {name!r} is registered")
    _distribution_of.pop(name, None)
