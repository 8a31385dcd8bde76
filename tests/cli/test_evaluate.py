"""``vpi-marl evaluate``: a trained policy as one more condition, its checkpoint's settings."""

import warnings

import pytest

pytest.importorskip("torch", reason="needs the rl extra: pip install 'vpi-marl[rl]'")

from tests.experiments.helpers import config_of, rows_of
from tests.helpers import constant_policy_entry
from vpi_marl import policies
from vpi_marl.cli import main
from vpi_marl.kinds import DEFAULT_LAYERS
from vpi_marl.params import make_params
from vpi_marl.testing import check_layer

ONE_CELL = ["--episodes", "1", "--d-front", "21.5", "--speeds", "10", "--workers", "1"]


def vehicle_checkpoint(path, **env):
    env = {"preset": "paper", "pedestrian": "social_force", "vehicle": "learned", **env}
    return policies.save_checkpoint(path, {"vehicle": constant_policy_entry("vehicle")}, env=env)


def pedestrian_checkpoint(path, **env):
    return policies.save_checkpoint(
        path, {"pedestrian": constant_policy_entry("pedestrian")}, env=env
    )


def test_a_vehicle_policy_is_a_condition_of_the_policy_layer(tmp_path, capsys):
    path = vehicle_checkpoint(tmp_path / "v.pt")
    out = tmp_path / "run"
    argv = ["evaluate", "--vehicle-policy", str(path), *ONE_CELL, "--controllers", "vkc"]
    assert main([*argv, "--out", str(out), "--name", "ppo"]) == 0
    conditions = config_of(out)["conditions"]
    assert list(conditions) == ["vkc", "ppo"]
    assert conditions["ppo"] == {**DEFAULT_LAYERS, "vehicle": policies.policy_spec(path)}
    assert {row["condition"] for row in rows_of(out)} == {"vkc", "ppo"}
    printed = capsys.readouterr().out
    assert "ppo" in printed and "vkc" in printed
    report = (out / "report.md").read_text()
    layers = f"| constant_velocity | policy(checkpoint='{path}') | longitudinal |"
    assert f"| ppo | time_gap | social_force | point_mass {layers}" in report


def test_a_pedestrian_policy_faces_the_base_vehicle_layer(tmp_path):
    path = pedestrian_checkpoint(tmp_path / "p.pt")
    out = tmp_path / "run"
    argv = ["evaluate", "--pedestrian-policy", str(path), *ONE_CELL, "--out", str(out)]
    argv += ["--condition", "mpc=vehicle=mpc", "--vehicle", "vkc", "--predictor", "kalman"]
    assert main(argv) == 0
    conditions = config_of(out)["conditions"]
    assert conditions["learned"]["pedestrian"] == policies.policy_spec(path)
    assert conditions["learned"]["vehicle"] == "vkc"
    assert conditions["learned"]["predictor"] == conditions["mpc"]["predictor"] == "kalman"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        ([], "give --vehicle-policy and/or --pedestrian-policy"),
        (["--vehicle-policy", "missing.pt"], "'missing.pt': no such file"),
        (["--pedestrian-policy", "{vehicle}"], "holds no pedestrian policy"),
        (["--vehicle-policy", "{vehicle}", "--vehicle", "oac"], "--vehicle names the controller"),
        (["--vehicle-policy", "{vehicle}", "--controllers", "oac", "--name", "oac"],
         "also a controller"),
        (["--vehicle-policy", "{vehicle}", "--name", "a/b"], "condition name 'a/b'"),
        (["--vehicle-policy", "{vehicle}", "--condition", "x"], "expected NAME=KIND=SPEC"),
    ],
)  # fmt: skip
def test_evaluate_errors(tmp_path, capsys, argv, message):
    vehicle = vehicle_checkpoint(tmp_path / "v.pt")
    argv = [a.format(vehicle=vehicle) for a in argv]
    assert main(["evaluate", *argv, "--out", str(tmp_path / "run")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_evaluate_applies_the_training_overrides_but_not_its_grid(tmp_path, recwarn, capsys):
    trained = {"time_limit": 1.5, "d_safe": 2.5}
    grid = {"d_front_grid": [11.5], "speed_grid": [4.0]}
    path = vehicle_checkpoint(tmp_path / "v.pt", **trained, **grid)
    argv = ["evaluate", "--vehicle-policy", str(path), "--episodes", "1", "--speeds", "10"]
    argv += ["--controllers", "vkc", "--workers", "1", "--out", str(tmp_path / "run")]
    assert main(argv) == 0
    assert (
        "every condition, the baselines' included, runs with the parameters the policy was "
        "trained with: d_safe = 2.5, time_limit = 1.5 (--set NAME=VALUE replaces one)"
    ) in capsys.readouterr().out
    assert not [w for w in recwarn if "trained" in str(w.message)]
    config = config_of(tmp_path / "run")
    assert config["overrides"] == trained
    assert config["d_fronts"] == list(make_params("paper").d_front_grid)
    rows = rows_of(tmp_path / "run")
    assert {row["speed"] for row in rows} == {10.0}
    assert max(row["steps"] for row in rows) <= 15  # time_limit = 1.5 s


def test_evaluate_set_and_the_file_replace_a_training_override_with_a_warning(tmp_path, capsys):
    path = vehicle_checkpoint(tmp_path / "v.pt", time_limit=1.5, d_safe=2.0)
    exp = tmp_path / "exp.toml"
    exp.write_text("[overrides]\nd_safe = 3.0\n")
    argv = ["evaluate", "--vehicle-policy", str(path), *ONE_CELL, "--controllers", "vkc"]
    argv += ["--out", str(tmp_path / "run"), "--set", "time_limit=1.0", "--config", str(exp)]
    with pytest.warns(RuntimeWarning) as warned:
        assert main(argv) == 0
    messages = [str(w.message) for w in warned]
    assert "runs with the parameters the policy was trained with" not in capsys.readouterr().out
    assert any(m.startswith("--set time_limit=1.0 replaces time_limit = 1.5") for m in messages)
    assert any(m.startswith(f"{exp}: overrides.d_safe=3.0 replaces d_safe = 2.0") for m in messages)
    assert config_of(tmp_path / "run")["overrides"] == {"time_limit": 1.0, "d_safe": 3.0}


def test_evaluate_takes_the_checkpoints_preset_unless_given(tmp_path):
    path = vehicle_checkpoint(tmp_path / "v.pt", preset="reference")
    argv = ["evaluate", "--vehicle-policy", str(path), *ONE_CELL, "--controllers", "vkc"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    assert config_of(tmp_path / "a")["preset"] == "reference"
    with pytest.warns(RuntimeWarning, match="trained on preset 'reference', evaluated on 'paper'"):
        assert main([*argv, "--preset", "paper", "--out", str(tmp_path / "b")]) == 0


def test_evaluate_refuses_checkpoints_trained_with_different_values(tmp_path, capsys):
    vehicle = vehicle_checkpoint(tmp_path / "v.pt", time_limit=1.5)
    pedestrian = pedestrian_checkpoint(tmp_path / "p.pt", time_limit=2.0)
    argv = ["evaluate", "--vehicle-policy", str(vehicle), "--pedestrian-policy", str(pedestrian)]
    assert main([*argv, "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "with time_limit = 2.0; choose one with --set time_limit=VALUE" in err


def test_a_checkpoint_written_again_at_the_same_path_is_loaded_again(tmp_path):
    path = vehicle_checkpoint(tmp_path / "vehicle.pt")
    first = policies.load_policy(path, "vehicle")
    assert policies.load_policy(path, "vehicle") is first  # loaded once
    entry = constant_policy_entry("vehicle") | {"action_low": [-3.0], "action_high": [3.0]}
    policies.save_checkpoint(path, {"vehicle": entry}, env={})
    again = policies.load_policy(path, "vehicle")
    assert again is not first
    assert list(again.action_high) == [3.0]


def test_evaluate_warns_for_a_layer_other_than_the_checkpoints(tmp_path):
    path = pedestrian_checkpoint(tmp_path / "p.pt", pedestrian="learned", vehicle="mpc")
    argv = ["evaluate", "--pedestrian-policy", str(path), *ONE_CELL, "--controllers", "vkc"]
    with pytest.warns(RuntimeWarning) as caught:
        assert main([*argv, "--out", str(tmp_path / "run")]) == 0
    messages = [str(w.message) for w in caught if "was trained with" in str(w.message)]
    assert messages == [
        f"{path} was trained with vehicle = 'mpc', the 'learned' condition runs 'oac' (give "
        "--layer vehicle=mpc to evaluate it as trained)"
    ]
    argv += ["--vehicle", "mpc", "--out", str(tmp_path / "as-trained")]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(argv) == 0


@pytest.mark.parametrize(
    ("role", "checkpoint"), [("vehicle", vehicle_checkpoint), ("pedestrian", pedestrian_checkpoint)]
)
def test_the_policy_layers_keep_their_roles_contract(tmp_path, role, checkpoint):
    path = checkpoint(tmp_path / f"{role}.pt")
    check_layer(role, policies.policy_spec(path), episodes=2)
