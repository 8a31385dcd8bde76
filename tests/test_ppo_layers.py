"""The shipped trained policies: the ``ppo`` layers (vpi_marl/trained/, docs/training.md)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vpi_marl
from vpi_marl import policies, registry
from vpi_marl.batched.env import BatchedCrossingEnv
from vpi_marl.testing import check_batched_form

ROLES = ("vehicle", "pedestrian")


@pytest.mark.parametrize("role", ROLES)
def test_the_ppo_layers_are_registered_with_the_shipped_checkpoints(role):
    entry = registry.resolve(role, "ppo")
    assert entry.factory is registry.resolve(role, "policy").factory
    default = Path(entry.settings().checkpoint)
    assert default == policies.SHIPPED_CHECKPOINTS[role]
    assert default.parent == Path(vpi_marl.__file__).parent / "trained"
    assert default.suffix == ".npz" and default.is_file()
    assert default.stat().st_size < 100_000  # tens of KB
    checkpoint = policies.load_checkpoint(default)
    assert checkpoint.env["preset"] == "paper"
    assert checkpoint.training["algorithm"] in ("IPPO", "MAPPO")
    policy = checkpoint.policy(role)  # the normalisation covers its derived inputs too
    assert policy.obs_loc.shape == (policies.ROLE_SIZES[role][0] + len(policy.features),)


def test_the_ppo_layers_load_and_run_without_torch():
    # torch made unimportable: the shipped numpy archives need only numpy
    code = (
        "import sys\n"
        "class NoTorch:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.partition('.')[0] == 'torch':\n"
        "            raise ImportError('no torch here')\n"
        "sys.meta_path.insert(0, NoTorch())\n"
        "import vpi_marl\n"
        "r = vpi_marl.run_episode(vehicle='ppo', pedestrian='ppo', seed=3)\n"
        "print(r.metrics['steps'], 'torch' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    assert int(out[0]) > 0
    assert out[1] == "False"


def test_the_ppo_vehicle_drives_an_episode_like_its_checkpoint():
    shipped = vpi_marl.run_episode(vehicle="ppo", seed=5)
    named = vpi_marl.run_episode(
        vehicle=policies.policy_spec(policies.SHIPPED_CHECKPOINTS["vehicle"]), seed=5
    )
    assert shipped.metrics["vehicle_layer"] == "ppo"
    assert {**shipped.metrics, "vehicle_layer": None} == {**named.metrics, "vehicle_layer": None}
    vkc = vpi_marl.run_episode(vehicle="vkc", seed=5)
    assert shipped.metrics["max_abs_accel"] != vkc.metrics["max_abs_accel"]


@pytest.mark.parametrize("role", ROLES)
def test_the_ppo_layers_batched_forms_agree(role):
    check_batched_form(role, "ppo", num_envs=4, atol=0.0)


def test_the_ppo_vehicle_runs_in_the_batched_engine():
    env = BatchedCrossingEnv(8, pedestrian="ppo", vehicle="learned", autoreset=None)
    observations, _ = env.reset(seed=1)
    policy = policies.load_policy(policies.SHIPPED_CHECKPOINTS["vehicle"], "vehicle")
    for _ in range(20):
        observations, rewards, *_ = env.step({"vehicle": policy.act_batch(observations["vehicle"])})
    assert np.isfinite(rewards["vehicle"]).all()
