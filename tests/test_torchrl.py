"""TorchRL: the default env in its PettingZoo wrapper, training on the native batched env
(examples/train_torchrl.py) and the trained policies as layers."""

import csv
import importlib.util
import math
import re
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch", reason="needs the rl extra: pip install 'vpi-marl[rl]'")
pytest.importorskip("torchrl", reason="needs the rl extra: pip install 'vpi-marl[rl]'")

import torch
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

import vpi_marl
from tests.helpers import constant_policy_entry
from vpi_marl import crossing_v0, policies
from vpi_marl.batched.engine import BatchedSimulation
from vpi_marl.cli import main
from vpi_marl.observations import Observer, as_rows
from vpi_marl.params import make_params
from vpi_marl.phases import Phase
from vpi_marl.scenario import sample_scenario
from vpi_marl.simulation import Simulation, build_layers
from vpi_marl.torchrl import CrossingEnv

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


# -- the default env in TorchRL's PettingZoo wrapper ---------------------------------------
def _wrapped(env):
    with warnings.catch_warnings():  # the wrapper warns for any untested PettingZoo release
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        return PettingZooWrapper(env)


def test_the_default_env_builds_and_rolls_out_in_torchrls_wrapper():
    env = _wrapped(crossing_v0.parallel_env())  # the default constructor, nothing else
    try:
        assert env.group_map == {"pedestrian": ["pedestrian"], "vehicle": ["vehicle"]}
        env.set_seed(0)
        data = env.rollout(200)  # to the episode's end (at most the 100-step time limit)
        steps = data.shape[0]
        assert 1 <= steps <= make_params("paper").n_steps
        assert bool(data.get(("next", "done"))[-1].all())
        for role, (observations, actions) in {"pedestrian": (10, 2), "vehicle": (11, 1)}.items():
            assert data.get((role, "observation")).shape == (steps, 1, observations)
            assert data.get((role, "action")).shape == (steps, 1, actions)
            info = data.get(("next", role, "info"))
            assert set(info.keys()) >= set(crossing_v0.STEP_INFO_KEYS)
            phases = info.get("ped_phase")
            assert torch.isin(phases, torch.tensor([float(p) for p in Phase])).all()
            assert torch.isfinite(data.get(("next", role, "reward"))).all()
    finally:
        env.close()


def test_a_learned_predictor_gives_the_vehicle_a_dict_action_in_torchrl():
    env = _wrapped(crossing_v0.parallel_env(predictor="learned"))
    try:
        assert env.group_map == {"pedestrian": ["pedestrian"], "vehicle": ["vehicle"]}
        action_spec = env.full_action_spec["vehicle", "action"]
        assert set(action_spec.keys()) == {"predictor", "vehicle"}
        steps = make_params("paper").prediction_steps
        assert action_spec["predictor"].shape == (1, steps, 4)
        assert action_spec["vehicle"].shape == (1, 1)
        env.set_seed(0)
        data = env.rollout(20)
        assert data.get(("vehicle", "action", "predictor")).shape == (data.shape[0], 1, steps, 4)
        assert torch.isfinite(data.get(("next", "vehicle", "observation"))).all()
    finally:
        env.close()


# -- training ------------------------------------------------------------------------------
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
    assert final == out / "final.npz"
    first = policies.load_checkpoint(out / "checkpoint_100.npz")
    last = policies.load_checkpoint(final)
    assert set(last.policies) == {"pedestrian", "vehicle"}
    assert last.training["algorithm"] == "MAPPO"
    assert last.env["pedestrian"] == last.env["vehicle"] == "learned"
    for role in ("pedestrian", "vehicle"):  # the PPO update changed every actor
        before, after = first.policy(role).layers[0][0], last.policy(role).layers[0][0]
        assert not np.array_equal(before, after)


def test_init_resumes_from_a_runs_training_state(trained_both, tmp_path):
    """--init loads the earlier run's actors and critics: the first update starts from them."""
    out, final = trained_both
    state = out / "training_state.pt"
    assert state.is_file()
    flags = ["--roles", "both", "--critic", "centralised", "--init", str(state), "--lr", "0"]
    args = T.parse_args([*TINY, *flags, "--frames", "100", "--seed", "1", "--out", str(tmp_path)])
    torch_threads = torch.get_num_threads()
    try:
        resumed = policies.load_checkpoint(T.train(args))
    finally:
        torch.set_num_threads(torch_threads)
    earlier = policies.load_checkpoint(final)
    for role in ("pedestrian", "vehicle"):  # a zero learning rate keeps the loaded weights
        before, after = earlier.policy(role), resumed.policy(role)
        np.testing.assert_array_equal(before.obs_loc, after.obs_loc)  # not this seed's
        np.testing.assert_array_equal(before.obs_scale, after.obs_scale)
        for (w0, b0), (w1, b1) in zip(before.layers, after.layers, strict=True):
            np.testing.assert_array_equal(w0, w1)
            np.testing.assert_array_equal(b0, b1)
    loaded, kept = torch.load(state), torch.load(tmp_path / "training_state.pt")
    for role in ("pedestrian", "vehicle"):  # the critics too, normalisation included
        for name, tensor in loaded[role]["critic"].items():
            assert torch.equal(kept[role]["critic"][name], tensor), (role, name)


def test_init_with_other_roles_or_sizes_is_a_clear_error(trained_both, tmp_path):
    state = trained_both[0] / "training_state.pt"
    for argv, message in [
        (["--roles", "vehicle"], "holds the roles ['pedestrian', 'vehicle'], this run trains"),
        (["--roles", "both", "--critic", "centralised", "--hidden", "8"], "do not fit"),
    ]:
        args = T.parse_args([*TINY, *argv, "--init", str(state), "--out", str(tmp_path)])
        with pytest.raises(ValueError, match=re.escape(message)):
            T.train(args)


@pytest.mark.parametrize("features", [[], ["--features", "time_to_obstruction"]])
def test_checkpoint_reproduces_the_deterministic_torchrl_actor(tmp_path, features):
    roles = ["pedestrian", "vehicle"]
    kwargs = T.env_kwargs(roles, "paper", "oac", {})
    env = T.make_env(kwargs, roles, 2, 0)
    assert isinstance(env.base_env, CrossingEnv) and env.batch_size == (2,)
    data = env.rollout(30, break_when_any_done=False)
    env.close()
    args = T.parse_args(features)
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
    assert checkpoint.policy("vehicle").features == tuple(features[1:])
    acted = T.deterministic_actions(models, data.clone())
    for role in roles:
        observations = data.get((role, "observation")).reshape(
            -1, data.get((role, "observation")).shape[-1]
        )
        expected = acted.get((role, "action")).reshape(observations.shape[0], -1).numpy()
        got = np.array([checkpoint.policy(role).act(obs.tolist()) for obs in observations])
        np.testing.assert_allclose(got, expected, atol=1e-5)


def test_policy_layers_drive_the_simulation_as_the_env_does(trained_both):
    """The same policy on the env's observations and as the layer "policy": one trajectory."""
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
    layers = build_layers(params, vehicle=policies.policy_spec(final))
    sim = Simulation(params, layers)
    rng = np.random.default_rng(0)
    sim.reset(sample_scenario(params, rng, options), rng)
    for _ in range(params.n_steps):
        if sim.step() or sim.world.t >= infos["vehicle"]["t"] - 1e-9:
            break
    metrics = sim.metrics()
    assert metrics["vehicle_layer"] == f"policy(checkpoint={str(final)!r})"
    assert metrics["mean_speed"] == pytest.approx(infos["vehicle"]["mean_speed"], abs=1e-4)
    assert metrics["min_distance"] == pytest.approx(infos["vehicle"]["min_distance"], abs=1e-4)


def test_trained_policies_are_layers_by_spec(trained_both):
    _, final = trained_both
    spec = {"type": "policy", "checkpoint": str(final)}
    both = vpi_marl.run_episode(vehicle=spec, pedestrian=spec, seed=0)
    assert both.metrics["vehicle_layer"] == both.metrics["pedestrian_layer"]
    assert both.metrics["pedestrian_layer"] == f"policy(checkpoint={str(final)!r})"
    again = vpi_marl.run_episode(vehicle=spec, pedestrian=spec, seed=0)
    assert again.metrics == both.metrics  # deterministic actions
    against_vkc = vpi_marl.run_episode(pedestrian=spec, vehicle="vkc", seed=0)
    assert against_vkc.metrics["steps"] > 0
    # A policy in the env: the other role learns against it.
    env = crossing_v0.parallel_env(vehicle=spec)
    assert env.possible_agents == ["pedestrian"]
    env.close()


def test_evaluate_puts_the_trained_policies_next_to_a_baseline(trained_both, tmp_path, capsys):
    _, final = trained_both
    argv = ["evaluate", "--vehicle-policy", str(final), "--pedestrian-policy", str(final)]
    argv += ["--name", "ppo-both", "--episodes", "1", "--d-front", "21.5", "--speeds", "4"]
    argv += ["--controllers", "vkc", "--workers", "1", "--out", str(tmp_path / "run")]
    assert main(argv) == 0
    rows = [line.split()[0] for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert {"vkc", "ppo-both"} <= set(rows)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ({"type": "policy"}, "checkpoint is required"),
        ({"type": "policy", "checkpoint": "missing.pt"}, "'missing.pt': no such file"),
        ("policy", "checkpoint is required"),
    ],
)
def test_a_policy_layer_without_a_usable_checkpoint_is_a_clear_error(spec, message):
    with pytest.raises(ValueError, match=message):
        vpi_marl.run_episode(vehicle=spec)


def test_a_checkpoint_without_the_role_is_a_clear_error(tmp_path):
    path = _zero_vehicle_checkpoint(tmp_path / "vehicle.pt")
    assert vpi_marl.run_episode(vehicle=policies.policy_spec(path), seed=0).metrics["steps"]
    with pytest.raises(ValueError, match="holds no pedestrian policy"):
        vpi_marl.run_episode(pedestrian=policies.policy_spec(path))
    garbage = tmp_path / "garbage.pt"
    garbage.write_text("not a checkpoint")
    with pytest.raises(ValueError, match="not readable"):
        vpi_marl.run_episode(vehicle=policies.policy_spec(garbage))


def test_invalid_policy_entries_are_refused_with_the_reason():
    good = constant_policy_entry("vehicle")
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


def _zero_vehicle_checkpoint(path, **env):
    env = {"preset": "paper", "pedestrian": "social_force", "vehicle": "learned", **env}
    return policies.save_checkpoint(path, {"vehicle": constant_policy_entry("vehicle")}, env=env)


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
        (["--preset", "table1"], "argument --preset: preset 'table1': expected one of"),
        (["--minibatch-size", "0"], "--minibatch-size = 0: must be >= 1"),
        (["--features", "speed"], "argument --features: feature 'speed' is not one of"),
        (["--roles", "pedestrian", "--features", "time_to_obstruction"], "trains no vehicle"),
    ):
        with pytest.raises(SystemExit):
            T.parse_args(argv)
        assert message in capsys.readouterr().err


def test_oversampling_and_reward_weights_reach_the_env():
    args = T.parse_args(
        [
            *("--oversample", "0.4", "--oversample-d-front", "11.5,16.5"),
            *("--oversample-speeds", "10", "--reward", "collision=200", "--reward", "speed=0.3"),
        ]
    )
    assert T.scenario_mix(args) == [
        (pytest.approx(0.6), {}),
        (0.2, {"d_front": 11.5, "vehicle_speed": 10.0}),
        (0.2, {"d_front": 16.5, "vehicle_speed": 10.0}),
    ]
    rewards = T.rewards_of(args)
    assert (rewards.collision, rewards.speed, rewards.accel) == (200.0, 0.3, 0.01)
    assert T.scenario_mix(T.parse_args([])) is None


def test_scheduled_reward_weights_are_set_once_due():
    args = T.parse_args(["--reward-from", "peak_accel=2@300", "--reward-from", "peak_accel=1@100"])
    rewards, pending = T.rewards_of(args), list(args.reward_from)
    assert T.apply_schedule(rewards, pending, 0) == [] and rewards.peak_accel == 0.0
    assert T.apply_schedule(rewards, pending, 100) == ["peak_accel=1"]
    assert T.apply_schedule(rewards, pending, 200) == [] and rewards.peak_accel == 1.0
    assert T.apply_schedule(rewards, pending, 300) == ["peak_accel=2"] and pending == []
    assert rewards.peak_accel == 2.0


def test_a_scheduled_weight_reaches_the_training_env(tmp_path, monkeypatch, capsys):
    envs = []

    def recording_make_env(*args, **kwargs):
        envs.append(make_env(*args, **kwargs))
        return envs[-1]

    make_env = T.make_env
    monkeypatch.setattr(T, "make_env", recording_make_env)
    argv = [*TINY, "--reward-from", "proximity=5@100", "--out", str(tmp_path)]
    torch_threads = torch.get_num_threads()
    try:
        T.train(T.parse_args(argv))
    finally:
        torch.set_num_threads(torch_threads)
    assert "from frame 100: proximity=5" in capsys.readouterr().out
    assert envs[0].base_env.base.rewards.proximity == 5.0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--reward-from", "peak_accel=1"], "expected NAME=VALUE@FRAMES"),
        (["--reward-from", "peak_accel=-1@5"], "must be finite and >= 0"),
        (["--reward-from", "peak_accel=1@x"], "FRAMES must be an integer"),
        (["--oversample", "1"], "--oversample = 1.0: must be in"),
        (["--oversample", "0.5", "--oversample-speeds", ""], "expected at least one number"),
        (["--reward", "colision=3"], "NAME one of"),
        (["--reward", "speed=fast"], "not a number"),
    ],
)
def test_bad_training_flags_are_refused(argv, message, capsys):
    with pytest.raises(SystemExit):
        T.parse_args(argv)
    assert message in capsys.readouterr().err


# -- behaviour cloning before PPO (--imitate) ----------------------------------------------
def test_demonstrations_are_the_teachers_episodes():
    """The recorded observations are those of the teacher driving the vehicle itself."""
    args = T.parse_args([*TINY, "--envs", "1", "--imitate", "oac", "--imitate-frames", "150"])
    kwargs = T.env_kwargs(["vehicle"], "paper", "oac", {})
    observations, actions = T.Demonstrations("oac", kwargs, args).collect()
    assert observations.shape[1:] == (11,) and actions.shape == (observations.shape[0], 1)
    params = make_params("paper")
    layers = build_layers(params, vehicle="oac")
    rng = np.random.default_rng(np.random.SeedSequence(args.seed, spawn_key=(0,)))
    sim = BatchedSimulation(params, layers, 1)
    sim.start(np.array([0]), [layers.scenario.sample(rng, {})], [rng])
    observer, expected = Observer(params), []
    while sim.running[0]:  # the first episode, driven by OAC as its own layer
        expected.append(as_rows(observer.vehicles(sim.vehicle_percept), 1)[0])
        collided = sim.step()
        _, pedestrian_done, vehicle_done = sim.status()
        if collided[0] or (pedestrian_done[0] and vehicle_done[0]):  # where the env ends it
            break
    assert 10 < len(expected) < observations.shape[0]  # a second episode followed
    np.testing.assert_array_equal(observations[: len(expected)].numpy(), np.array(expected))
    low, high = params.u_min, params.u_max
    assert ((actions >= low) & (actions <= high)).all() and actions.std() > 0.1


def test_dagger_records_the_drivers_states_with_the_teachers_commands():
    args = T.parse_args([*TINY, "--imitate", "oac", "--imitate-frames", "40"])
    kwargs = T.env_kwargs(["vehicle"], "paper", "oac", {})
    own, commands = T.Demonstrations("oac", kwargs, args).collect()
    visited, labels = T.Demonstrations("oac", kwargs, args).collect(
        lambda observations: np.zeros((len(observations), 1))
    )
    torch.testing.assert_close(visited[:2], own[:2])  # the same starts, the same commands
    torch.testing.assert_close(labels[:2], commands[:2])
    assert (visited[2:, 3] == 0.0).all()  # then the driver's states: it commanded 0
    assert (labels[2:] != 0.0).any() and not torch.equal(visited, own)


def test_cloning_fits_the_actor_to_the_teachers_commands():
    args = T.parse_args(["--imitate", "oac", "--imitate-epochs", "200", "--minibatch-size", "64"])
    rng = torch.Generator().manual_seed(0)
    observations = torch.randn(256, 11, generator=rng)
    actions = (2.0 * torch.tanh(observations[:, :1])).clamp(-7.0, 7.0)  # a smooth "teacher"
    probe = crossing_v0.parallel_env(pedestrian="social_force", vehicle="learned")
    space = probe.action_space("vehicle")
    stats = (torch.zeros(11), torch.ones(11))
    models = T.build_role("vehicle", space, stats, None, [32, 32], args)
    imitation = T.Imitation(models, observations, actions, space)
    before = T.imitate(imitation, T.parse_args(["--imitate", "oac", "--imitate-epochs", "1"]), rng)
    errors = T.imitate(imitation, args, rng)
    assert errors["imitation_action_error"] < 0.1 * before["imitation_action_error"]
    with torch.no_grad():
        _, scale = models.actor_net(observations)
    assert abs(float(scale.mean()) - 0.3) < 0.02  # --imitate-std
    assert float((scale - 0.3).abs().max()) < 0.2


def test_critic_warmup_leaves_the_cloned_actor_unchanged(tmp_path, monkeypatch):
    cloned = {}

    def spy(source, teacher, models, *rest):
        imitation = clone(source, teacher, models, *rest)
        cloned["actor"] = {k: v.clone() for k, v in models.actor_net.state_dict().items()}
        cloned["critic"] = {k: v.clone() for k, v in models.critic.state_dict().items()}
        return imitation

    clone = T.clone
    monkeypatch.setattr(T, "clone", spy)
    flags = ["--imitate", "oac", "--imitate-frames", "100", "--critic-warmup", "2"]
    args = T.parse_args([*TINY, *flags, "--frames", "300", "--out", str(tmp_path)])
    torch_threads = torch.get_num_threads()
    try:
        T.train(args)
    finally:
        torch.set_num_threads(torch_threads)
    linears = [v.numpy() for k, v in cloned["actor"].items() if k.endswith(("weight", "bias"))]
    for name, changed in [("checkpoint_200", False), ("final", True)]:
        policy = policies.load_checkpoint(tmp_path / f"{name}.npz").policy("vehicle")
        arrays = [array for layer in policy.layers for array in layer]
        same = all(np.array_equal(a, b) for a, b in zip(arrays, linears, strict=True))
        assert same is not changed, name  # the actor learns from iteration 3 on
    critic = torch.load(tmp_path / "training_state.pt")["vehicle"]["critic"]
    assert any(not torch.equal(critic[k], v) for k, v in cloned["critic"].items())


def test_the_cloning_weight_changes_ppos_update_only_when_positive():
    """Weight 0 is PPO's update bit for bit (``make train`` reproduces the shipped policy)."""
    roles = ["vehicle"]
    kwargs = T.env_kwargs(roles, "paper", "oac", {})
    env = T.make_env(kwargs, roles, 2, 0)
    args = T.parse_args(["--epochs", "2", "--minibatch-size", "25", "--imitate", "oac"])
    space = crossing_v0.parallel_env(**kwargs).action_space("vehicle")
    warmup = env.rollout(20, break_when_any_done=False)

    def fresh():  # the same initial networks each time
        torch.manual_seed(0)
        return T.build_roles(roles, {"vehicle": space}, warmup, False, [16], args)[0]

    with torch.no_grad():
        data = env.rollout(50, policy=fresh().actor, break_when_any_done=False)
    env.close()
    demos = data.get(("vehicle", "observation")).reshape(-1, 11)

    def updated(weight):
        models = fresh()
        before = [p.detach().clone() for p in models.actor_net.parameters()]
        optimiser = torch.optim.Adam(models.loss.parameters(), lr=1e-3)
        imitation = None
        if weight is not None:
            commands = torch.zeros(demos.shape[0], 1)
            imitation = T.Imitation(models, demos, commands, space)
            imitation.weight = weight
        generator = torch.Generator().manual_seed(0)
        T.ppo_update(data.clone(), [models], optimiser, args, generator, False, imitation)
        after = [p.detach().clone() for p in models.actor_net.parameters()]
        assert not all(torch.equal(a, b) for a, b in zip(before, after, strict=True))
        return after

    plain, zero, two = updated(None), updated(0.0), updated(2.0)
    assert all(torch.equal(a, b) for a, b in zip(plain, zero, strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(plain, two, strict=True))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--roles", "both", "--imitate", "mpc"], "--imitate clones a vehicle layer"),
        (["--imitate", "mpc", "--init", __file__], "--imitate and --init both set"),
        (["--critic-warmup", "-1"], "--critic-warmup = -1: must be >= 0"),
        (["--imitate", "mpc", "--imitate-std", "0"], "--imitate-std = 0.0: must be finite and"),
        (["--imitate-frames", "0"], "--imitate-frames = 0: must be >= 1"),
        (["--imitate-rounds", "0"], "--imitate-rounds = 0: must be >= 1"),
        (["--imitate-weight", "1"], "--imitate-weight needs --imitate"),
        (["--imitate-rounds", "3"], "--imitate-rounds needs --imitate"),
        (["--imitate", "nope"], "--imitate = 'nope': vehicle = 'nope' is not registered"),
        (["--imitate", "learned"], "--imitate = 'learned': takes RL actions"),
        (["--imitate", "mpc:w_u=-1"], "--imitate = 'mpc:w_u=-1': vehicle 'mpc': w_u = -1: must"),
        (["--critic-warmup", "70"], "--critic-warmup = 70: must be below the run's 70"),
        (["--imitate", "mpc", "--imitate-weight", "-1"], "--imitate-weight = -1.0: must be"),
        (["--imitate", "mpc", "--imitate-decay", "0"], "--imitate-decay = 0.0: must be in"),
    ],
)
def test_bad_imitation_flags_are_refused_naming_them(argv, message, capsys):
    with pytest.raises(SystemExit):
        T.parse_args(argv)
    assert message in capsys.readouterr().err


def test_the_teacher_is_a_spec_with_its_settings():
    teacher = T.teacher_layer("mpc:w_u=0.3", make_params("paper"))
    assert (teacher.params.w_v, teacher.params.w_u) == (1.0, 0.3)
    shipped = policies.SHIPPED_CHECKPOINTS["vehicle"]  # a required setting, given
    teacher = T.teacher_layer(f"policy:checkpoint={shipped}", make_params("paper"))
    assert teacher.policy is policies.load_policy(shipped, "vehicle")


def test_a_warmup_as_long_as_the_run_is_allowed_only_after_cloning(capsys):
    flags = [*TINY, "--frames", "300", "--critic-warmup", "3"]  # TINY: 100 per batch
    assert T.parse_args([*flags, "--imitate", "oac"]).critic_warmup == 3
    with pytest.raises(SystemExit):
        T.parse_args(flags)
    assert "--critic-warmup = 3: must be below the run's 3 iterations" in capsys.readouterr().err


def test_each_dagger_round_adds_the_cloned_actors_states(capsys):
    args = T.parse_args(
        [*TINY, "--imitate", "oac", "--imitate-frames", "20", "--imitate-rounds", "3"]
    )
    kwargs = T.env_kwargs(["vehicle"], "paper", "oac", {})
    probe = crossing_v0.parallel_env(pedestrian="social_force", vehicle="learned")
    space = probe.action_space("vehicle")
    models = T.build_role("vehicle", space, (torch.zeros(11), torch.ones(11)), None, [8], args)
    source = T.Demonstrations("oac", kwargs, args)
    T.clone(source, "oac", models, space, args, torch.Generator().manual_seed(0))
    sizes = [int(m) for m in re.findall(r"round \d, (\d+) steps", capsys.readouterr().out)]
    assert len(sizes) == 3 and sizes[0] < sizes[1] < sizes[2] <= 3 * 20


def test_the_cloning_error_joins_ppos_loss_with_a_decaying_weight(tmp_path):
    flags = ["--imitate", "oac", "--imitate-frames", "100", "--imitate-weight", "2"]
    flags += ["--imitate-decay", "0.5", "--frames", "400", "--critic-warmup", "1"]
    args = T.parse_args([*TINY, *flags, "--out", str(tmp_path)])
    torch_threads = torch.get_num_threads()
    try:
        T.train(args)
    finally:
        torch.set_num_threads(torch_threads)
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    assert [float(row["imitation_weight"]) for row in rows] == [0.0, 2.0, 1.0, 0.5]
    assert math.isnan(float(rows[0]["imitation_action_error"]))  # only the critic learned
    assert all(float(row["imitation_action_error"]) > 0.0 for row in rows[1:])
