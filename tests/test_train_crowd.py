"""examples/train_crowd_torchrl.py: PPO on vpi_marl.torchrl.CrowdCrossingEnv, and its evaluation."""

import importlib.util
import json
import sys
import types
from pathlib import Path

import pytest

pytest.importorskip("torch", reason="needs the rl extra: pip install 'vpi-marl[rl]'")
pytest.importorskip("torchrl", reason="needs the rl extra: pip install 'vpi-marl[rl]'")

import numpy as np
import torch

from vpi_marl import policies
from vpi_marl.cli import main

EXAMPLES = Path(__file__).parent.parent / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


if "train_torchrl" not in sys.modules:
    _load("train_torchrl")
C = _load("train_crowd_torchrl")

TINY = [
    "--frames", "256", "--frames-per-batch", "128", "--envs", "8", "--epochs", "1",
    "--minibatch-size", "64", "--warmup-frames", "32", "--hidden", "16", "--eval-episodes", "6",
]  # fmt: skip


def _train(tmp_path, *flags):
    threads = torch.get_num_threads()
    try:
        args = C.parse_args([*TINY, *flags, "--out", str(tmp_path)])
        return args, C.train(args)
    finally:
        torch.set_num_threads(threads)


@pytest.mark.parametrize(
    ("learn", "flags"), [("vehicles", []), ("pedestrians", []), ("all", ["--mask-ended"])]
)
def test_a_tiny_run_trains_every_group_and_writes_its_outputs(tmp_path, learn, flags):
    args, evaluation = _train(tmp_path, "--learn", learn, *flags)
    rows = (tmp_path / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + 2  # the header, two iterations
    for role in C.LEARN[learn]:
        assert f"return_{role}" in rows[0] and f"loss_objective_{role}" in rows[0]
    state = torch.load(tmp_path / "training_state.pt")
    assert sorted(state) == sorted(C.LEARN[learn])
    assert (tmp_path / "learning_curve.png").stat().st_size > 1000
    stored = json.loads((tmp_path / "evaluation.json").read_text())
    assert stored["learned"]["episodes"] == stored["built_in"]["episodes"] == 6
    assert stored["learned"]["vehicles"] == 6 * 2 and stored["learned"]["pedestrians"] == 6 * 6
    again = C.summarise(C.built_in_crowds(C.env_kwargs(args), 6, seed=args.eval_seed))
    assert evaluation["built_in"] == again  # the built-in layers on the evaluation's crowds
    checkpoint = policies.load_checkpoint(tmp_path / "final.npz")
    assert sorted(checkpoint.policies) == sorted(f"crowd_{role}" for role in C.LEARN[learn])
    assert checkpoint.env == json.loads(json.dumps(C.env_kwargs(args)))


def test_the_trained_vehicles_drive_vpi_marl_crowd_as_crowd_policy(tmp_path, capsys):
    args, _ = _train(tmp_path / "run", "--learn", "vehicles")
    kwargs = C.env_kwargs(args)
    env = C.CrowdCrossingEnv(2, **kwargs)
    space = {"vehicle": env.base.action_space("vehicle_0")}
    rollout = env.rollout(5, break_when_any_done=False)
    models = C.build_roles(["vehicle"], space, rollout, False, [16], args)
    sys.modules["train_torchrl"].load_training_state(tmp_path / "run" / "training_state.pt", models)
    observations = rollout.get(("vehicle", "observation"))
    data = C.deterministic_actions(
        models, C.TensorDict({"vehicle": {"observation": observations}}, [2, 5])
    )
    policy = policies.load_policy(tmp_path / "run" / "final.npz", "crowd_vehicle")
    np.testing.assert_allclose(  # the numpy policy is the trained actor
        policy.act_batch(observations.numpy()),
        data.get(("vehicle", "action")).numpy(),
        rtol=1e-5,
        atol=1e-5,
    )
    spec = f"crowd_policy:checkpoint={tmp_path / 'run' / 'final.npz'}"
    assert main(["crowd", "--episodes", "2", "--vehicle", spec, "--out", str(tmp_path / "c")]) == 0
    assert "crowd_policy" in capsys.readouterr().out


def test_the_steps_of_agents_that_had_ended_add_nothing_to_the_policys_loss():
    done = torch.tensor([[[False], [True]], [[False], [False]], [[True], [True]]])
    advantage = torch.tensor([[[1.0], [9.0]], [[2.0], [4.0]], [[-7.0], [5.0]]])
    data = C.TensorDict({"vehicle": {"done": done, "advantage": advantage}}, batch_size=[3])
    C.mask_ended_steps(data, types.SimpleNamespace(role="vehicle"))
    out = data.get(("vehicle", "advantage"))
    assert (out[done] == 0).all()
    live = torch.tensor([1.0, 2.0, 4.0])
    assert torch.allclose(out[~done], (live - live.mean()) / live.std())


def test_the_evaluation_runs_the_same_crowds_twice():
    args = C.parse_args(TINY)
    kwargs = C.env_kwargs(args)
    env = C.CrowdCrossingEnv(2, **kwargs)
    space = {"vehicle": env.base.action_space("vehicle_0")}
    warmup = env.rollout(3, break_when_any_done=False)
    models = C.build_roles(["vehicle"], space, warmup, False, [8], args)
    learned = C.learned_crowds(models, kwargs, 5, seed=7)
    built_in = C.built_in_crowds(kwargs, 5, seed=7)
    draws = {
        "pedestrians": ("from_far_side", "spawn_time", "desired_speed", "gap_threshold"),
        "vehicles": ("lane", "desired_speed"),
    }
    for a, b in zip(learned, built_in, strict=True):  # the same road users in each row
        for role, keys in draws.items():
            assert [[u[k] for k in keys] for u in a[role]] == [
                [u[k] for k in keys] for u in b[role]
            ]
    assert [v["layer"] for v in built_in[0]["vehicles"]] == ["oac", "oac"]
    assert C.learned_crowds(models, kwargs, 5, seed=7) == learned  # deterministic


def test_the_built_in_crowds_are_vpi_marl_crowds(tmp_path, capsys):
    args = C.parse_args([*TINY, "--vehicle", "mpc"])
    built_in = C.summarise(C.built_in_crowds(C.env_kwargs(args), 6, seed=3))
    main(
        [
            "crowd",
            "--episodes",
            "6",
            "--seed",
            "3",
            "--vehicle",
            "mpc",
            "--json",
            "--out",
            str(tmp_path),
        ]
    )
    printed = json.loads(capsys.readouterr().out)
    assert {k: printed[k] for k in built_in} == json.loads(json.dumps(built_in))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenario", "paper_crossing"], "a one-on-one scenario; train it with train_torchrl"),
        (["--scenario", "crowd_crossing:lanes=0"], "lanes = 0"),
        (["--vehicle", "nope"], "vehicle = 'nope' is not registered"),
        (["--eval-episodes", "0"], "--eval-episodes = 0: must be >= 1"),
        (["--time-limit", "-1"], "--time-limit = -1.0: must be finite and > 0"),
        (["--learn", "cars"], "invalid choice: 'cars'"),
        (["--eval-seed", "0"], "--eval-seed = 0: the training's --seed"),
        (["--envs", "3"], "--frames-per-batch = 16384: must be a multiple of --envs = 3"),
        (["--imitate", "learned"], "--imitate = 'learned' takes RL actions"),
        (["--imitate", "nope"], "--imitate = 'nope': vehicle = 'nope' is not registered"),
        (["--imitate", "oac", "--learn", "pedestrians"], "--imitate clones a vehicle layer"),
        (["--imitate-rounds", "2"], "--imitate-rounds needs --imitate (the teacher)"),
        (["--imitate", "oac", "--imitate-decay", "0"], "--imitate-decay = 0.0: must be in (0, 1]"),
        (["--critic-warmup", "2"], "--critic-warmup = 2 needs --imitate"),
    ],
)
def test_bad_flags_are_refused_naming_them(argv, message, capsys):
    with pytest.raises(SystemExit):
        C.parse_args(argv)
    assert message in capsys.readouterr().err


# -- behaviour cloning before PPO (--imitate) ----------------------------------------------
def lockstep_demonstrations(args, steps, driver=None):
    """What ``collect`` must give: the same crowds stepped here, each vehicle still in its
    episode recorded with its observation before the step and its layers' command of it,
    until a row's episode ends (``collect`` then restarts it): the steps taken, and those."""
    sim = C.CrowdDemonstrations("oac", C.env_kwargs(args), args).crowd(driver is not None)
    observations, labels = [], []
    for _ in range(steps):
        if not sim.running.all():
            break
        observed = C.vehicle_observations(sim)
        live = sim.running[:, None] & ~sim.vehicle_done()
        if driver is not None:
            sim.set_actions(vehicles=driver(observed)[..., 0])
        sim.step()
        observations.append(observed[live])
        labels.append(np.clip(sim.layer_command, sim.params.u_min, sim.params.u_max)[live][:, None])
    return len(observations), np.concatenate(observations), np.concatenate(labels)


def test_the_teachers_demonstrations_label_each_live_vehicle_with_its_command():
    args = C.parse_args([*TINY, "--imitate", "oac", "--imitate-frames", "240"])  # 30 steps
    observations, labels = C.CrowdDemonstrations("oac", C.env_kwargs(args), args).collect()
    steps, *expected = lockstep_demonstrations(args, 30)
    assert steps == 30
    np.testing.assert_array_equal(observations.numpy(), expected[0].astype(np.float32))
    np.testing.assert_array_equal(labels.numpy(), expected[1].astype(np.float32))
    assert observations.shape[1:] == (39,) and len(observations) > 0
    assert float(labels.min()) < -1.0  # OAC brakes for the crowd in some of them


def test_the_teachers_command_is_what_it_drove_with():
    """Replayed as a learned vehicle's actions, ``layer_command`` drives the same crowds."""
    args = C.parse_args([*TINY, "--imitate", "oac"])
    source = C.CrowdDemonstrations("oac", C.env_kwargs(args), args)
    teacher, replay = source.crowd(False), source.crowd(True)
    for _ in range(30):
        np.testing.assert_array_equal(
            C.vehicle_observations(teacher), C.vehicle_observations(replay)
        )
        teacher.step()
        replay.set_actions(vehicles=teacher.layer_command)
        replay.step()
        np.testing.assert_array_equal(teacher.world.veh_v, replay.world.veh_v)


def test_dagger_labels_the_states_the_actor_visits_with_the_teachers_commands():
    def accelerate(observed):
        return np.full((*observed.shape[:2], 1), 3.0)

    steps, *expected = lockstep_demonstrations(
        C.parse_args([*TINY, "--imitate", "oac"]), 30, accelerate
    )
    assert steps >= 10  # until the first crowd ends
    args = C.parse_args([*TINY, "--imitate", "oac", "--imitate-frames", str(8 * steps)])
    observations, labels = C.CrowdDemonstrations("oac", C.env_kwargs(args), args).collect(
        accelerate
    )
    np.testing.assert_array_equal(observations.numpy(), expected[0].astype(np.float32))
    np.testing.assert_array_equal(labels.numpy(), expected[1].astype(np.float32))
    speeds = observations[:, 1].numpy()  # own speed: the accelerating actor's crowds
    assert speeds.max() > 8.0 and float(labels.min()) < 0.0  # where OAC would brake


def test_a_tiny_run_clones_the_teacher_then_trains(tmp_path, capsys):
    flags = ["--imitate", "oac", "--imitate-frames", "200", "--imitate-rounds", "2"]
    _train(tmp_path, *flags, "--imitate-weight", "1", "--critic-warmup", "1")
    printed = capsys.readouterr().out
    assert "cloning oac, round 1," in printed and "cloning oac, round 2," in printed
    rows = (tmp_path / "metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    weights = [row.split(",")[header.index("imitation_weight")] for row in rows[1:]]
    assert [float(w) for w in weights] == [0.0, 1.0]  # the critic's warm-up, then PPO
