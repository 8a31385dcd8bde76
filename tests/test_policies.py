"""Trained policies in numpy: validation of a checkpoint's entries, the forward pass and
the action scaling. Only the checkpoint round trip needs torch (the ``rl`` extra)."""

import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import constant_policy_entry
from vpi_marl import crossing_v0, crowd_crossing_v0, policies
from vpi_marl.policies import ROLE_SIZES, Checkpoint, Policy


def vehicle_entry(**change):
    """A vehicle entry: 11 observations, a 2-unit hidden layer, 2 outputs, actions [-1, 3].

    For the observation ``OBSERVATION`` the normalised input is ``[1, 1, 0, ...]``, the
    hidden pre-activations ``[1, -1]`` and the location ``0.5 h0 + 0.25 h1 + 0.1``.
    """
    weight0 = np.zeros((2, 11))
    weight0[0, 0], weight0[1, 1] = 1.0, 2.0
    entry = {
        "observation_size": 11,
        "action_size": 1,
        "obs_loc": [1.0] + [0.0] * 10,
        "obs_scale": [2.0, 0.5] + [1.0] * 9,
        "activation": "tanh",
        "layers": [
            {"weight": weight0, "bias": [0.0, -3.0]},
            {"weight": [[0.5, 0.25], [100.0, 100.0]], "bias": [0.1, 0.0]},
        ],
        "action_low": [-1.0],
        "action_high": [3.0],
    }
    return entry | change


OBSERVATION = [3.0, 0.5] + [0.0] * 8 + [1000.0]  # the last one has no weight


def pedestrian_entry(bias):
    """A pedestrian entry whose outputs are ``bias``, actions within [-1, 1] x [0, 4]."""
    return constant_policy_entry("pedestrian", bias, low=(-1.0, 0.0), high=(1.0, 4.0))


def test_role_sizes_are_the_envs_observation_and_action_sizes():
    env = crossing_v0.parallel_env()
    crowd = crowd_crossing_v0.parallel_env(learned="all")
    agents = {
        **{role: (env, role) for role in env.possible_agents},
        "crowd_pedestrian": (crowd, "pedestrian_0"),
        "crowd_vehicle": (crowd, "vehicle_0"),
    }
    assert set(ROLE_SIZES) == set(agents)
    for role, (observation_size, action_size) in ROLE_SIZES.items():
        of, agent = agents[role]
        assert of.observation_space(agent).shape == (observation_size,)
        assert of.action_space(agent).shape == (action_size,)


@pytest.mark.parametrize(
    ("activation", "location"),
    [
        ("tanh", 0.5 * math.tanh(1.0) + 0.25 * math.tanh(-1.0) + 0.1),
        ("relu", 0.5 * 1.0 + 0.25 * 0.0 + 0.1),
    ],
)
def test_the_forward_pass_normalises_applies_the_layers_and_squashes(activation, location):
    policy = Policy.from_dict("vehicle", vehicle_entry(activation=activation))
    (action,) = policy.act(OBSERVATION)
    assert action == pytest.approx(1.0 + 2.0 * math.tanh(location), rel=1e-6)  # mid + half tanh
    assert isinstance(action, float)


def test_only_the_first_action_size_outputs_are_the_location():
    def act(bias):
        return Policy.from_dict("pedestrian", pedestrian_entry(bias)).act([0.0] * 10)

    assert act([0.0, 0.0, 5.0, -5.0]) == [0.0, 2.0]  # the centre of each range
    assert act([0.0, 0.0, -30.0, 30.0]) == [0.0, 2.0]  # the scales do not move the action
    half = math.atanh(0.5)
    assert act([half, -half, 0.0, 0.0]) == pytest.approx([0.5, 1.0], rel=1e-6)


def test_actions_are_scaled_into_each_dimensions_range():
    low, high = np.array([-1.0, 0.0]), np.array([1.0, 4.0])
    assert Policy.from_dict("pedestrian", pedestrian_entry([50.0, 50.0, 0, 0])).act(
        [0.0] * 10
    ) == pytest.approx(high)
    assert Policy.from_dict("pedestrian", pedestrian_entry([-50.0, -50.0, 0, 0])).act(
        [0.0] * 10
    ) == pytest.approx(low)
    rng = np.random.default_rng(0)
    entry = pedestrian_entry(np.zeros(4)) | {
        "layers": [{"weight": rng.normal(0.0, 5.0, (4, 10)), "bias": rng.normal(0.0, 5.0, 4)}]
    }
    policy = Policy.from_dict("pedestrian", entry)
    actions = np.array([policy.act(rng.normal(0.0, 10.0, 10)) for _ in range(200)])
    assert (actions >= low).all() and (actions <= high).all()
    assert (actions.max(axis=0) - actions.min(axis=0) > 0.5 * (high - low)).all()


@pytest.mark.parametrize(
    ("role", "change", "message"),
    [
        (
            "cyclist",
            {},
            "ck.pt: role 'cyclist' is not one of ['pedestrian', 'vehicle', 'crowd_pedestrian', "
            "'crowd_vehicle']",
        ),
        ("vehicle", {"obs_loc": [math.nan] * 11}, "ck.pt, vehicle: obs_loc: expected finite"),
        ("vehicle", {"action_high": [-1.0]}, "ck.pt, vehicle: obs_scale must be > 0 and action"),
        ("vehicle", {"layers": []}, "ck.pt, vehicle: no layers"),
        (
            "vehicle",
            {"layers": [{"weight": np.zeros((2, 11))}]},
            "ck.pt, vehicle: layer 0: expected {'weight', 'bias'} arrays",
        ),
        (
            "vehicle",
            {"layers": [vehicle_entry()["layers"][0], {"weight": np.ones((2, 3)), "bias": [0, 0]}]},
            "ck.pt, vehicle: layer 1 weight: expected finite values of shape (2, 2), got (2, 3)",
        ),
        (
            "vehicle",
            {"layers": [vehicle_entry()["layers"][0], {"weight": np.ones((2, 2)), "bias": [0]}]},
            "ck.pt, vehicle: layer 1 bias: expected finite values of shape (2,), got (1,)",
        ),
    ],
)
def test_invalid_entries_are_refused_naming_the_source_role_and_layer(role, change, message):
    with pytest.raises(ValueError) as info:
        Policy.from_dict(role, vehicle_entry(**change), source="ck.pt")
    assert str(info.value).startswith(message)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"observation_size": "eleven"}, "observation_size = 'eleven': expected an integer"),
        ({"observation_size": 11.5}, "observation_size = 11.5: expected an integer"),
        ({"obs_loc": "zeros"}, "obs_loc: expected numbers, got 'zeros'"),
        ({"layers": None}, "layers = None: expected a list"),
        (
            {"layers": [{"weight": [[1.0] * 11, [1.0] * 10], "bias": [0.0, 0.0]}]},
            "layer 0 weight: expected numbers, got",
        ),
    ],
    ids=["size-text", "size-fraction", "obs_loc-text", "layers-None", "ragged-weight"],
)
def test_malformed_values_are_refused_naming_the_entry(change, message):
    with pytest.raises(ValueError) as info:
        Policy.from_dict("vehicle", vehicle_entry(**change), source="ck.pt")
    assert str(info.value).startswith(f"ck.pt, vehicle: {message}")


def vehicle_observation(v, hit, target):
    """A vehicle observation at speed ``v`` [m/s] whose first obstruction (if ``hit``) is
    ``target`` [m] ahead of the front bumper."""
    return [-20.0, v, 6.0, 0.0, 15.0, -1.0, 0.0, 1.0, float(hit), 1.2 if hit else 3.0, target]


@pytest.mark.parametrize(
    ("v", "hit", "target", "expected"),
    [
        (8.0, True, 12.0, 1.5),  # 12 m at 8 m/s
        (2.0, True, 12.0, 6.0),
        (0.1, True, 2.0, 4.0),  # slower than 0.5 m/s counts as 0.5 m/s
        (0.5, True, 30.0, 20.0),  # capped at 20 s
        (8.0, True, -1.0, 0.0),  # an obstruction already reached
        (8.0, False, 0.0, 20.0),  # nothing obstructs
    ],
)
def test_the_time_to_the_obstruction_is_distance_over_speed(v, hit, target, expected):
    observation = np.array([vehicle_observation(v, hit, target)], dtype=np.float32)
    (time,) = policies.time_to_obstruction(observation)[0]
    assert time == pytest.approx(expected, rel=1e-6)


def test_a_policy_with_features_appends_them_before_its_first_layer():
    weight0 = np.zeros((2, 12))
    weight0[0, 11] = 1.0  # the hidden unit 0 is the normalised time to the obstruction
    entry = vehicle_entry(
        features=["time_to_obstruction"],
        obs_loc=[0.0] * 11 + [10.0],
        obs_scale=[1.0] * 11 + [5.0],
        layers=[{"weight": weight0, "bias": [0.0, 0.0]}, vehicle_entry()["layers"][1]],
    )
    policy = Policy.from_dict("vehicle", entry)
    assert policy.features == ("time_to_obstruction",)
    for v, hit, target, time in [(8.0, True, 12.0, 1.5), (8.0, False, 0.0, 20.0)]:
        location = 0.5 * math.tanh((time - 10.0) / 5.0) + 0.25 * math.tanh(0.0) + 0.1
        (action,) = policy.act(vehicle_observation(v, hit, target))
        assert action == pytest.approx(1.0 + 2.0 * math.tanh(location), rel=1e-6)
    rows = np.array([vehicle_observation(8.0, True, 12.0), vehicle_observation(2.0, True, 12.0)])
    batch = policy.act_batch(rows)
    assert batch.shape == (2, 1) and batch[0, 0] == policy.act(rows[0])[0]


@pytest.mark.parametrize(
    ("role", "change", "message"),
    [
        ("vehicle", {"features": "time_to_obstruction"}, "features = 'time_to_obstruction'"),
        ("vehicle", {"features": ["speed"]}, "feature 'speed' is not one of"),
        ("pedestrian", {"features": ["time_to_obstruction"]}, "feature 'time_to_obstruction'"),
        (
            "vehicle",
            {"features": ["time_to_obstruction"] * 2},
            "features = ['time_to_obstruction', 'time_to_obstruction']: each name at most once",
        ),
        ("vehicle", {"features": ["time_to_obstruction"]}, "obs_loc: expected finite values of"),
    ],
)
def test_bad_features_are_refused_naming_them(role, change, message):
    entry = vehicle_entry(**change)
    if role == "pedestrian":
        entry = pedestrian_entry([0.0] * 4) | change
    with pytest.raises(ValueError, match=re.escape(f"ck.pt, {role}: {message}")):
        Policy.from_dict(role, entry, source="ck.pt")


def test_a_whole_size_of_any_numeric_type_is_taken():
    entry = vehicle_entry(observation_size=11.0, action_size=np.int64(1))
    assert Policy.from_dict("vehicle", entry).act(np.zeros(11)) == pytest.approx(
        Policy.from_dict("vehicle", vehicle_entry()).act(np.zeros(11))
    )


def test_a_checkpoint_without_the_role_names_what_it_holds():
    vehicle = Policy.from_dict("vehicle", vehicle_entry())
    checkpoint = Checkpoint(Path("run/v.pt"), {"vehicle": vehicle}, {}, {})
    assert checkpoint.policy("vehicle") is vehicle
    with pytest.raises(
        ValueError, match=r"v\.pt holds no pedestrian policy \(it holds: \['vehicle'\]\)"
    ):
        checkpoint.policy("pedestrian")


def test_checkpoints_without_torch_are_refused_with_the_extra_to_install(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch raises ImportError
    with pytest.raises(ValueError, match=r"need torch: pip install 'vpi-marl\[rl\]'"):
        policies.save_checkpoint(tmp_path / "v.pt", {"vehicle": vehicle_entry()}, env={})
    (tmp_path / "v.pt").write_bytes(b"")
    with pytest.raises(ValueError, match="need torch"):
        policies.load_checkpoint(tmp_path / "v.pt")


def test_a_checkpoint_round_trip_keeps_the_actions_and_notes(tmp_path):
    torch = pytest.importorskip("torch")
    entry = vehicle_entry(activation="relu")
    path = policies.save_checkpoint(
        tmp_path / "sub" / "v.pt", {"vehicle": entry}, env={"preset": "paper"}, training={"seed": 3}
    )
    assert path == tmp_path / "sub" / "v.pt" and not list(path.parent.glob("*.tmp"))
    loaded = policies.load_checkpoint(path)
    assert (loaded.env, loaded.training, list(loaded.policies)) == (
        {"preset": "paper"},
        {"seed": 3},
        ["vehicle"],
    )
    expected = Policy.from_dict("vehicle", entry).act(OBSERVATION)
    assert loaded.policy("vehicle").act(OBSERVATION) == expected
    # a bad entry is refused before anything is written
    with pytest.raises(ValueError, match="save_checkpoint, vehicle: no layers"):
        policies.save_checkpoint(tmp_path / "bad.pt", {"vehicle": vehicle_entry(layers=[])}, env={})
    assert not (tmp_path / "bad.pt").exists()
    # another version, another format, no policy
    data = torch.load(path, weights_only=True)
    for change, message in [
        ({"version": 3}, "version 3, this vpi_marl reads versions 1, 2"),
        ({"format": "other"}, "not a vpi_marl.policy file"),
        ({"policies": {}}, "holds no policy"),
    ]:
        torch.save({**data, **change}, tmp_path / "changed.pt")
        with pytest.raises(ValueError, match=message):
            policies.load_checkpoint(tmp_path / "changed.pt")
