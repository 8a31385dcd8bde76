"""The vpi-marl command."""

import json
import subprocess
import sys

import pytest

from vpi_marl.cli import main


def test_demo_prints_one_row_per_controller_and_preset(capsys):
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert "preset 'paper'" in out and "preset 'reference'" in out
    names = (["vkc"], ["oac"], ["mpc"])
    rows = [line.split() for line in out.splitlines() if line.split()[:1] in names]
    assert len(rows) == 6
    assert all(row[1] == "no" for row in rows)  # no collision in the paper's example
    assert "crossing starts [s]" in out


def test_episode_json_matches_run_episode(capsys, tmp_path):
    path = tmp_path / "traj.json"
    argv = ["episode", "--preset", "reference", "--vehicle", "oac", "--d-front", "21.5"]
    argv += ["--speed", "8", "--gap-threshold", "4.27", "--ped-speed", "1.59"]
    argv += ["--trajectory", str(path), "--json"]
    assert main(argv) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["collided"] is False and metrics["d_front"] == 21.5
    rows = json.loads(path.read_text())
    assert len(rows) == metrics["steps"] == 100
    assert set(rows[0]) == {"t", "ped", "ped_state", "veh", "u", "gap"}


def test_episode_set_overrides_a_parameter(capsys):
    assert main(["episode", "--seed", "1", "--set", "time_limit=1.5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["steps"] == 15


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["episode", "--vehicle", "mpcx"], "vehicle = 'mpcx' is not registered"),
        (["episode", "--set", "d_saf=1"], "did you mean 'd_safe'"),
        (["episode", "--set", "d_safe"], "expected NAME=VALUE"),
        (["episode", "--speed", "99"], "vehicle_speed"),
        (["episode", "--set", "d_front_grid=1"], "d_front_grid = 1: expected a list"),
        (["episode", "--trajectory", "/nonexistent/dir/out.json"], "No such file"),
    ],
)
def test_bad_input_exits_2_with_a_clear_message(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_params_lists_units(capsys):
    assert main(["params", "--preset", "reference"]) == 0
    out = capsys.readouterr().out
    assert "gap_mean" in out and "m/s^2" in out


def test_console_script_is_installed():
    out = subprocess.run(
        [sys.executable, "-m", "vpi_marl.cli", "plugins"], capture_output=True, text=True
    )
    assert out.returncode == 0 and "constant_velocity" in out.stdout
