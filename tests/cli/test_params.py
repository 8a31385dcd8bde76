"""``vpi-marl params``: every parameter of a preset, with its unit and meaning."""

from __future__ import annotations

import json

import pytest

from vpi_marl import run_episode
from vpi_marl.cli import main
from vpi_marl.params import PARAM_NAMES, make_params


def test_params_lists_every_parameter_with_its_value_and_unit(capsys):
    assert main(["params", "--preset", "reference"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["name", "value", "unit", "meaning"]
    rows = {line.split()[0]: line.split()[1:3] for line in lines[2:]}
    assert list(rows) == list(PARAM_NAMES)
    assert rows["gap_mean"] == [f"{make_params('reference').gap_mean:.2f}", "s"]
    assert rows["ped_max_accel"][1] == "m/s^2"


def test_params_and_the_other_commands_take_a_preset_file(tmp_path, capsys):
    path = tmp_path / "mine.toml"
    path.write_text('base = "reference"\n[parameters]\nped_speed_mean = 1.24\n')
    assert main(["params", "--preset", str(path)]) == 0
    rows = {line.split()[0]: line.split()[1] for line in capsys.readouterr().out.splitlines()[2:]}
    assert rows["ped_speed_mean"] == "1.24"
    assert rows["gap_mean"] == f"{make_params('reference').gap_mean:.2f}"  # the base's
    assert main(["episode", "--preset", str(path), "--seed", "0", "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    expected = run_episode(make_params("reference", ped_speed_mean=1.24), seed=0).metrics
    assert metrics["ped_desired_speed"] == expected["ped_desired_speed"]
    assert metrics["mean_speed"] == expected["mean_speed"]


def test_a_bad_preset_argument_is_a_usage_error_naming_it(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[parameters]\nd_safe = -1")
    for preset, message in [
        (str(bad), f"argument --preset: preset file '{bad}': d_safe = -1: must be >= 0"),
        ("papr", "argument --preset: preset 'papr': expected one of paper, reference or a"),
    ]:
        with pytest.raises(SystemExit) as info:
            main(["params", "--preset", preset])
        assert info.value.code == 2
        assert message in capsys.readouterr().err
