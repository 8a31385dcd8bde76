"""The plugin hooks: one registration hook per layer kind of :data:`vpi_marl.kinds.KINDS`.

Each hook receives ``register(name, factory, settings=None)``, a callback owned by the
host; a plugin calls it once per layer it provides. ``factory(params)`` (or
``factory(params, settings)`` when a settings class is given, see
:mod:`vpi_marl.settings`) must return an object that satisfies the kind's protocol in
:mod:`vpi_marl.protocols`. Hooks run once, when the registry is collected, never per
step. A plugin module implements any subset::

    from vpi_marl import hookimpl

    @hookimpl
    def register_predictors(register):
        register("my_predictor", MyPredictor)

The hooks, one per kind (the table's ``hook`` column): ``register_gap_estimators``,
``register_pedestrian_models``, ``register_pedestrian_dynamics``,
``register_predictors``, ``register_vehicle_controllers``,
``register_vehicle_dynamics``, ``register_scenarios``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import pluggy

from vpi_marl.kinds import KINDS, LayerKind

PROJECT_NAME = "vpi_marl"

hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)


class Register(Protocol):
    """The callback every registration hook receives."""

    def __call__(
        self, name: str, factory: Callable[..., Any], settings: type | None = None
    ) -> None:
        """Register ``factory`` as the layer ``name``, with its settings class if any."""


def _registration_hook(kind: LayerKind) -> Callable[[Register], None]:
    """The hook specification of ``kind``, named after the table's ``hook`` column."""

    def hook(register: Register) -> None:
        pass

    hook.__name__ = hook.__qualname__ = kind.hook
    hook.__doc__ = f"Register {kind.role} {kind.stage} layers (``{kind.name}``): {kind.summary}."
    hook.__module__ = __name__
    marked: Callable[[Register], None] = hookspec(hook)
    return marked


class HookSpecs:
    """The hook specifications, one attribute per kind (built from the table)."""


for _kind in KINDS:
    setattr(HookSpecs, _kind.hook, staticmethod(_registration_hook(_kind)))

#: Layer kind -> the hook that registers it.
HOOK_OF_KIND: dict[str, str] = {kind.name: kind.hook for kind in KINDS}
