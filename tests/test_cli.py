"""The vpi-marl command."""

import json
import subprocess
import sys

import pytest

from vpi_marl.cli import main
from vpi_marl.experiments import store
from vpi_marl.params import parse_override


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
        (["episode", "--speed", "99"], "vehicle_speed"),
        (["episode", "--set", "d_front_grid=1"], "d_front_grid = 1: expected a list"),
        (["episode", "--trajectory", "/nonexistent/dir/out.json"], "No such file"),
    ],
)
def test_bad_input_exits_2_with_a_clear_message(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("command", ["episode", "baseline", "evaluate"])
@pytest.mark.parametrize(
    ("text", "message"),
    [("d_saf=1", "did you mean 'd_safe'"), ("d_safe", "expected NAME=VALUE"), ("=1", "NAME")],
)
def test_set_is_checked_when_parsed(command, text, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--set", text])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert f"argument --set: override {text!r}" in err and message in err


def test_parse_override_reads_json_else_text():
    assert parse_override("d_safe=2.5") == ("d_safe", 2.5)
    assert parse_override(" speed_grid =[2, 10]") == ("speed_grid", [2, 10])
    assert parse_override("finish_rule=far_road_edge") == ("finish_rule", "far_road_edge")
    with pytest.raises(ValueError, match="'nope=1': unknown parameter 'nope'; valid parameters"):
        parse_override("nope=1")


def test_baseline_set_reaches_the_experiment(tmp_path, capsys):
    argv = ["baseline", "--episodes", "1", "--d-front", "21.5", "--speeds", "10"]
    argv += ["--controllers", "vkc", "--workers", "1", "--out", str(tmp_path)]
    assert main([*argv, "--set", "time_limit=1.5", "--set", "d_safe=2.5"]) == 0
    connection = store.connect(tmp_path)
    try:
        assert store.load_config(connection)["overrides"] == {"time_limit": 1.5, "d_safe": 2.5}
        (row,) = store.read_rows(connection)
    finally:
        connection.close()
    assert row["steps"] <= 15  # time_limit = 1.5 s at dt = 0.1 s


def test_params_lists_units(capsys):
    assert main(["params", "--preset", "reference"]) == 0
    out = capsys.readouterr().out
    assert "gap_mean" in out and "m/s^2" in out


def test_console_script_is_installed():
    out = subprocess.run(
        [sys.executable, "-m", "vpi_marl.cli", "plugins"], capture_output=True, text=True
    )
    assert out.returncode == 0 and "constant_velocity" in out.stdout
