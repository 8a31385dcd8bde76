"""``vpi-marl episode``: one episode, its layers from the command line, its outputs."""

from __future__ import annotations

import json

import pytest

from vpi_marl.cli import main
from vpi_marl.kinds import KINDS
from vpi_marl.runner import run_episode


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


def test_layer_settings_reach_the_layer(capsys):
    argv = ["episode", "--seed", "3", "--vehicle", "mpc", "--json"]
    assert main([*argv, "--predictor", "kalman:sigma_a=0.5,sigma_p=0.1"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["predictor_layer"] == "kalman(sigma_a=0.5, sigma_p=0.1)"
    spec = {"type": "kalman", "sigma_a": 0.5, "sigma_p": 0.1}
    assert metrics == run_episode(seed=3, vehicle="mpc", predictor=spec).metrics
    assert main([*argv, "--layer", "predictor=kalman:sigma_a=0.5,sigma_p=0.1"]) == 0
    assert json.loads(capsys.readouterr().out) == metrics


def test_every_kind_is_chosen_by_its_flag(capsys):
    argv = ["episode", "--seed", "0", "--json"]
    argv += [arg for kind in KINDS for arg in (kind.flag, kind.default)]
    assert main(argv) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics == run_episode(seed=0).metrics
    for kind in KINDS:
        assert metrics[f"{kind.name}_layer"] == kind.default


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["episode", "--vehicle", "mpcx"], "vehicle = 'mpcx' is not registered"),
        (["episode", "--speed", "99"], "vehicle_speed"),
        (["episode", "--fps", "10"], "--fps 10 without --video"),
        (["episode", "--plot", "out.pdf"], "expected a .png file"),
        (["episode", "--vehicle", "learned"], "takes RL actions"),
    ],
)
def test_bad_input_exits_2_with_a_clear_message(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_a_bad_output_path_is_refused_before_anything_is_written(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    (tmp_path / "dir.png").mkdir()
    for flag, path, message in (
        ("--trajectory", tmp_path / "file" / "t.json", "is a file, not a directory"),
        ("--plot", tmp_path / "dir.png", "is a directory; expected a file to write"),
    ):
        video = tmp_path / "v.gif"
        assert main(["episode", "--video", str(video), flag, str(path)]) == 2
        err = capsys.readouterr().err
        assert f"{flag} '{path}'" in err and message in err
        assert not video.exists()


def test_the_outputs_directories_are_made(tmp_path):
    path = tmp_path / "new" / "dir" / "t.json"
    assert main(["episode", "--trajectory", str(path)]) == 0
    assert path.is_file()


def test_a_negative_seed_is_refused_naming_it(capsys):
    assert main(["episode", "--seed", "-1"]) == 2
    assert "seed = -1: expected None or an integer >= 0" in capsys.readouterr().err


def test_a_bad_set_value_is_an_argument_error_naming_the_flag(capsys):
    with pytest.raises(SystemExit) as info:
        main(["episode", "--set", "d_front_grid=1"])
    assert info.value.code == 2
    assert (
        "argument --set: override 'd_front_grid=1': d_front_grid = 1: expected a list"
        in capsys.readouterr().err
    )


# -- beside broken plugin distributions ------------------------------------------------------
def test_an_episode_runs_beside_broken_plugins_and_with_a_third_party_layer(run_cli):
    out = run_cli("episode", "--seed", "0", "--gap-estimator", "duplicate_gap", "--json")
    assert out.returncode == 0, out.stderr
    metrics = json.loads(out.stdout)
    assert metrics["gap_estimator_layer"] == "duplicate_gap"
    assert metrics["steps"] > 0
    # the failed plugins are warned about, with their distributions
    assert "'broken_import' from distribution 'vpi-marl-broken-import'" in out.stderr
    assert "'duplicate' from distribution 'vpi-marl-duplicate'" in out.stderr


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["--vehicle", "raising"],
            "vehicle 'raising' (distribution 'vpi-marl-broken-layer') raised RuntimeError: "
            "raising_vehicle lost its map (at ",
        ),
        (
            ["--pedestrian", "raising"],
            "pedestrian 'raising' (distribution 'vpi-marl-broken-layer') raised ValueError: "
            "raising_pedestrian tripped (at ",
        ),
        (
            ["--vehicle", "mpc", "--predictor", "raising"],
            "predictor 'raising' (distribution 'vpi-marl-broken-layer') raised KeyError: "
            "'pedestrian_track' (at ",
        ),
        (
            ["--predictor", "broken_factory"],
            "predictor 'broken_factory' (distribution 'vpi-marl-broken-factory') could not be "
            "built: RuntimeError: broken_factory: no weights file (at ",
        ),
        # the duplicate's layers of the failing hooks are not registered
        (["--predictor", "twice"], "--predictor 'twice': predictor = 'twice' is not registered"),
    ],
)
def test_a_broken_layer_asked_for_exits_2_naming_it(run_cli, argv, message):
    out = run_cli("episode", "--seed", "0", *argv)
    assert out.returncode == 2
    (error,) = [line for line in out.stderr.splitlines() if "error" in line]
    assert error.startswith(f"vpi-marl: error: {message}")
    assert "Traceback" not in out.stderr
    assert out.stdout == ""
