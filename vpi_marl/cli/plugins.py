"""``vpi-marl plugins``: every registered layer, its settings, and the plugins that failed."""

from __future__ import annotations

import argparse
from typing import Any

from vpi_marl import registry
from vpi_marl.cli.common import table
from vpi_marl.settings import REQUIRED, Settings


def _names(settings: type[Settings] | None) -> str:
    return ", ".join(settings.names()) if settings is not None else "-"


def add_parser(sub: Any) -> None:
    """Add the ``plugins`` command to ``sub``."""
    parser = sub.add_parser("plugins", help="list the registered layers and their settings")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """List every registered layer, each layer's settings, and every failed plugin."""
    entries = [
        entry
        for kind, by_name in registry.layers().items()
        for entry in sorted(by_name.values(), key=lambda e: e.name)
    ]
    rows = [
        [
            e.kind,
            e.name,
            e.plugin,
            e.distribution,
            ", ".join(e.settings.names()) if e.settings else "-",
        ]
        for e in entries
    ]
    print(table(["kind", "name", "plugin", "distribution", "settings"], rows))
    for entry in entries:
        if entry.settings is None:
            continue
        print(f"\n{entry.kind} {entry.name!r} settings:")
        settings_rows = [
            [name, "required" if default is REQUIRED else repr(default), unit, allowed, doc]
            for name, default, unit, allowed, doc in entry.settings.describe()
        ]
        print(table(["setting", "default", "unit", "allowed", "meaning"], settings_rows))
    failures = registry.failed_plugins()
    if failures:
        print("\nplugins that failed:")
        for failure in failures:
            print(f"  {failure.plugin} ({failure.distribution}): {failure.error}")
    return 0
