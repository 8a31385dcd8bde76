"""``crowd_policy``: a vehicle policy trained in crowds drives a crowd's vehicles."""

import math

import numpy as np
import pytest

from tests.experiments.helpers import rows_of
from tests.helpers import constant_policy_entry
from vpi_marl import crossing_v0, policies, run_episode
from vpi_marl.crowd.engine import CrowdSimulation
from vpi_marl.crowd.env import BatchedCrowdEnv
from vpi_marl.crowd.observations import vehicle_observations
from vpi_marl.crowd.scenario import CrowdCrossing, CrowdSettings
from vpi_marl.experiments.baseline import run_experiment
from vpi_marl.experiments.config import Condition, ExperimentConfig
from vpi_marl.params import make_params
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


def random_checkpoint(path, seed=0, hidden=16):
    """A crowd vehicle policy of random weights: its commands vary with the observation."""
    rng = np.random.default_rng(seed)
    size, _ = policies.ROLE_SIZES["crowd_vehicle"]
    entry = {
        "observation_size": size,
        "action_size": 1,
        "obs_loc": rng.normal(size=size),
        "obs_scale": rng.uniform(1.0, 5.0, size),
        "activation": "tanh",
        "layers": [
            {"weight": rng.normal(size=(hidden, size)), "bias": rng.normal(size=hidden)},
            {"weight": rng.normal(size=(2, hidden)), "bias": np.zeros(2)},
        ],
        "action_low": [-7.0],
        "action_high": [3.0],
    }
    return policies.save_checkpoint(path, {"crowd_vehicle": entry}, env={})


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
