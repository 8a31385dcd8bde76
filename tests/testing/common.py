"""What the tests of vpi_marl.testing share: the built-in layers, a caller's simulation."""

from __future__ import annotations

import sys
import types
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from vpi_marl import hookimpl, plugins, registry
from vpi_marl.kinds import KIND
from vpi_marl.simulation import Simulation

PRESETS = ["paper", "reference"]


def built_ins(kind: str) -> list[str]:
    """The layers of ``kind`` the vpi-marl distribution registers that build by name.

    Layers with required settings (the trained ``policy``, which needs a checkpoint)
    cannot be built by name and are left out.
    """
    return [
        name
        for name, entry in sorted(registry.layers()[kind].items())
        if entry.distribution == plugins.BUILTIN_DISTRIBUTION and not entry.required_settings
    ]


def built_in_cases(kind: str) -> list[Any]:
    """``(preset, name)`` for every built-in layer of ``kind`` in both presets."""
    return [
        pytest.param(preset, name, id=f"{preset}-{name}")
        for preset in PRESETS
        for name in built_ins(kind)
    ]


def calling_simulation() -> Simulation | None:
    """The simulation up the call stack (how a cheating layer would find the world)."""
    frame = sys._getframe(1)
    while frame is not None:
        candidate = frame.f_locals.get("self")
        if isinstance(candidate, Simulation):
            return candidate
        frame = frame.f_back
    return None


@contextmanager
def registered(
    kind: str, name: str, factory: Callable[..., Any], settings: Any = None
) -> Iterator[None]:
    """``factory`` registered as the ``kind`` layer ``name`` by a runtime plugin."""

    def hook(register: Callable[..., None]) -> None:
        register(name, factory, settings=settings)

    plugin = types.SimpleNamespace(**{KIND[kind].hook: hookimpl(hook)})
    plugin_name = plugins.register_plugin(plugin, name=f"test-{kind}-{name}")
    try:
        yield
    finally:
        plugins.unregister_plugin(plugin_name)
