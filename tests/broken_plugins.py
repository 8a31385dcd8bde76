"""Broken plugins for the tests: genuine distributions on disk, and layers registered in code.

:data:`DISTRIBUTIONS` are written by :func:`write_distribution` as a ``<name>-0.1.dist-info/``
(``METADATA``, and an ``entry_points.txt`` for the group ``vpi_marl``) beside the
module, so that a Python with the directory on ``PYTHONPATH`` and plugin autoloading on
finds them as installed distributions. :func:`registered` registers layers at run time,
in the test process, and unregisters them afterwards.
"""

from __future__ import annotations

import textwrap
import types
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from vpi_marl import hookimpl, plugins
from vpi_marl.kinds import KIND
from vpi_marl.plugins import ENTRY_POINT_GROUP

#: distribution name -> (entry-point name, module name, module source).
DISTRIBUTIONS: dict[str, tuple[str, str, str]] = {
    # Fails to import: it needs a module that is not installed.
    "vpi-marl-broken-import": (
        "broken_import",
        "vpi_marl_broken_import",
        """
        import vpi_marl_missing_dependency  # noqa: F401
        """,
    ),
    # Loads and registers, but its factories raise.
    "vpi-marl-broken-factory": (
        "broken_factory",
        "vpi_marl_broken_factory",
        """
        from vpi_marl import hookimpl


        def broken(params):
            raise RuntimeError("broken_factory: no weights file")


        @hookimpl
        def register_predictors(register):
            register("broken_factory", broken)


        @hookimpl
        def register_vehicle_controllers(register):
            register("broken_factory", broken)
        """,
    ),
    # Builds, then raises during an episode: the predictor at once, the controller and
    # the pedestrian after half a second.
    "vpi-marl-broken-layer": (
        "broken_layer",
        "vpi_marl_broken_layer",
        """
        from vpi_marl import hookimpl
        from vpi_marl.layers.social_force import SocialForcePedestrian


        class RaisingPredictor:
            def __init__(self, params):
                pass

            def reset(self):
                pass

            def predict(self, history, horizon, dt):
                raise KeyError("pedestrian_track")


        class RaisingVehicle:
            def __init__(self, params):
                pass

            def reset(self, percept):
                pass

            def command(self, percept):
                if percept.t > 0.5:
                    raise RuntimeError("raising_vehicle lost its map")
                return 0.0


        class RaisingPedestrian(SocialForcePedestrian):
            def force(self, percept):
                if percept.t > 0.5:
                    raise ValueError("raising_pedestrian tripped")
                return super().force(percept)


        @hookimpl
        def register_predictors(register):
            register("raising", RaisingPredictor)


        @hookimpl
        def register_vehicle_controllers(register):
            register("raising", RaisingVehicle)


        @hookimpl
        def register_pedestrian_models(register):
            register("raising", RaisingPedestrian)
        """,
    ),
    # Registers one name twice and takes a built-in name: those hooks' layers are
    # dropped, its gap estimator stays.
    "vpi-marl-duplicate": (
        "duplicate",
        "vpi_marl_duplicate",
        """
        from vpi_marl import hookimpl
        from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
        from vpi_marl.layers.controllers import VelocityKeepingControl
        from vpi_marl.layers.time_gap import TimeGapEstimator


        @hookimpl
        def register_predictors(register):
            register("twice", ConstantVelocityPredictor)
            register("twice", ConstantVelocityPredictor)


        @hookimpl
        def register_vehicle_controllers(register):
            register("oac", VelocityKeepingControl)


        @hookimpl
        def register_gap_estimators(register):
            register("duplicate_gap", TimeGapEstimator)
        """,
    ),
    # A working third-party predictor next to the broken ones.
    "vpi-marl-good": (
        "good",
        "vpi_marl_good",
        """
        from vpi_marl import hookimpl
        from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor


        @hookimpl
        def register_predictors(register):
            register("good", ConstantVelocityPredictor)
        """,
    ),
}


def write_distribution(site: Path, name: str, entry_point: str, module: str, source: str) -> None:
    """Write distribution ``name`` (version 0.1), its ``vpi_marl`` entry point and module."""
    info = site / f"{name.replace('-', '_')}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{entry_point} = {module}\n")
    (site / f"{module}.py").write_text(textwrap.dedent(source).lstrip())


@contextmanager
def registered(plugin_name: str, *layers: tuple[Any, ...]) -> Iterator[None]:
    """Register ``(kind, name, factory[, settings])`` layers as the run-time plugin
    ``plugin_name`` (``settings``: the layer's settings class)."""
    by_kind: dict[str, list[tuple[Any, ...]]] = {}
    for kind, *entry in layers:
        by_kind.setdefault(kind, []).append(tuple(entry))

    def hook(entries: list[tuple[Any, ...]]) -> Callable[..., None]:
        @hookimpl
        def register(register: Callable[..., None]) -> None:
            for name, factory, *settings in entries:
                register(name, factory, *settings)

        return register

    plugin = types.SimpleNamespace(
        **{KIND[kind].hook: hook(entries) for kind, entries in by_kind.items()}
    )
    plugins.register_plugin(plugin, name=plugin_name)
    try:
        yield
    finally:
        plugins.unregister_plugin(plugin_name)
