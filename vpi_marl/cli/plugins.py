"""``vpi-marl plugins``: every registered layer, its settings, and the plugins that failed.

A listing: it exits 0 even when some plugins failed, and prints their failures (with
their distributions) rather than warning about them.
"""

from __future__ import annotations

import argparse
import json
import warnings
from typing import Any

from vpi_marl import plugins, registry
from vpi_marl.cli.common import table
from vpi_marl.kinds import KIND, KINDS
from vpi_marl.registry import LayerEntry
from vpi_marl.settings import REQUIRED, Settings


def add_parser(sub: Any) -> None:
    """Add the ``plugins`` command to ``sub``."""
    parser = sub.add_parser(
        "plugins",
        help="list the registered layers, their settings and the plugins that failed",
        description="Every registered layer (kind, name, plugin, distribution, settings), "
        "each layer's settings with their defaults, units and allowed values, and every "
        "plugin that failed to load or register, with its distribution and the error.",
    )
    parser.set_defaults(func=run)


def cli_text(value: Any) -> str:
    """A default as it is written on the command line: text as is, numbers as JSON.

    ``required`` for a setting without a default, ``None`` for one whose default is
    None (not given).
    """
    if value is REQUIRED:
        return "required"
    if value is None:
        return "None"
    return value if isinstance(value, str) else json.dumps(value)


def example(entry: LayerEntry, settings: type[Settings]) -> str:
    """A flag setting ``entry``'s ``settings``: the required ones, else the first."""
    rows = settings.describe()
    chosen = [row for row in rows if row[1] is REQUIRED] or rows[:1]
    pairs = ",".join(
        f"{name}={name.upper() if default is REQUIRED or default is None else cli_text(default)}"
        for name, default, *_ in chosen
    )
    return f"{KIND[entry.kind].flag} {entry.name}" + (f":{pairs}" if pairs else "")


def consequence(failure: plugins.PluginFailure) -> str:
    """What a failure cost: the whole plugin, its layers of the failing kind, or a hook."""
    if failure.consequence is not None:
        return failure.consequence
    if failure.kind is None:
        return "not loaded"
    return f"its {failure.kind} layers are not registered"


def run(args: argparse.Namespace) -> int:
    """List every registered layer, each layer's settings, and every failed plugin."""
    with warnings.catch_warnings():
        # The failures are listed below; a warning would say the same twice.
        warnings.simplefilter("ignore", RuntimeWarning)
        by_kind = registry.layers()
        failures = registry.failed_plugins()
    entries = [entry for kind in KINDS for _, entry in sorted(by_kind[kind.name].items())]
    rows = [
        [
            e.kind,
            e.name,
            e.plugin,
            e.distribution,
            ", ".join(
                f"{name} (required)" if name in e.required_settings else name
                for name in e.settings.names()
            )
            if e.settings and e.settings.names()
            else "-",
        ]
        for e in entries
    ]
    print(table(["kind", "name", "plugin", "distribution", "settings"], rows))
    if any(entry.settings is not None for entry in entries):
        print(
            "\nA layer's settings follow its name on the command line, NAME:KEY=VALUE,... "
            "(values as JSON,\ntext as is), and sit beside it in Python and experiment "
            "files: {'type': NAME, KEY: VALUE}."
        )
    for entry in entries:
        settings = entry.settings
        if settings is None:
            continue
        print(
            f"\n{entry.kind} {entry.name!r} ({entry.distribution}), e.g. {example(entry, settings)}"
        )
        settings_rows = [
            [name, cli_text(default), unit, allowed, doc]
            for name, default, unit, allowed, doc in settings.describe()
        ]
        print(table(["setting", "default", "unit", "allowed", "meaning"], settings_rows))
    if failures:
        print("\nplugins that failed:")
        for failure in failures:
            print(
                f"  {failure.plugin} ({failure.distribution}): "
                f"{consequence(failure)}: {failure.error}"
            )
    return 0
