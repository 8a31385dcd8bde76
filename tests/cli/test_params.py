"""``vpi-marl params``: every parameter of a preset, with its unit and meaning."""

from __future__ import annotations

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
