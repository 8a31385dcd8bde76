"""``vpi-marl plugins``: every registered layer, its settings, and the plugins that failed."""

from __future__ import annotations

import re
import types
from dataclasses import dataclass

import pytest

from tests.broken_plugins import registered
from vpi_marl import hookimpl, plugins, registry
from vpi_marl.cli import main
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.settings import REQUIRED, Settings, setting
from vpi_marl.specs import LayerSpec, parse_spec_text

HEADERS = ["kind", "name", "plugin", "distribution", "settings"]


@pytest.fixture(autouse=True)
def fresh_plugins():
    """Each test starts and ends with a new plugin manager (no failures left over)."""
    plugins.reset_plugins()
    yield
    plugins.reset_plugins()


def layer_table(out: str) -> tuple[list[str], list[str]]:
    """The header line, the dashes and the rows of the first table of ``out``."""
    lines = out.splitlines()
    return lines[:2], lines[2 : lines.index("")] if "" in lines else lines[2:]


def sections(out: str) -> dict[str, list[str]]:
    """The blocks after the layer table, by their first line."""
    blocks = out.split("\n\n")[1:]
    return {block.splitlines()[0]: block.splitlines()[1:] for block in blocks}


def test_every_layer_is_listed_with_its_plugin_distribution_and_settings(capsys):
    assert main(["plugins"]) == 0
    out = capsys.readouterr().out
    (header, dashes), rows = layer_table(out)
    assert header.split() == HEADERS
    # Every column is left-aligned under its dashes: each cell starts where they do.
    spans = [match.span() for match in re.finditer(r"-+", dashes)]
    assert len(spans) == len(HEADERS)
    cells = [tuple(line[start:end].strip() for start, end in spans) for line in rows]
    expected = [
        (
            entry.kind,
            entry.name,
            entry.plugin,
            entry.distribution,
            ", ".join(entry.settings.names()).replace(
                "checkpoint",
                "checkpoint (required)"
                if entry.name in ("policy", "crowd_policy")
                else "checkpoint",
            )
            if entry.settings
            else "-",
        )
        for entries in registry.layers().values()
        for entry in sorted(entries.values(), key=lambda e: e.name)
    ]
    assert cells == expected
    assert all(line == line.rstrip() for line in [header, *rows])
    assert (
        "predictor",
        "kalman",
        "vpi_marl.layers.kalman",
        "vpi-marl",
        "sigma_a, sigma_p, sigma_v",
    ) in cells
    assert "plugins that failed" not in out


def test_each_layers_settings_are_listed_with_defaults_units_and_an_example(capsys):
    assert main(["plugins"]) == 0
    blocks = sections(capsys.readouterr().out)
    kalman = blocks["predictor 'kalman' (vpi-marl), e.g. --predictor kalman:sigma_a=1.0"]
    assert kalman[0].split() == ["setting", "default", "unit", "allowed", "meaning"]
    assert kalman[2].split()[:3] == ["sigma_a", "1.0", "m/s^2"]
    assert "a finite number, > 0" in kalman[2]
    assert "white-noise acceleration std" in kalman[2]
    assert [line.split()[0] for line in kalman[2:]] == ["sigma_a", "sigma_p", "sigma_v"]
    policy = blocks["vehicle 'policy' (vpi-marl), e.g. --vehicle policy:checkpoint=CHECKPOINT"]
    assert policy[2].split()[:4] == ["checkpoint", "required", "-", "text"]
    # The example is a spec the command line takes.
    assert LayerSpec.of("predictor", parse_spec_text("predictor", "kalman:sigma_a=1.0")).given


@dataclass(frozen=True)
class ThirdPartySettings(Settings):
    """Settings of every type a plugin may declare."""

    weights: str = setting(REQUIRED, "-", "weights file")
    horizon: float = setting(2.0, "s", "look-ahead", gt=0.0, le=10.0)
    samples: int = setting(8, "-", "particles", ge=1)
    grid: tuple[float, ...] = setting((0.5, 1.0), "m", "cell sizes")
    mode: str = setting("fast", "-", "solver", choices=("fast", "exact"))
    cache: str | None = setting(None, "-", "cache directory")
    verbose: bool = setting(False, "-", "print a line per step")


@dataclass(frozen=True)
class NoSettings(Settings):
    """A settings class without settings (yet)."""


def test_a_third_party_layers_settings_as_written_on_the_command_line(capsys):
    @hookimpl
    def register_predictors(register):
        register(
            "particles", lambda params, settings: ConstantVelocityPredictor(), ThirdPartySettings
        )
        register("no_settings", lambda params, settings: ConstantVelocityPredictor(), NoSettings)

    plugin = types.SimpleNamespace(register_predictors=register_predictors)
    plugins.register_plugin(plugin, name="particle_plugin")
    try:
        assert main(["plugins"]) == 0
    finally:
        plugins.unregister_plugin("particle_plugin")
    out = capsys.readouterr().out
    (_, _), rows = layer_table(out)
    row = next(line for line in rows if " particles " in line)
    assert row.split()[:4] == ["predictor", "particles", "particle_plugin", "<runtime>"]
    assert row.endswith("weights (required), horizon, samples, grid, mode, cache, verbose")
    block = sections(out)[
        "predictor 'particles' (<runtime>), e.g. --predictor particles:weights=WEIGHTS"
    ]
    defaults = {line.split()[0]: line.split()[1] for line in block[2:]}
    assert defaults == {
        "weights": "required",
        "horizon": "2.0",
        "samples": "8",
        "grid": "[0.5,",  # "[0.5, 1.0]", split on the space
        "mode": "fast",
        "cache": "None",
        "verbose": "false",
    }
    assert "a finite number, > 0, <= 10" in block[3]
    assert next(line for line in rows if " no_settings " in line).endswith(" -")
    assert (
        sections(out)["predictor 'no_settings' (<runtime>), e.g. --predictor no_settings"][2:] == []
    )
    assert "one of 'fast', 'exact'" in block[6]


def test_failed_plugins_are_listed_with_distribution_consequence_and_error(capsys):
    with registered(
        "cli_shadowing_plugin",
        ("predictor", "constant_velocity", ConstantVelocityPredictor),
        ("vehicle", "cli_vehicle", ConstantVelocityPredictor),
    ):
        assert main(["plugins"]) == 0  # no warning: the listing says it
        out = capsys.readouterr().out
    table, failed = out.split("\n\nplugins that failed:\n")
    assert failed.splitlines() == [
        "  cli_shadowing_plugin (<runtime>): its predictor layers are not registered: "
        "register_predictors: ValueError: predictor 'constant_velocity' is already registered "
        "by plugin 'vpi_marl.layers.constant_velocity' (vpi-marl)"
    ]
    rows = [tuple(line.split()[:4]) for line in table.splitlines()[2:]]
    assert ("vehicle", "cli_vehicle", "cli_shadowing_plugin", "<runtime>") in rows
    assert (
        "predictor",
        "constant_velocity",
        "vpi_marl.layers.constant_velocity",
        "vpi-marl",
    ) in rows
    assert ("predictor", "constant_velocity", "cli_shadowing_plugin", "<runtime>") not in rows


def test_a_hook_that_is_never_called_is_listed_with_what_it_costs(capsys):
    def register_vehicle_controllers(register):  # no @hookimpl
        register("cli_unmarked", ConstantVelocityPredictor)

    plugin = types.SimpleNamespace(register_vehicle_controllers=register_vehicle_controllers)
    plugins.register_plugin(plugin, name="cli_unmarked_plugin")
    try:
        assert main(["plugins"]) == 0
    finally:
        plugins.unregister_plugin("cli_unmarked_plugin")
    failed = capsys.readouterr().out.split("\n\nplugins that failed:\n")[1]
    assert failed.splitlines() == [
        "  cli_unmarked_plugin (<runtime>): that function is never called: "
        "register_vehicle_controllers is not marked @hookimpl (from vpi_marl import hookimpl)"
    ]


def test_the_listing_beside_broken_plugin_distributions_exits_0(run_cli):
    out = run_cli("plugins")
    assert out.returncode == 0, out.stderr
    assert out.stderr == ""  # the failures are listed, not warned about
    (_, _), rows = layer_table(out.stdout)
    listed = {tuple(line.split()[:4]) for line in rows}
    # the broken distributions' layers that registered are listed, as is everything else
    assert {
        ("gap_estimator", "duplicate_gap", "duplicate", "vpi-marl-duplicate"),
        ("predictor", "good", "good", "vpi-marl-good"),
        ("predictor", "broken_factory", "broken_factory", "vpi-marl-broken-factory"),
        ("vehicle", "raising", "broken_layer", "vpi-marl-broken-layer"),
        ("predictor", "kalman", "vpi_marl.layers.kalman", "vpi-marl"),
        ("vehicle", "oac", "vpi_marl.layers.controllers", "vpi-marl"),
    } <= listed
    assert not any(row[1] == "twice" for row in listed)
    failed = out.stdout.split("\n\nplugins that failed:\n")[1].splitlines()
    assert failed == [
        "  broken_import (vpi-marl-broken-import): not loaded: ModuleNotFoundError: No module "
        "named 'vpi_marl_missing_dependency'",
        "  duplicate (vpi-marl-duplicate): its predictor layers are not registered: "
        "register_predictors: ValueError: predictor 'twice' is already registered by plugin "
        "'duplicate' (vpi-marl-duplicate)",
        "  duplicate (vpi-marl-duplicate): its vehicle layers are not registered: "
        "register_vehicle_controllers: ValueError: vehicle 'oac' is already registered by "
        "plugin 'vpi_marl.layers.controllers' (vpi-marl)",
    ]
