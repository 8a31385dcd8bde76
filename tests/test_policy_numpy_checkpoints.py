"""Policy checkpoints as numpy archives (no torch), and the policy layers' batched forms."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vpi_marl import policies
from vpi_marl.policies import policy_spec
from vpi_marl.testing import check_batched_form


def random_entry(role, seed=0, hidden=16, features=()):
    """A policy entry with random weights (actions vary with the observation)."""
    rng = np.random.default_rng(seed)
    observation_size, action_size = policies.ROLE_SIZES[role]
    inputs = observation_size + len(features)
    low, high = {"vehicle": ([-7.0], [3.0]), "pedestrian": ([-2.0, -2.0], [2.0, 2.0])}[role]
    return {
        "observation_size": observation_size,
        "action_size": action_size,
        "features": list(features),
        "obs_loc": rng.normal(size=inputs),
        "obs_scale": rng.uniform(1.0, 5.0, inputs),
        "activation": "tanh",
        "layers": [
            {
                "weight": rng.normal(size=(hidden, inputs)),
                "bias": rng.normal(size=hidden),
            },
            {
                "weight": rng.normal(size=(2 * action_size, hidden)),
                "bias": np.zeros(2 * action_size),
            },
        ],
        "action_low": low,
        "action_high": high,
    }


@pytest.fixture(params=[(), ("time_to_obstruction",)], ids=["observation", "features"])
def checkpoint(tmp_path, request):
    features = {"vehicle": request.param, "pedestrian": ()}
    return policies.save_checkpoint(
        tmp_path / "policy.npz",
        {
            role: random_entry(role, n, features=features[role])
            for n, role in enumerate(("pedestrian", "vehicle"))  # the one-on-one roles
        },
        env={"preset": "paper"},
        training={"algorithm": "test", "frames": 3},
    )


def test_a_numpy_checkpoint_round_trips_without_torch(checkpoint, monkeypatch):
    monkeypatch.setattr(policies, "_torch", lambda: pytest.fail("torch was asked for"))
    loaded = policies.load_checkpoint(checkpoint)
    assert loaded.env == {"preset": "paper"}
    assert loaded.training == {"algorithm": "test", "frames": 3}
    vehicle = loaded.policy("vehicle")
    entry = random_entry("vehicle", 1, features=vehicle.features)
    np.testing.assert_array_equal(vehicle.layers[0][0], np.float32(entry["layers"][0]["weight"]))
    observation = np.linspace(-1.0, 1.0, 11)
    assert -7.0 <= vehicle.act(observation)[0] <= 3.0


def test_a_checkpoint_is_version_2_only_with_features(tmp_path):
    """Without features the file is 0.1.0's version 1, which older readers take."""

    def header(path):
        with np.load(path) as archive:
            return json.loads(str(archive["header"]))

    plain = policies.save_checkpoint(tmp_path / "v1.npz", {"vehicle": random_entry("vehicle")}, {})
    entry = random_entry("vehicle", features=["time_to_obstruction"])
    derived = policies.save_checkpoint(tmp_path / "v2.npz", {"vehicle": entry}, {})
    assert (header(plain)["version"], header(derived)["version"]) == (1, 2)
    assert policies.load_checkpoint(plain).policy("vehicle").features == ()
    with np.load(derived) as archive:
        arrays = {name: archive[name] for name in archive.files}
    arrays["header"] = np.array(json.dumps({**header(derived), "version": 1}))
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match=r"bad\.npz': version 1 has no features"):
        policies.load_checkpoint(tmp_path / "bad.npz")


def test_a_broken_numpy_checkpoint_is_refused_naming_it(tmp_path):
    path = tmp_path / "broken.npz"
    np.savez(
        path,
        header=np.array(
            '{"format": "vpi_marl.policy", "version": 1, "policies": {"vehicle": {"layers": 1}}}'
        ),
    )
    with pytest.raises(ValueError, match=r"broken\.npz.*not readable"):
        policies.load_checkpoint(path)


def test_a_batch_of_observations_gets_each_rows_action(checkpoint):
    policy = policies.load_checkpoint(checkpoint).policy("vehicle")
    observations = np.random.default_rng(3).normal(size=(50, 11)).astype(np.float32)
    batch = policy.act_batch(observations)
    for row, observation in zip(batch, observations, strict=True):
        assert row.tolist() == policy.act(observation)


@pytest.mark.parametrize("kind", ["vehicle", "pedestrian"])
def test_the_policy_layers_batched_forms_agree(checkpoint, kind):
    check_batched_form(kind, policy_spec(checkpoint), num_envs=4, atol=0.0)
