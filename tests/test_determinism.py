"""The same seed gives bit-identical episodes in different processes."""

import hashlib
import json
import subprocess
import sys

import numpy as np

from vpi_marl import crossing_v0, run_episode

SCRIPT = """
import hashlib, json, sys
import numpy as np
from vpi_marl import crossing_v0, run_episode

digest = hashlib.sha256()
for seed in range(4):
    for vehicle in ("vkc", "oac", "mpc"):
        result = run_episode(vehicle=vehicle, seed=seed, record=True)
        digest.update(json.dumps(result.trajectory).encode())
    result = run_episode(vehicle="oac", predictor="kalman", seed=seed, record=True)
    digest.update(json.dumps(result.trajectory).encode())
env = crossing_v0.parallel_env()
for seed in range(3):
    obs, _ = env.reset(seed=seed)
    for agent in env.agents:
        env.action_space(agent).seed(seed)
    while env.agents:
        for agent in sorted(obs):
            digest.update(obs[agent].tobytes())
        obs, rewards, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
        digest.update(np.array([rewards[a] for a in sorted(rewards)]).tobytes())
print(digest.hexdigest())
"""


def _digest_in_subprocess() -> str:
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_two_processes_produce_identical_episodes():
    first, second = _digest_in_subprocess(), _digest_in_subprocess()
    assert len(first) == 64 and first == second


def test_different_seeds_differ():
    a = json.dumps(run_episode(seed=0, record=True).trajectory)
    b = json.dumps(run_episode(seed=1, record=True).trajectory)
    assert hashlib.sha256(a.encode()).digest() != hashlib.sha256(b.encode()).digest()


def test_env_reset_with_the_same_seed_repeats_the_episode():
    env = crossing_v0.parallel_env(vehicle="oac")

    def rollout(seed):
        obs, _ = env.reset(seed=seed)
        env.action_space("pedestrian").seed(seed)
        frames = [obs["pedestrian"]]
        while env.agents:
            obs, *_ = env.step({"pedestrian": env.action_space("pedestrian").sample()})
            frames.append(obs["pedestrian"])
        return np.stack(frames)

    assert np.array_equal(rollout(7), rollout(7))
