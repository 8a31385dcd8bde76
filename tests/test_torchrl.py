"""TorchRL training (examples/train_torchrl.py), policy checkpoints and ``vpi-marl evaluate``."""

import csv
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch", reason="needs the rl extra: pip install 'vpi-marl[rl]'")
pytest.importorskip("torchrl", reason="needs the rl extra: pip install 'vpi-marl[rl]'")

import torch

from vpi_marl import crossing_v0, policies
from vpi_marl.cli import main
from vpi_marl.experiments import store
from vpi_marl.experiments.baseline import ExperimentConfig, run_experiment
from vpi_marl.params import make_params
from vpi_marl.simulation import Simulation, sample_scenario

SCRIPT = Path(__file__).parent.parent / "examples" / "train_torchrl.py"


def _load_script():
    spec = importlib.util.spec_from_file_location("train_torchrl", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["train_torchrl"] = module
    spec.loader.exec_module(module)
    return module


T = _load_script()

TINY = [
    "--frames", "200", "--frames-per-batch", "100", "--envs", "2", "--epochs", "1",
    "--minibatch-size", "50", "--warmup-frames", "40", "--checkpoint-every", "1", "--hidden", "16",
]  # fmt: skip


@pytest.fixture(scope="module")
def trained_both(tmp_path_factory):
    """Two iterations on both roles with a centralised critic: collection + PPO updates."""
    out = tmp_path_factory.mktemp("train-both")
    args = T.parse_args([*TINY, "--roles", "both", "--critic", "centralised", "--out", str(out)])
    torch_threads = torch.get_num_threads()
    try:
        final = T.train(args)
    finally:
        torch.set_num_threads(torch_threads)
    return out, final


def test_training_on_both_roles_writes_metrics_curve_and_checkpoints(trained_both):
    out, final = trained_both
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [int(r["frames"]) for r in rows] == [100, 200]
    for row in rows:
        for role in ("pedestrian", "vehicle"):
            assert math.isfinite(float(row[f"loss_objective_{role}"]))
            assert math.isfinite(float(row[f"loss_critic_{role}"]))
    assert (out / "learning_curve.png").stat().st_size > 1000
    assert final == out / "final.pt"
    first = policies.load_checkpoint(out / "checkpoint_100.pt")
    last = policies.load_checkpoint(final)
    assert set(last.policies) == {"pedestrian", "vehicle"}
    assert last.training["algorithm"] == "MAPPO"
    assert last.env["pedestrian"] == last.env["vehicle"] == "learned"
    for role in ("pedestrian", "vehicle"):  # the PPO update changed every actor
        before, after = first.policy(role).layers[0][0], last.policy(role).layers[0][0]
        assert not np.array_equal(before, after)


def test_checkpoint_reproduces_the_deterministic_torchrl_actor(tmp_path):
    roles = ["pedestrian", "vehicle"]
    kwargs = T.env_kwargs(roles, "paper", "oac", {})
    env = T.make_env(kwargs, roles, False, 1, "serial", 0)
    data = env.rollout(30, break_when_any_done=False)
    env.close()
    args = T.parse_args([])
    probe = crossing_v0.parallel_env(**kwargs)
    models = T.build_roles(
        roles, {r: probe.action_space(r) for r in roles}, data, False, [16, 16], args
    )
    with torch.no_grad():  # move away from the symmetric initial weights
        for m in models:
            for p in m.actor_net.parameters():
                p.add_(0.3 * torch.randn_like(p))
    path = T.save(tmp_path / "p.pt", models, {r: probe.action_space(r) for r in roles}, kwargs, {})
    checkpoint = policies.load_checkpoint(path)
    acted = T.deterministic_actions(models, data.clone())
    for role in roles:
        observations = data.get((role, "observation")).reshape(
            -1, data.get((role, "observation")).shape[-1]
        )
        expected = acted.get((role, "action")).reshape(observations.shape[0], -1).numpy()
        got = np.array([checkpoint.policy(role).act(obs.tolist()) for obs in observations])
        np.testing.assert_allclose(got, expected, atol=1e-5)


def test_policy_layers_drive_the_simulation_as_the_env_does(trained_both):
    """The same policy on the env's observations and inside a Simulation: one trajectory."""
    _, final = trained_both
    vehicle = policies.load_policy(final, "vehicle")
    params = make_params("paper")
    options = {
        "d_front": 16.5,
        "vehicle_speed": 8.0,
        "gap_threshold": 3.0,
        "ped_desired_speed": 1.4,
    }
    env = crossing_v0.parallel_env(pedestrian="social_force", infos="episode")
    obs, _ = env.reset(seed=0, options=options)
    while env.agents:
        obs, _, _, _, infos = env.step(
            {"vehicle": np.array(vehicle.act(obs["vehicle"]), np.float32)}
        )
    layers = policies.policy_layers(params, {"vehicle_policy": str(final)}, "constant_velocity")
    sim = Simulation(params, layers)
    sim.reset(sample_scenario(params, np.random.default_rng(0), options))
    for _ in range(params.n_steps):
        if sim.step() or sim.world.t >= infos["vehicle"]["t"] - 1e-9:
            break
    metrics = sim.metrics()
    assert metrics["vehicle_layer"] == f"policy:{final}"
    assert metrics["mean_speed"] == pytest.approx(infos["vehicle"]["mean_speed"], abs=1e-4)
    assert metrics["min_distance"] == pytest.approx(infos["vehicle"]["min_distance"], abs=1e-4)


def test_evaluate_round_trip_puts_the_learned_condition_next_to_the_baselines(
    trained_both, tmp_path
):
    _, final = trained_both
    config = ExperimentConfig(
        episodes=2,
        d_fronts=(21.5,),
        speeds=(2.0, 10.0),
        controllers=("oac",),
        learned={"ppo": {"vehicle_policy": str(final)}, "ppo-both": {
            "vehicle_policy": str(final), "pedestrian_policy": str(final)},
            "ppo-ped": {"pedestrian_policy": str(final), "vehicle": "vkc"}},
    )  # fmt: skip
    summary = run_experiment(config, tmp_path / "run", workers=2)  # in pool workers
    assert summary.ran == 16 and summary.failed == 0
    connection = store.connect(tmp_path / "run")
    rows = list(store.read_rows(connection))
    connection.close()
    by = {}
    for row in rows:
        by.setdefault((row["d_front"], row["speed"], row["replicate"]), {})[row["controller"]] = row
    for episode in by.values():  # common random numbers: the same pedestrian draws
        assert len({(r["gap_threshold"], r["ped_desired_speed"]) for r in episode.values()}) == 1
        assert set(episode) == {"oac", "ppo", "ppo-both", "ppo-ped"}
    assert main(["report", str(tmp_path / "run")]) == 0
    report = (tmp_path / "run" / "report.md").read_text()
    assert "| ppo (learned) |" in report and "| ppo-both (learned) |" in report


def test_evaluate_cli_runs_and_prints_the_summary(trained_both, tmp_path, capsys):
    _, final = trained_both
    argv = ["evaluate", "--vehicle-policy", str(final), "--episodes", "1", "--d-front", "21.5"]
    argv += ["--speeds", "4", "--controllers", "vkc", "--workers", "1", "--out", str(tmp_path)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "learned" in out and "vkc" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["evaluate"], "give --vehicle-policy and/or --pedestrian-policy"),
        (["evaluate", "--vehicle-policy", "missing.pt"], "'missing.pt': no such file"),
        (["evaluate", "--vehicle-policy", "{garbage}"], "not readable"),
        (["evaluate", "--pedestrian-policy", "{vehicle_only}"], "holds no pedestrian policy"),
        (["evaluate", "--vehicle-policy", "{vehicle_only}", "--vehicle", "oac"], "--vehicle names"),
        (["evaluate", "--vehicle-policy", "{vehicle_only}", "--controllers", "oac",
          "--name", "oac"], "also a controller"),
    ],
)  # fmt: skip
def test_evaluate_cli_errors(argv, message, tmp_path, capsys, trained_both):
    garbage = tmp_path / "garbage.pt"
    garbage.write_text("not a checkpoint")
    vehicle_only = tmp_path / "vehicle.pt"
    checkpoint = policies.load_checkpoint(trained_both[1])
    entry = {
        "observation_size": 11,
        "action_size": 1,
        "obs_loc": checkpoint.policy("vehicle").obs_loc,
        "obs_scale": checkpoint.policy("vehicle").obs_scale,
        "activation": "tanh",
        "layers": [{"weight": w, "bias": b} for w, b in checkpoint.policy("vehicle").layers],
        "action_low": checkpoint.policy("vehicle").action_low,
        "action_high": checkpoint.policy("vehicle").action_high,
    }
    policies.save_checkpoint(vehicle_only, {"vehicle": entry}, env={"preset": "paper"})
    argv = [a.format(garbage=garbage, vehicle_only=vehicle_only) for a in argv]
    assert main([*argv, "--out", str(tmp_path / "run")]) == 2
    assert message in capsys.readouterr().err


def test_invalid_policy_entries_are_refused_with_the_reason():
    good = _zero_vehicle_entry()
    assert policies.Policy.from_dict("vehicle", good).act([0.0] * 11) == [0.0]
    cases = [
        ("cyclist", {}, "role 'cyclist'"),
        ("vehicle", {"activation": "gelu"}, "activation 'gelu'"),
        ("vehicle", {"obs_scale": np.zeros(11)}, "obs_scale must be > 0"),
        ("vehicle", {"layers": [{"weight": np.zeros((4, 11)), "bias": np.zeros(4)}]}, "4 outputs"),
        ("vehicle", {"layers": [{"weight": np.ones((2, 10)), "bias": np.ones(2)}]}, "(2, 11)"),
        ("pedestrian", {}, "expected 10/2"),
    ]  # fmt: skip
    for role, change, message in cases:
        with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
            policies.Policy.from_dict(role, {**good, **change})
    with pytest.raises(ValueError, match="missing key 'layers'"):
        policies.Policy.from_dict("vehicle", {k: v for k, v in good.items() if k != "layers"})


def _zero_vehicle_entry():
    """A vehicle policy entry whose action is always 0."""
    return {
        "observation_size": 11,
        "action_size": 1,
        "obs_loc": np.zeros(11),
        "obs_scale": np.ones(11),
        "activation": "tanh",
        "layers": [{"weight": np.zeros((2, 11)), "bias": np.zeros(2)}],
        "action_low": [-7.0],
        "action_high": [7.0],
    }


def _zero_vehicle_checkpoint(path, **env):
    env = {"preset": "paper", "pedestrian": "social_force", "vehicle": "learned", **env}
    return policies.save_checkpoint(path, {"vehicle": _zero_vehicle_entry()}, env=env)


def test_evaluate_applies_the_training_overrides_but_not_its_grid(tmp_path, recwarn):
    trained = {"time_limit": 1.5, "d_safe": 2.5}
    grid = {"d_front_grid": [11.5], "speed_grid": [4.0]}
    path = _zero_vehicle_checkpoint(tmp_path / "v.pt", **trained, **grid)
    argv = ["evaluate", "--vehicle-policy", str(path), "--episodes", "1", "--speeds", "10"]
    argv += ["--controllers", "vkc", "--workers", "1", "--out", str(tmp_path / "run")]
    assert main(argv) == 0
    assert not [w for w in recwarn if "trained" in str(w.message)]
    connection = store.connect(tmp_path / "run")
    try:
        config = store.load_config(connection)
        rows = list(store.read_rows(connection))
    finally:
        connection.close()
    assert config["overrides"] == trained
    assert config["d_fronts"] == list(make_params("paper").d_front_grid)
    assert {row["speed"] for row in rows} == {10.0}
    assert max(row["steps"] for row in rows) <= 15  # time_limit = 1.5 s


def test_evaluate_set_replaces_a_training_override_with_a_warning(tmp_path):
    path = _zero_vehicle_checkpoint(tmp_path / "v.pt", time_limit=1.5)
    argv = ["evaluate", "--vehicle-policy", str(path), "--episodes", "1", "--speeds", "10"]
    argv += ["--d-front", "21.5", "--controllers", "vkc", "--workers", "1"]
    argv += ["--out", str(tmp_path / "run"), "--set", "time_limit=1.0", "--set", "d_safe=2.5"]
    with pytest.warns(RuntimeWarning, match=r"--set time_limit=1.0 replaces time_limit = 1.5"):
        assert main(argv) == 0
    connection = store.connect(tmp_path / "run")
    try:
        assert store.load_config(connection)["overrides"] == {"time_limit": 1.0, "d_safe": 2.5}
    finally:
        connection.close()


def test_evaluate_refuses_checkpoints_trained_with_different_values(tmp_path, capsys):
    vehicle = _zero_vehicle_checkpoint(tmp_path / "v.pt", time_limit=1.5)
    pedestrian = tmp_path / "p.pt"
    entry = {
        "observation_size": 10,
        "action_size": 2,
        "obs_loc": np.zeros(10),
        "obs_scale": np.ones(10),
        "activation": "tanh",
        "layers": [{"weight": np.zeros((4, 10)), "bias": np.zeros(4)}],
        "action_low": [-2.0, -2.0],
        "action_high": [2.0, 2.0],
    }
    policies.save_checkpoint(pedestrian, {"pedestrian": entry}, env={"time_limit": 2.0})
    argv = ["evaluate", "--vehicle-policy", str(vehicle), "--pedestrian-policy", str(pedestrian)]
    assert main([*argv, "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "with time_limit = 2.0; choose one with --set time_limit=VALUE" in err


def test_command_line_overrides_become_env_parameters(capsys):
    args = T.parse_args(["--d-front", "11.5,21.5", "--speeds", "4", "--set", "d_safe=2.5"])
    assert T.overrides_of(args) == {
        "d_safe": 2.5,
        "d_front_grid": [11.5, 21.5],
        "speed_grid": [4.0],
    }
    assert args.torch_threads == 1 and args.vehicle_controller == "oac"
    kwargs = T.env_kwargs(["vehicle"], args.preset, args.vehicle_controller, T.overrides_of(args))
    assert kwargs["pedestrian"] == "social_force" and kwargs["vehicle"] == "learned"
    assert crossing_v0.parallel_env(**kwargs).params.d_front_grid == (11.5, 21.5)
    for argv, message in (
        (["--set", "d_safe"], "argument --set: override 'd_safe': expected NAME=VALUE"),
        (["--d-front", "11.5,x"], "argument --d-front: '11.5,x': expected numbers"),
        (["--preset", "table1"], "argument --preset: invalid choice"),
        (["--minibatch-size", "0"], "--minibatch-size = 0: must be >= 1"),
    ):
        with pytest.raises(SystemExit):
            T.parse_args(argv)
        assert message in capsys.readouterr().err
