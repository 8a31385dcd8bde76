"""Layer names -> factories (and their settings classes), collected from the plugin hooks.

The registry is collected on first use and again whenever the set of registered plugins
changes, in registration order (built-ins first, whatever a hookimpl's ordering flags
say). Unknown names fail with the list of registered names of that kind. A hook that
raises, or a name registered a second time, is a failure of the plugin responsible: it
is warned about once per plugin manager, listed by :func:`failed_plugins`, and that
plugin's layers of that kind are dropped while every other plugin's stay. So is a hook
the host never calls: a hook implementation of no hook (a misspelt name), a function
named after a hook but not marked ``@hookimpl``, and a plugin that implements no hook.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pluggy

from vpi_marl import plugins
from vpi_marl.hookspecs import HOOK_OF_KIND
from vpi_marl.kinds import KIND_NAMES, KINDS
from vpi_marl.params import Params, make_params
from vpi_marl.protocols import ActionDriven, implements
from vpi_marl.settings import Settings, check_declaration, unknown_names

#: Every layer kind (:data:`vpi_marl.kinds.KINDS`), in the table's order.
LAYER_KINDS: tuple[str, ...] = KIND_NAMES


@dataclass(frozen=True)
class LayerEntry:
    """One registered layer: its factory, and its settings class if it has settings."""

    kind: str
    name: str
    factory: Callable[..., Any]
    plugin: str
    distribution: str
    settings: type[Settings] | None = None

    @property
    def required_settings(self) -> tuple[str, ...]:
        """The settings that must be given to build this layer (none for most)."""
        return () if self.settings is None else self.settings.required()

    def build(self, params: Params, settings: Settings | None = None) -> Any:
        """The layer: ``factory(params, settings)`` if it has settings, else ``factory(params)``.

        ``settings`` defaults to the settings class's defaults.
        """
        if self.settings is None:
            return self.factory(params)
        return self.factory(params, self.settings() if settings is None else settings)


@dataclass
class _Collection:
    key: tuple[Any, ...]
    layers: dict[str, dict[str, LayerEntry]]
    failures: list[plugins.PluginFailure]
    #: :func:`takes_actions` answers, per ``(kind, name)``, for this collection.
    action_driven: dict[tuple[str, str], bool] = field(default_factory=dict)


_collection: _Collection | None = None


def _collect_if_changed() -> _Collection:
    global _collection
    manager = plugins.get_plugin_manager()
    key = (
        plugins.generation(),
        tuple((name, id(plugin)) for name, plugin in manager.list_name_plugin()),
    )
    if _collection is None or _collection.key != key:
        layers, failures = _collect(manager)
        for failure in failures:
            plugins.warn_failure(
                failure, failure.consequence or "its layers of that kind were dropped"
            )
        _collection = _Collection(key, layers, failures)
    return _collection


def _collect(
    manager: pluggy.PluginManager,
) -> tuple[dict[str, dict[str, LayerEntry]], list[plugins.PluginFailure]]:
    collected: dict[str, dict[str, LayerEntry]] = {kind: {} for kind in LAYER_KINDS}
    failures: list[plugins.PluginFailure] = []
    order = [name for name, _ in manager.list_name_plugin()]
    for layer_kind in KINDS:
        kind, hook_name = layer_kind.name, layer_kind.hook
        impls: dict[str, list[pluggy.HookImpl]] = {}
        for impl in getattr(manager.hook, hook_name).get_hookimpls():
            impls.setdefault(impl.plugin_name, []).append(impl)
        for plugin_name in order:
            if plugin_name not in impls:
                continue
            dist = plugins.distribution_of(plugin_name)
            mine: dict[str, LayerEntry] = {}

            def register(
                name: str,
                factory: Callable[..., Any],
                settings: type | None = None,
                _kind: str = kind,
                _plugin: str = plugin_name,
                _dist: str = dist,
                _mine: dict[str, LayerEntry] = mine,
            ) -> None:
                if not isinstance(name, str) or not name:
                    raise ValueError(f"{_kind} name must be a non-empty string, got {name!r}")
                if not callable(factory):
                    raise TypeError(f"{_kind} {name!r}: factory must be callable, got {factory!r}")
                if settings is not None:
                    _check_settings_class(f"{_kind} {name!r}", settings)
                first = collected[_kind].get(name) or _mine.get(name)
                if first is not None:
                    raise ValueError(
                        f"{_kind} {name!r} is already registered by plugin {first.plugin!r} "
                        f"({first.distribution})"
                    )
                _mine[name] = LayerEntry(_kind, name, factory, _plugin, _dist, settings)

            try:
                for impl in impls[plugin_name]:
                    impl.function(register=register)
            except Exception as error:  # one broken plugin must not hide the others
                message = f"{hook_name}: {type(error).__name__}: {error}"
                failures.append(plugins.PluginFailure(plugin_name, dist, message, kind))
                continue
            collected[kind].update(mine)
    for plugin_name, plugin in manager.list_name_plugin():
        failures.extend(_uncalled_hooks(manager, plugin_name, plugin))
    return collected, failures


def _uncalled_hooks(
    manager: pluggy.PluginManager, plugin_name: str, plugin: object
) -> list[plugins.PluginFailure]:
    """A plugin's hooks the host never calls: unknown hooks, unmarked ones, or none at all.

    The per-plugin form of :meth:`pluggy.PluginManager.check_pending` (which stops at
    the first unknown hook of any plugin), with the functions named after a hook but
    not marked ``@hookimpl``.
    """
    dist = plugins.distribution_of(plugin_name)
    hooks = list(HOOK_OF_KIND.values())
    callers = manager.get_hookcallers(plugin) or []
    failures = [
        plugins.PluginFailure(
            plugin_name,
            dist,
            unknown_names("hook", [caller.name], hooks),
            consequence="that hook is never called",
        )
        for caller in callers
        if not caller.has_spec()
        and any(impl.plugin is plugin and not impl.optionalhook for impl in caller.get_hookimpls())
    ]
    unmarked = [
        name
        for name in hooks
        if callable(inspect.getattr_static(plugin, name, None))
        and manager.parse_hookimpl_opts(plugin, name) is None
    ]
    failures += [
        plugins.PluginFailure(
            plugin_name,
            dist,
            f"{name} is not marked @hookimpl (from vpi_marl import hookimpl)",
            consequence="that function is never called",
        )
        for name in unmarked
    ]
    if not callers and not unmarked:
        failures.append(
            plugins.PluginFailure(
                plugin_name,
                dist,
                f"it implements none of the hooks {', '.join(hooks)} "
                "(a hook function without @hookimpl?)",
                consequence="it registers no layers",
            )
        )
    return failures


def _check_settings_class(owner: str, settings: Any) -> None:
    """Raise TypeError unless ``settings`` is a Settings dataclass of setting() fields.

    Each field of a supported type (:data:`vpi_marl.settings.SUPPORTED_TYPES`), with a
    default its own declaration allows.
    """
    if not (isinstance(settings, type) and issubclass(settings, Settings)):
        raise TypeError(
            f"{owner}: settings must be a vpi_marl.settings.Settings dataclass, got {settings!r}"
        )
    if not dataclasses.is_dataclass(settings):
        raise TypeError(f"{owner}: settings {settings.__name__} is not a dataclass")
    bare = [f.name for f in dataclasses.fields(settings) if "unit" not in f.metadata]
    if bare:
        raise TypeError(
            f"{owner}: settings {settings.__name__} field(s) {bare} must be declared with "
            "vpi_marl.settings.setting(default, unit, doc, ...)"
        )
    try:
        check_declaration(settings)
    except TypeError as error:
        raise TypeError(f"{owner}: settings {settings.__name__} {error}") from None


def layers() -> dict[str, dict[str, LayerEntry]]:
    """Every registered layer: ``{kind: {name: entry}}``."""
    return _collect_if_changed().layers


def failed_plugins() -> list[plugins.PluginFailure]:
    """Every plugin failure: entry points that did not load, then failed registrations."""
    return plugins.load_failures() + list(_collect_if_changed().failures)


def resolve(kind: str, name: str) -> LayerEntry:
    """The layer of ``kind`` registered as ``name``.

    Raises:
        ValueError: for an unknown kind or name; the message lists the registered ones.
    """
    if kind not in LAYER_KINDS:
        raise ValueError(f"layer kind = {kind!r}: expected one of {list(LAYER_KINDS)}")
    entries = layers()[kind]
    if name not in entries:
        raise ValueError(f"{kind} = {name!r} is not registered; registered: {sorted(entries)}")
    return entries[name]


def names(kind: str) -> list[str]:
    """The registered names of ``kind``, sorted."""
    return sorted(layers()[kind])


def takes_actions(kind: str, name: str) -> bool:
    """Whether the layer of ``kind`` registered as ``name`` takes RL actions.

    The layer is built once with the paper's parameters (and its default settings) and
    tested against :class:`~vpi_marl.protocols.ActionDriven`, the test
    :meth:`vpi_marl.simulation.Layers.learned` applies to built layers, so class and
    function factories are judged alike. The answer is kept until the registered
    plugins change.

    Raises:
        ValueError: for an unknown kind or name, or a layer with required settings
            (:attr:`LayerEntry.required_settings`), which cannot be built by name alone.
        Exception: whatever the layer's factory raises.
    """
    entry = resolve(kind, name)
    if entry.required_settings:
        raise ValueError(
            f"{kind} {name!r} cannot be built without its setting(s) "
            f"{list(entry.required_settings)}"
        )
    answers = _collect_if_changed().action_driven
    if (kind, name) not in answers:
        answers[kind, name] = implements(entry.build(make_params("paper")), ActionDriven)
    return answers[kind, name]
