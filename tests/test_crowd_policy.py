"""``crowd_policy``: policies trained in crowds drive a crowd's vehicles or pedestrians."""

import math

import numpy as np
import pytest

from tests.broken_plugins import registered
from tests.experiments.helpers import rows_of
from tests.helpers import POLICY_BOUNDS, constant_policy_entry
from vpi_marl import crossing_v0, policies, run_episode
from vpi_marl.crowd.engine import CrowdSimulation
from vpi_marl.crowd.env import BatchedCrowdEnv
from vpi_marl.crowd.observations import vehicle_observations
from vpi_marl.crowd.scenario import CrowdCrossing, CrowdSettings
from vpi_marl.experiments import store
from vpi_marl.experiments.baseline import run_experiment
from vpi_marl.experiments.config import Condition, ExperimentConfig
from vpi_marl.params import make_params
from vpi_marl.specs import LayerSpec
from vpi_marl.testing import check_layer

PARAMS = make_params("paper", time_limit=20.0)
#: The command the constant policy gives [m/s^2]: the middle of [-7, 7] shifted.
BRAKE = -2.0


def braking_checkpoint(path):
    """A crowd vehicle policy that always commands BRAKE: tanh(loc) = BRAKE / 7."""
    entry = constant_policy_entry("crowd_vehicle", bias=[math.atanh(BRAKE / 7.0), 0.0])
    return policies.save_checkpoint(path, {"crowd_vehicle": entry}, env={})


def crowd(vehicle, num_envs=3):
    sampler = CrowdCrossing(PARAMS, CrowdSettings())
    sim = CrowdSimulation.of_scenario(PARAMS, sampler, num_envs, vehicle=vehicle)
    rngs = [np.random.default_rng(n) for n in range(num_envs)]
    sim.reset(np.arange(num_envs), [sampler.sample(rng, {}) for rng in rngs], rngs)
    return sim


def test_the_policy_commands_every_vehicle_from_its_crowd_observation(tmp_path):
    spec = {"type": "crowd_policy", "checkpoint": str(braking_checkpoint(tmp_path / "c.npz"))}
    sim = crowd(spec)
    policy = policies.load_policy(spec["checkpoint"], "crowd_vehicle")
    np.testing.assert_allclose(
        policy.act_batch(vehicle_observations(sim))[..., 0], BRAKE, rtol=1e-6
    )
    for _ in range(20):  # the actuator's rate limit reaches the command within 2 s
        sim.step()
    np.testing.assert_allclose(sim.world.veh_u[sim.running], BRAKE, rtol=1e-5)
    mixed = crowd([spec, "vkc"])  # mixed traffic: vehicle_1 keeps its speed
    for _ in range(20):
        mixed.step()
    np.testing.assert_allclose(mixed.world.veh_u[:, 0], BRAKE, rtol=1e-5)
    assert np.abs(mixed.world.veh_u[:, 1]).max() < 0.5


def random_checkpoint(path, role="crowd_vehicle", seed=0, hidden=16, output_bias=None):
    """A crowd policy of ``role`` with random weights: its actions vary with the observation."""
    rng = np.random.default_rng(seed)
    size, actions = policies.ROLE_SIZES[role]
    low, high = POLICY_BOUNDS[role]
    entry = {
        "observation_size": size,
        "action_size": actions,
        "obs_loc": rng.normal(size=size),
        "obs_scale": rng.uniform(1.0, 5.0, size),
        "activation": "tanh",
        "layers": [
            {"weight": rng.normal(size=(hidden, size)), "bias": rng.normal(size=hidden)},
            {
                "weight": rng.normal(size=(2 * actions, hidden)),
                "bias": np.zeros(2 * actions) if output_bias is None else output_bias,
            },
        ],
        "action_low": low,
        "action_high": high,
    }
    return policies.save_checkpoint(path, {role: entry}, env={})


def test_the_layer_drives_as_the_policy_drives_the_envs_learned_vehicles(tmp_path):
    """The same observations, so the same commands, until a vehicle clears the crosswalk
    (then the env's learned vehicle is driven by its controller, the layer's by the policy)."""
    path = random_checkpoint(tmp_path / "r.npz")
    policy = policies.load_policy(path, "crowd_vehicle")
    env = BatchedCrowdEnv(4, autoreset=None, learned="vehicles", time_limit=20.0)
    observations, _ = env.reset(seed=2)
    layer = CrowdSimulation.of_scenario(
        env.sim.params, env.sampler, 4, vehicle={"type": "crowd_policy", "checkpoint": str(path)}
    )
    layer.reset(np.arange(4), env.sim.scenarios)
    vehicles = [agent for agent in env.possible_agents if agent.startswith("vehicle")]
    steps = 0
    while not env.sim.vehicle_done().any():
        actions = policy.act_batch(np.stack([observations[a] for a in vehicles], 1))
        observations, *_ = env.step({a: actions[:, j] for j, a in enumerate(vehicles)})
        layer.step()
        np.testing.assert_array_equal(layer.world.veh_v, env.sim.world.veh_v)
        np.testing.assert_array_equal(layer.world.ped_y, env.sim.world.ped_y)
        steps += 1
    assert steps > 10 and np.ptp(layer.world.veh_u) > 0.1  # the commands differ by vehicle


def test_it_cannot_be_the_car_following_layer(tmp_path):
    spec = {"type": "crowd_policy", "checkpoint": str(braking_checkpoint(tmp_path / "c.npz"))}
    sampler = CrowdCrossing(PARAMS, CrowdSettings(vehicles_per_lane=2))
    with pytest.raises(ValueError, match=r"car_following = .* reads the crowd's observations"):
        CrowdSimulation.of_scenario(PARAMS, sampler, 1, car_following=spec)
    config = ExperimentConfig(
        episodes=1,
        layers={"scenario": "crowd_crossing"},
        conditions=(Condition("x", {"car_following": spec}),),
    )
    with pytest.raises(ValueError, match=r"condition 'x': car_following = .* reads the crowd"):
        config.resolved()


def test_the_one_on_one_engines_refuse_it(tmp_path):
    spec = {"type": "crowd_policy", "checkpoint": str(braking_checkpoint(tmp_path / "c.npz"))}
    message = r'vehicle = "crowd_policy\(checkpoint=.*\)" cannot run here: it drives a crowd'
    with pytest.raises(ValueError, match=message):
        crossing_v0.parallel_env(vehicle=spec, pedestrian="learned")
    with pytest.raises(ValueError, match=message):
        crossing_v0.batched_env(2, vehicle=spec, pedestrian="learned")
    with pytest.raises(ValueError, match=message):
        run_episode(vehicle=spec, seed=0)
    config = ExperimentConfig(episodes=1, conditions=(Condition("trained", {"vehicle": spec}),))
    with pytest.raises(ValueError, match=f"condition 'trained': {message}"):
        config.resolved()
    with pytest.raises(ValueError, match=r"crowd's vehicles only .*; the checks run one-on-one"):
        check_layer("vehicle", spec)
    with pytest.raises(ValueError, match=r"places a crowd: run it in vpi_marl\.crowd_crossing_v0"):
        run_episode(vehicle=spec, scenario="crowd_crossing", seed=0)


def test_a_checkpoint_without_a_crowd_vehicle_policy_is_refused(tmp_path):
    path = policies.save_checkpoint(
        tmp_path / "v.npz", {"vehicle": constant_policy_entry("vehicle")}, env={}
    )
    with pytest.raises(
        ValueError, match=r"holds no crowd_vehicle policy \(it holds: \['vehicle'\]"
    ):
        crowd({"type": "crowd_policy", "checkpoint": str(path)})


def test_a_crowd_condition_of_the_experiment_runs_it(tmp_path):
    spec = {"type": "crowd_policy", "checkpoint": str(braking_checkpoint(tmp_path / "c.npz"))}
    config = ExperimentConfig(
        episodes=1,
        d_fronts=(21.5,),
        speeds=(8.0,),
        layers={"scenario": "crowd_crossing"},
        overrides={"time_limit": 20.0},
        conditions=(Condition("braking", {"vehicle": spec}), Condition("vkc", {"vehicle": "vkc"})),
    )
    summary = run_experiment(config, tmp_path / "run")
    assert (summary.ran, summary.failed) == (2, 0)
    speeds = {row["condition"]: row["mean_speed"] for row in rows_of(tmp_path / "run")}
    assert speeds["braking"] < speeds["vkc"]


def test_a_one_on_one_policy_with_its_checkpoint_runs_in_crowds_as_ppo_does():
    shipped = str(policies.SHIPPED_CHECKPOINTS["vehicle"])
    runs = [crowd(spec) for spec in ({"type": "policy", "checkpoint": shipped}, "ppo")]
    for _ in range(10):
        for sim in runs:
            sim.step()
    np.testing.assert_array_equal(runs[0].world.veh_v, runs[1].world.veh_v)


# -- the pedestrian layer ------------------------------------------------------------------
#: The desired velocity the constant pedestrian policy gives [m/s] (its own frame).
STROLL = (0.3, 0.9)


def strolling_checkpoint(path):
    """A crowd pedestrian policy that always asks for STROLL: tanh(loc) = STROLL / 2."""
    bias = [math.atanh(STROLL[0] / 2.0), math.atanh(STROLL[1] / 2.0), 0.0, 0.0]
    entry = constant_policy_entry("crowd_pedestrian", bias=bias)
    return policies.save_checkpoint(path, {"crowd_pedestrian": entry}, env={})


def pedestrian_spec(path):
    return {"type": "crowd_policy", "checkpoint": str(path)}


def test_the_pedestrian_policy_gives_every_pedestrian_its_desired_velocity(tmp_path):
    sampler = CrowdCrossing(PARAMS, CrowdSettings())
    spec = pedestrian_spec(strolling_checkpoint(tmp_path / "p.npz"))
    sim = CrowdSimulation.of_scenario(PARAMS, sampler, 3, pedestrian=spec)
    sim.reset(np.arange(3), [sampler.sample(np.random.default_rng(n), {}) for n in range(3)])
    for _ in range(40):  # 4 s: k_des (v_cmd - v) has relaxed to the command
        sim.step()
    walking = sim.present & ~sim.pedestrian_done() & sim.running[:, None]
    assert walking.sum() >= 6
    side = np.where(sim.from_far_side, -1.0, 1.0)
    np.testing.assert_allclose((side * sim.world.ped_vx)[walking], STROLL[0], atol=0.05)
    np.testing.assert_allclose((side * sim.world.ped_vy)[walking], STROLL[1], atol=0.05)
    metrics = sim.metrics(0)
    assert metrics["pedestrian_layer"] == f"crowd_policy(checkpoint={spec['checkpoint']!r})"
    assert all(ped["accepted_gaps"] == [None, None] for ped in metrics["pedestrians"])
    assert all(ped["waiting_time"] == 0.0 for ped in metrics["pedestrians"])
    assert {ped["layer"] for ped in metrics["pedestrians"]} == {metrics["pedestrian_layer"]}


def hurrying_checkpoint(path):
    """Bounds of +-4 m/s asking for 3 m/s across: more than the preset's v_p,max allows."""
    bias = [0.0, math.atanh(3.0 / 4.0), 0.0, 0.0]
    entry = constant_policy_entry("crowd_pedestrian", bias=bias, low=[-4.0, -4.0], high=[4.0, 4.0])
    return policies.save_checkpoint(path, {"crowd_pedestrian": entry}, env={})


@pytest.mark.parametrize("policy", ["random", "hurrying"])
def test_the_pedestrian_layer_walks_as_the_policy_walks_the_envs_learned_pedestrians(
    tmp_path, policy
):
    """The same observations, so the same commands (clipped to the action space, as the
    env clips a learned pedestrian's), every step of the episode (a learned pedestrian
    across walks on at its desired speed, as the layer's does)."""
    # walking across (the across location's bias 1) at commands that differ by pedestrian
    path = (
        random_checkpoint(tmp_path / "r.npz", "crowd_pedestrian", output_bias=[0, 1, 0, 0])
        if policy == "random"
        else hurrying_checkpoint(tmp_path / "h.npz")
    )
    policy = policies.load_policy(path, "crowd_pedestrian")
    env = BatchedCrowdEnv(4, autoreset=None, learned="pedestrians", time_limit=20.0)
    observations, _ = env.reset(seed=3)
    layer = CrowdSimulation.of_scenario(
        env.sim.params, env.sampler, 4, pedestrian=pedestrian_spec(path)
    )
    layer.reset(np.arange(4), env.sim.scenarios)
    walkers = [agent for agent in env.possible_agents if agent.startswith("pedestrian")]
    steps = 0
    while env.sim.running.any():
        actions = policy.act_batch(np.stack([observations[a] for a in walkers], 1))
        observations, *_ = env.step({a: actions[:, i] for i, a in enumerate(walkers)})
        layer.step()
        for name in ("ped_x", "ped_y", "ped_vx", "ped_vy", "veh_s", "veh_v"):
            np.testing.assert_array_equal(getattr(layer.world, name), getattr(env.sim.world, name))
        np.testing.assert_array_equal(layer.pedestrians.phase, env.sim.pedestrians.phase)
        steps += 1
    assert steps > 20 and np.ptp(layer.world.ped_vy[layer.present]) > 0.1

    def walkers_metrics(sim):  # all but the layer that drove them
        return [
            [{**ped, "layer": None} for ped in sim.metrics(row)["pedestrians"]] for row in range(4)
        ]

    assert walkers_metrics(layer) == walkers_metrics(env.sim)


def test_the_env_drives_its_unlearned_pedestrians_with_the_layer(tmp_path):
    spec = pedestrian_spec(strolling_checkpoint(tmp_path / "p.npz"))
    env = BatchedCrowdEnv(2, autoreset=None, learned=["pedestrian_0", "vehicle_0"], pedestrian=spec)
    env.reset(seed=0)
    standing = {agent: np.zeros(env.action_space(agent).shape) for agent in env.possible_agents}
    for _ in range(40):
        env.step({agent: np.broadcast_to(a, (2, *a.shape)) for agent, a in standing.items()})
    sim = env.sim
    side = np.where(sim.from_far_side, -1.0, 1.0)
    others = sim.present[:, 1:] & ~sim.pedestrian_done()[:, 1:] & sim.running[:, None]
    assert others.any()
    np.testing.assert_allclose((side * sim.world.ped_vy)[:, 1:][others], STROLL[1], atol=0.05)
    learned = sim.present[:, 0] & ~sim.pedestrian_done()[:, 0]  # its actions: stand still
    np.testing.assert_allclose(sim.world.ped_vy[:, 0][learned], 0.0, atol=0.05)
    layers = [ped["layer"] for ped in sim.metrics(0)["pedestrians"]]
    assert layers == ["learned"] + [LayerSpec.of("pedestrian", spec).label] * 5


@pytest.mark.parametrize(
    ("pedestrian", "message"),
    [
        ("learned", r"pedestrian = 'learned' takes RL actions: a crowd's learned pedestrians"),
        ("ppo", r"pedestrian = 'ppo' has no crowd form: .*\('social_force'\)"),
        ("ncap_target", r"pedestrian = 'ncap_target' has no crowd form"),
    ],
)
def test_a_pedestrian_layer_without_a_crowd_form_is_refused(pedestrian, message):
    sampler = CrowdCrossing(PARAMS, CrowdSettings())
    with pytest.raises(ValueError, match=message):
        CrowdSimulation.of_scenario(PARAMS, sampler, 1, pedestrian=pedestrian)


def test_the_one_on_one_engines_refuse_the_pedestrian_layer(tmp_path):
    spec = pedestrian_spec(strolling_checkpoint(tmp_path / "p.npz"))
    message = r'pedestrian = "crowd_policy\(checkpoint=.*\)" cannot run here: it drives a crowd'
    with pytest.raises(ValueError, match=message):
        crossing_v0.parallel_env(pedestrian=spec)
    with pytest.raises(ValueError, match=message):
        run_episode(pedestrian=spec, seed=0)
    config = ExperimentConfig(episodes=1, conditions=(Condition("walker", {"pedestrian": spec}),))
    with pytest.raises(ValueError, match=f"condition 'walker': {message}"):
        config.resolved()
    with pytest.raises(ValueError, match=r"crowd's pedestrians only .*; the checks run one-on"):
        check_layer("pedestrian", spec)


def test_a_checkpoint_without_a_crowd_pedestrian_policy_is_refused(tmp_path):
    path = braking_checkpoint(tmp_path / "v.npz")
    sampler = CrowdCrossing(PARAMS, CrowdSettings())
    with pytest.raises(ValueError, match=r"holds no crowd_pedestrian policy \(it holds: \["):
        CrowdSimulation.of_scenario(PARAMS, sampler, 1, pedestrian=pedestrian_spec(path))


def test_a_crowd_condition_of_the_experiment_runs_the_pedestrian_layer(tmp_path):
    spec = pedestrian_spec(strolling_checkpoint(tmp_path / "p.npz"))
    config = ExperimentConfig(
        episodes=1,
        d_fronts=(21.5,),
        speeds=(8.0,),
        layers={"scenario": "crowd_crossing", "vehicle": "vkc"},
        overrides={"time_limit": 20.0},
        conditions=(Condition("strolling", {"pedestrian": spec}), Condition("crowd", {})),
    )
    summary = run_experiment(config, tmp_path / "run")
    assert (summary.ran, summary.failed) == (2, 0)
    rows = {row["condition"]: row for row in rows_of(tmp_path / "run")}
    assert rows["strolling"]["waiting_time"] == 0.0  # it judges no gap: it walks on
    assert rows["crowd"]["waiting_time"] > 0.0
    layers = {
        (agent["condition"], agent["layer"])
        for agent in store.read_run_agents(tmp_path / "run")
        if agent["role"] == "pedestrian"
    }
    assert layers == {
        ("strolling", LayerSpec.of("pedestrian", spec).label),
        ("crowd", "social_force"),
    }


class CountingPedestrians:
    """A pedestrian plugin with a crowd form that keeps state: the steps since its reset."""

    phase = 0

    def __init__(self, params):
        self.params = params

    def reset(self, percept):
        """One-on-one: unused."""

    def force(self, percept):
        raise NotImplementedError

    def batched(self, num_envs):
        return BatchedCountingPedestrians(num_envs)


class BatchedCountingPedestrians:
    def __init__(self, num_envs):
        self.steps = np.zeros(num_envs)

    def reset(self, rows):
        self.steps[rows] = 0.0

    def crowd_command(self, observations):
        """Across at 0.1 m/s per step since the reset, up to 1.2 m/s."""
        self.steps += 1.0
        speed = np.minimum(0.1 * self.steps, 1.2)[:, None]
        return np.stack(
            (np.zeros(observations.shape[:2]), np.broadcast_to(speed, observations.shape[:2])), -1
        )


class RandomPedestrians(CountingPedestrians):
    def reseed(self, rng):
        self.rng = rng


def test_a_pedestrian_layers_rows_are_reset_with_their_episodes():
    sampler = CrowdCrossing(PARAMS, CrowdSettings())
    with registered("counting-pedestrians", ("pedestrian", "counting", CountingPedestrians)):
        sim = CrowdSimulation.of_scenario(PARAMS, sampler, 2, pedestrian="counting")
        scenarios = [sampler.sample(np.random.default_rng(n), {}) for n in range(2)]
        sim.reset(np.arange(2), scenarios)
        for _ in range(5):
            sim.step()
        sim.reset([1], scenarios[1:])
        sim.step()
        np.testing.assert_array_equal(sim.pedestrian_layer.steps, [6.0, 1.0])
        np.testing.assert_allclose(sim.ped_command[1, :, 1], 0.1)


def test_a_pedestrian_layer_that_draws_random_numbers_is_refused():
    sampler = CrowdCrossing(PARAMS, CrowdSettings())
    with registered("random-pedestrians", ("pedestrian", "random", RandomPedestrians)):
        with pytest.raises(ValueError, match=r"pedestrian = 'random' draws random numbers"):
            CrowdSimulation.of_scenario(PARAMS, sampler, 1, pedestrian="random")


def test_no_observation_is_taken_for_a_layer_that_walks_nobody(tmp_path, monkeypatch):
    spec = pedestrian_spec(strolling_checkpoint(tmp_path / "p.npz"))
    env = BatchedCrowdEnv(2, autoreset=None, learned="pedestrians", pedestrian=spec)
    env.reset(seed=0)
    called = []
    monkeypatch.setattr(env.sim.pedestrian_layer, "crowd_command", called.append)
    env.step({a: np.zeros((2, 2)) for a in env.possible_agents})
    assert called == []
