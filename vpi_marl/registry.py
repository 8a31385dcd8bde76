"""Layer names -> factories, collected from the plugin hooks.

The registry is collected from :func:`vpi_marl.plugins.get_plugin_manager` on first use
and again whenever the set of registered plugins changes. Unknown names fail with the
list of registered names of that kind; a duplicate name is reported as a failure of the
plugin that registered it second, and the first registration stays.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from vpi_marl import plugins
from vpi_marl.hookspecs import HOOK_OF_KIND

LAYER_KINDS: tuple[str, ...] = tuple(HOOK_OF_KIND)


@dataclass(frozen=True)
class LayerEntry:
    """One registered layer."""

    kind: str
    name: str
    factory: Callable[..., Any]
    plugin: str
    distribution: str


_cache_key: tuple[tuple[str, int], ...] | None = None
_cache: dict[str, dict[str, LayerEntry]] = {}


def layers() -> dict[str, dict[str, LayerEntry]]:
    """Every registered layer: ``{kind: {name: entry}}``."""
    global _cache_key, _cache
    manager = plugins.get_plugin_manager()
    key = tuple((name, id(plugin)) for name, plugin in manager.list_name_plugin())
    if key != _cache_key:
        _cache = _collect(manager)
        _cache_key = key
    return _cache


def _collect(manager: Any) -> dict[str, dict[str, LayerEntry]]:
    collected: dict[str, dict[str, LayerEntry]] = {kind: {} for kind in LAYER_KINDS}
    for kind, hook_name in HOOK_OF_KIND.items():
        entries = collected[kind]
        for impl in getattr(manager.hook, hook_name).get_hookimpls():
            dist = plugins.distribution_of(impl.plugin_name)

            def register(
                name: str,
                factory: Callable[..., Any],
                _kind: str = kind,
                _plugin: str = impl.plugin_name,
                _dist: str = dist,
            ) -> None:
                if not isinstance(name, str) or not name:
                    raise ValueError(f"{_kind} name must be a non-empty string, got {name!r}")
                if not callable(factory):
                    raise TypeError(f"{_kind} {name!r}: factory must be callable, got {factory!r}")
                if name in collected[_kind]:
                    first = collected[_kind][name]
                    raise ValueError(
                        f"{_kind} {name!r} is already registered by plugin {first.plugin!r} "
                        f"({first.distribution})"
                    )
                collected[_kind][name] = LayerEntry(_kind, name, factory, _plugin, _dist)

            before = dict(entries)
            try:
                impl.function(register=register)
            except Exception as error:  # one broken plugin must not hide the others
                entries.clear()
                entries.update(before)
                plugins.record_failure(impl.plugin_name, dist, error)
    return collected


def resolve(kind: str, name: str) -> LayerEntry:
    """The layer of ``kind`` registered as ``name``.

    Raises:
        ValueError: for an unknown kind or name; the message lists the registered ones.
    """
    if kind not in HOOK_OF_KIND:
        raise ValueError(f"layer kind = {kind!r}: expected one of {list(LAYER_KINDS)}")
    entries = layers()[kind]
    if name not in entries:
        raise ValueError(f"{kind} = {name!r} is not registered; registered: {sorted(entries)}")
    return entries[name]


def names(kind: str) -> list[str]:
    """The registered names of ``kind``, sorted."""
    return sorted(layers()[kind])
