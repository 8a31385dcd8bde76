"""``vpi-marl crowd``: crowd episodes, their per-agent tables, the video and the errors."""

from __future__ import annotations

import csv
import json

import pytest

from tests.helpers import constant_policy_entry
from vpi_marl import policies
from vpi_marl.cli import main


def test_crowd_runs_the_episodes_and_writes_every_agents_row(capsys, tmp_path):
    out = tmp_path / "crowd"
    video = tmp_path / "crowd.gif"
    argv = [
        "crowd",
        "--episodes",
        "4",
        "--scenario",
        "crowd_crossing:lanes=2,parked_cars=1,pedestrians_near=2,pedestrians_far=1",
        "--out",
        str(out),
        "--video",
        str(video),
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "4 crowds of crowd_crossing(" in printed and "(3 pedestrians, 2 vehicles)" in printed
    assert "accepted gap, lane 2 from the kerb, median [s]" in printed
    assert video.stat().st_size > 0
    episodes = list(csv.DictReader(open(out / "episodes.csv")))
    pedestrians = list(csv.DictReader(open(out / "pedestrians.csv")))
    vehicles = list(csv.DictReader(open(out / "vehicles.csv")))
    assert len(episodes) == 4 and len(pedestrians) == 12 and len(vehicles) == 8
    assert {row["agent"] for row in pedestrians} == {f"pedestrian_{i}" for i in range(3)}
    assert len(json.loads(pedestrians[0]["post_encroachment_times"])) == 2
    assert all(float(row["appearance_time"]) >= float(row["spawn_time"]) for row in pedestrians)


def test_crowd_runs_one_controller_per_vehicle(capsys, tmp_path):
    argv = ["crowd", "--episodes", "2", "--vehicle", "mpc; idm", "--out", str(tmp_path)]
    assert main(argv) == 0
    assert "vehicle [mpc, idm], car following idm" in capsys.readouterr().out
    vehicles = list(csv.DictReader(open(tmp_path / "vehicles.csv")))
    assert [row["layer"] for row in vehicles] == ["mpc", "idm"] * 2


def test_crowd_summary_as_json_is_the_same_run_for_the_same_seed(capsys, tmp_path):
    argv = ["crowd", "--episodes", "3", "--seed", "4", "--json", "--out", str(tmp_path)]
    assert main(argv) == 0
    first = json.loads(capsys.readouterr().out)
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out) == first
    assert first["episodes"] == 3


def test_crowd_grid_runs_every_cell_of_the_papers_grid(capsys, tmp_path):
    assert main(["crowd", "--grid", "--episodes", "1", "--out", str(tmp_path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    cells = summary["cells"]
    assert len(cells) == 30 and summary["episodes"] == 30
    assert {(c["d_front"], c["vehicle_speed"]) for c in cells} == {
        (d, v) for d in (11.5, 16.5, 21.5, 26.5, 31.5, 36.5) for v in (2.0, 4.0, 6.0, 8.0, 10.0)
    }
    rows = list(csv.DictReader(open(tmp_path / "episodes.csv")))
    assert rows[0]["d_front"] == "11.5" and rows[0]["vehicle_speed"] == "2.0"


def test_crowd_predictor_flag_chooses_every_vehicles_predictor(capsys, tmp_path):
    runs = {}
    for predictor in ("constant_velocity", "kalman:sigma_a=0.3"):
        argv = ["crowd", "--episodes", "6", "--json", "--out", str(tmp_path)]
        assert main([*argv, "--predictor", predictor]) == 0
        runs[predictor] = json.loads(capsys.readouterr().out)
    assert main(["crowd", "--episodes", "6", "--json", "--out", str(tmp_path)]) == 0
    default = json.loads(capsys.readouterr().out)
    assert "predictor constant_velocity," in default["run"]
    assert default == runs["constant_velocity"]
    kalman = runs["kalman:sigma_a=0.3"]
    assert "predictor kalman(sigma_a=0.3)," in kalman["run"]
    speed = "vehicle mean speed, mean [m/s]"
    assert kalman[speed] != default[speed]


def test_crowd_pedestrian_flag_chooses_every_pedestrians_model(capsys, tmp_path):
    entry = constant_policy_entry("crowd_pedestrian", bias=[0.0, 0.5, 0.0, 0.0])
    path = policies.save_checkpoint(tmp_path / "p.npz", {"crowd_pedestrian": entry}, env={})
    argv = ["crowd", "--episodes", "3", "--json", "--out", str(tmp_path)]
    assert main([*argv, "--pedestrian", f"crowd_policy:checkpoint={path}"]) == 0
    walking = json.loads(capsys.readouterr().out)
    assert f"pedestrian crowd_policy(checkpoint={str(path)!r})," in walking["run"]
    assert main(argv) == 0
    default = json.loads(capsys.readouterr().out)
    assert "pedestrian social_force," in default["run"]
    waiting = "waiting time, mean [s]"
    assert walking[waiting] == 0.0 and default[waiting] > 0.0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--episodes", "0"], "--episodes 0: expected an integer >= 1"),
        (["--scenario", "paper_crossing"], "run it with vpi-marl episode or vpi-marl baseline"),
        (
            ["--scenario", "ncap_cpnco_50"],
            "run it with vpi-marl episode (vpi-marl baseline needs a scenario taking the "
            "options ['d_front', 'vehicle_speed']; the Euro NCAP tests run with vpi-marl ncap)",
        ),
        (["--fps", "5"], "--fps 5 without --video"),
        (["--set", "lane_width=4.0"], "--set lane_width = 4.0: a crowd's road is its scenario's"),
        (["--set", "num_lanes=3"], "set the scenario's lanes and lane_width"),
        (["--scenario", "crowd_crossing:speed_max=40"], "speed_min = 6.0, speed_max = 40.0"),
        (["--scenario", "crowd_crossing:lanes=9"], "lanes = 9"),
        (["--vehicle", "learned"], "vehicle = 'learned' takes RL actions"),
        (["--vehicle", "oac;idm;mpc"], "3 specs for 2 vehicles"),
        (["--predictor", "learned"], "predictor = 'learned' takes RL actions"),
        (["--predictor", "nonesuch"], "predictor = 'nonesuch' is not registered"),
        (["--predictor", "kalman:sigma_a=-1"], "sigma_a = -1: must be > 0"),
        (["--pedestrian", "ppo"], "pedestrian = 'ppo' has no crowd form"),
        (["--pedestrian", "learned"], "pedestrian = 'learned' takes RL actions"),
    ],
)
def test_crowd_refuses_bad_input_naming_it(capsys, tmp_path, argv, message):
    assert main(["crowd", "--out", str(tmp_path), *argv]) == 2
    assert message in capsys.readouterr().err
