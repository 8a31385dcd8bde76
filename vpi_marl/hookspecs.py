"""The plugin hooks: one registration hook per layer kind.

Each hook receives ``register(name, factory)``, a callback owned by the host; a plugin
calls it once per layer it provides. ``factory(params)`` must return an object that
satisfies the kind's protocol in :mod:`vpi_marl.protocols`. Hooks run once, when the
registry is collected, never per step. A plugin module implements any subset::

    from vpi_marl import hookimpl

    @hookimpl
    def register_predictors(register):
        register("my_predictor", MyPredictor)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pluggy

PROJECT_NAME = "vpi_marl"

hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)

#: ``register(name, factory)``: the callback every registration hook receives.
Register = Callable[[str, Callable[..., Any]], None]


# -- perception ---------------------------------------------------------------------
@hookspec
def register_predictors(register: Register) -> None:
    """Register vehicle perception layers: pedestrian trajectory predictors."""


@hookspec
def register_gap_estimators(register: Register) -> None:
    """Register pedestrian perception layers: time-gap estimators."""


# -- interaction --------------------------------------------------------------------
@hookspec
def register_pedestrian_models(register: Register) -> None:
    """Register pedestrian interaction layers (the social force model, learned)."""


@hookspec
def register_vehicle_controllers(register: Register) -> None:
    """Register vehicle interaction layers: longitudinal controllers (VKC, OAC, MPC, learned)."""


# -- motion -------------------------------------------------------------------------
@hookspec
def register_pedestrian_dynamics(register: Register) -> None:
    """Register pedestrian motion layers."""


@hookspec
def register_vehicle_dynamics(register: Register) -> None:
    """Register vehicle motion layers."""


#: Layer kind -> the hook that registers it.
HOOK_OF_KIND: dict[str, str] = {
    "predictor": "register_predictors",
    "gap_estimator": "register_gap_estimators",
    "pedestrian": "register_pedestrian_models",
    "vehicle": "register_vehicle_controllers",
    "pedestrian_dynamics": "register_pedestrian_dynamics",
    "vehicle_dynamics": "register_vehicle_dynamics",
}
