"""Experiment configurations: conditions, their text and TOML forms, resolution, storage."""

import json
import re
from pathlib import Path

import pytest

from tests.experiments.helpers import plugin_layers
from vpi_marl import __version__
from vpi_marl.experiments.config import (
    PAPER_CONDITIONS,
    Condition,
    ExperimentConfig,
    config_fields,
    controller_conditions,
    order_conditions,
    parse_condition_text,
    read_experiment_file,
    stored_conditions,
)
from vpi_marl.kinds import DEFAULT_LAYERS, KIND_NAMES

GRID = {"episodes": 1, "d_fronts": (21.5,), "speeds": (10.0,)}


@pytest.fixture
def layers():
    with plugin_layers():
        yield


def test_the_defaults_are_the_papers_three_controllers_with_default_layers():
    config = ExperimentConfig().resolved()
    assert config.names() == ("vkc", "oac", "mpc")
    assert config.d_fronts == (11.5, 16.5, 21.5, 26.5, 31.5, 36.5)
    assert config.speeds == (2.0, 4.0, 6.0, 8.0, 10.0)
    for condition in config.conditions:
        specs = {kind: spec.as_config() for kind, spec in condition.layers.items()}
        assert specs == {**DEFAULT_LAYERS, "vehicle": condition.name}


def test_kinds_not_given_take_the_base_layers_then_the_defaults():
    config = ExperimentConfig(
        conditions=(
            Condition("a", {"vehicle": "mpc"}),
            Condition("b", {"vehicle": "vkc", "predictor": "constant_velocity"}),
        ),
        layers={"predictor": {"type": "kalman", "sigma_a": 0.5}},
        **GRID,
    ).resolved()
    a, b = (c.config() for c in config.conditions)
    assert a == {
        **DEFAULT_LAYERS,
        "vehicle": "mpc",
        "predictor": {"type": "kalman", "sigma_a": 0.5},
    }
    assert b == {**DEFAULT_LAYERS, "vehicle": "vkc"}
    assert config.layers == {}  # folded into the conditions


def test_the_stored_form_records_every_conditions_specs_and_round_trips():
    config = ExperimentConfig(
        conditions=(Condition("mpc-kalman", {"vehicle": "mpc", "predictor": "kalman:x"}),),
        **GRID,
    )
    with pytest.raises(ValueError, match="predictor = 'kalman:x' is not registered"):
        config.resolved()  # the text form is the command line's, not the spec's
    config = ExperimentConfig(
        conditions=(parse_condition_text("mpc-kalman=vehicle=mpc;predictor=kalman:sigma_a=0.5"),),
        **GRID,
    ).resolved()
    stored = json.loads(json.dumps(config.as_dict()))
    assert stored["version"] == __version__
    assert stored["conditions"] == {
        "mpc-kalman": {
            **DEFAULT_LAYERS,
            "vehicle": "mpc",
            "predictor": {"type": "kalman", "sigma_a": 0.5},
        }
    }
    assert "layers" not in stored
    again = ExperimentConfig.from_dict(stored)
    assert again.resolved().as_dict() == stored
    with pytest.raises(ValueError, match=r"made with vpi_marl 0\.0\.1, this is"):
        ExperimentConfig.from_dict({**stored, "version": "0.0.1"})


@pytest.mark.parametrize(
    ("text", "name", "layers"),
    [
        ("mpc=vehicle=mpc", "mpc", {"vehicle": "mpc"}),
        (
            " mpc-kalman = vehicle=mpc ; predictor=kalman:sigma_a=0.5,sigma_p=0.1",
            "mpc-kalman",
            {"vehicle": "mpc", "predictor": {"type": "kalman", "sigma_a": 0.5, "sigma_p": 0.1}},
        ),
        ("gaps=gap_estimator=time_gap", "gaps", {"gap_estimator": "time_gap"}),
        (
            "mixed=vehicle=[mpc:w_u=0.3,w_v=2; idm];car_following=none",
            "mixed",
            {"vehicle": [{"type": "mpc", "w_u": 0.3, "w_v": 2.0}, "idm"], "car_following": "none"},
        ),
        (
            "follow=car_following=idm:max_accel=1.5",
            "follow",
            {"car_following": {"type": "idm", "max_accel": 1.5}},
        ),
    ],
)
def test_condition_text_parses(text, name, layers):
    assert parse_condition_text(text) == Condition(name, layers)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("mpc", "give the name and at least one KIND=SPEC"),
        ("=vehicle=mpc", "give the name"),
        ("x=", "at least one KIND=SPEC"),
        ("x=vehicle", "'vehicle' is not KIND=SPEC"),
        ("x=vehicle=mpc;", "'' is not KIND=SPEC"),
        ("x=car=mpc", "unknown kind(s) ['car']; valid kinds: gap_estimator, pedestrian"),
        ("x=vehicle=mpc;vehicle=oac", "the vehicle layer is given twice"),
        ("x=predictor=kalman:sigma_a", "'sigma_a' is not KEY=VALUE"),
        ("x=predictor=:sigma_a=1", "expected NAME[:KEY=VALUE,...]"),
        ("x=predictor=nope:a=1", "predictor = 'nope' is not registered"),
        ("x=vehicle=[oac;vkc", "leaves a bracket open"),
        ("x=vehicle=[]", "vehicle = []: expected one spec, or a list of one per vehicle"),
        ("x=vehicle=[oac;nope:a=1]", "vehicle[1]: vehicle = 'nope' is not registered"),
        ("x=car_following=nope:a=1", "vehicle = 'nope' is not registered"),
        ("x=car_following=idm;car_following=none", "the car_following layer is given twice"),
    ],
)
def test_condition_text_that_does_not_parse_says_the_form(text, message):
    with pytest.raises(ValueError) as error:
        parse_condition_text(text)
    assert str(error.value).startswith(f"--condition {text!r}: ")
    assert message in str(error.value)
    if "KIND=SPEC" in message:
        assert "NAME=KIND=SPEC[;KIND=SPEC...]" in str(error.value)


@pytest.mark.parametrize(
    ("config", "message"),
    [
        (ExperimentConfig(episodes=0), "episodes = 0: must be >= 1"),
        (ExperimentConfig(episodes=1.5), "episodes = 1.5: expected an integer"),
        (ExperimentConfig(seed=-1), "seed = -1"),
        (ExperimentConfig(preset="papers"), "preset = 'papers'"),
        (ExperimentConfig(overrides={"d_saf": 1}), r"unknown parameter\(s\) \['d_saf'\]"),
        (ExperimentConfig(speeds=(50.0,)), r"speeds = \(50.0,\): must lie in \[v_min, v_max\]"),
        (ExperimentConfig(speeds=(2.0, 2.0)), "values must differ"),
        (ExperimentConfig(d_fronts=(-1.0,)), "d_fronts"),
        (ExperimentConfig(conditions=()), "conditions is empty"),
        (
            ExperimentConfig(conditions=controller_conditions(["vkc", "VKC"])),
            "condition name 'VKC': given twice",
        ),
        (ExperimentConfig(conditions=(Condition(""),)), "condition name '': expected letters"),
        (ExperimentConfig(conditions=(Condition("a/b"),)), "condition name 'a/b'"),
        (
            ExperimentConfig(conditions=controller_conditions(["warp"])),
            "condition 'warp': vehicle = 'warp' is not registered",
        ),
        (
            ExperimentConfig(conditions=(Condition("x", {"car": "oac"}),)),
            r"condition 'x': unknown layer kind\(s\) \['car'\]",
        ),
        (
            ExperimentConfig(
                conditions=(Condition("x", {"predictor": {"type": "kalman", "s": 1}}),)
            ),
            r"condition 'x': predictor 'kalman': unknown setting\(s\) \['s'\]",
        ),
        (
            ExperimentConfig(
                conditions=(Condition("x", {"predictor": {"type": "kalman", "sigma_a": -1}}),)
            ),
            "condition 'x': predictor 'kalman'.*sigma_a",
        ),
        (
            ExperimentConfig(
                conditions=(Condition("x", {"predictor": {"type": "kalman", "sigma_a": "a"}}),)
            ),
            "condition 'x': predictor 'kalman'.*sigma_a",
        ),
        (
            ExperimentConfig(conditions=controller_conditions(["learned"])),
            "condition 'learned': vehicle = 'learned' takes RL actions",
        ),
        (
            ExperimentConfig(conditions=(Condition("x", {"predictor": "learned"}),)),
            "condition 'x': predictor = 'learned' takes RL actions",
        ),
        (
            ExperimentConfig(conditions=(Condition("x", {"vehicle": {"type": "policy"}}),)),
            r"condition 'x': vehicle 'policy'.*checkpoint",
        ),
        (
            ExperimentConfig(
                conditions=(Condition("x", {"vehicle": {"type": "policy", "checkpoint": "no.pt"}}),)
            ),
            "condition 'x': vehicle .* could not be built: ValueError: .*no.pt",
        ),
        (
            ExperimentConfig(layers={"scenario": "ncap_cpna_25"}),
            r"condition 'vkc': scenario 'ncap_cpna_25' does not take the option\(s\) \['d_front'\]",
        ),
        (ExperimentConfig(layers={"car": "oac"}), r"base layers: unknown layer kind\(s\)"),
        (ExperimentConfig(layers={"predictor": "oracle"}), "base layers: predictor = 'oracle'"),
        (
            ExperimentConfig(layers={"vehicle": "mpc"}),
            "base layers: vehicle = 'mpc' is replaced by every condition's own vehicle layer",
        ),
    ],
)
def test_invalid_configurations_are_rejected_when_resolved(config, message):
    with pytest.raises(ValueError, match=message):
        config.resolved()


def test_every_conditions_layers_are_built_when_resolved(layers):
    config = ExperimentConfig(conditions=controller_conditions(["vkc", "unbuildable"]), **GRID)
    with pytest.raises(ValueError) as error:
        config.resolved()
    assert str(error.value) == (
        "condition 'unbuildable': vehicle 'unbuildable' (distribution '<runtime>') could "
        "not be built: RuntimeError: no weights file"
    )


def test_a_base_layer_that_some_condition_takes_is_kept():
    config = ExperimentConfig(
        conditions=(*controller_conditions(["oac"]), Condition("sf", {})),
        layers={"vehicle": "mpc"},
        **GRID,
    ).resolved()
    assert [c.config()["vehicle"] for c in config.conditions] == ["oac", "mpc"]


TOML = """
preset = "reference"
episodes = 3
d_fronts = [21.5]
speeds = [2, 10.0]
seed = 7

[overrides]
d_safe = 2.5

[layers]
gap_estimator = "time_gap"

[conditions.vkc]
vehicle = "vkc"

[conditions.mpc-kalman]
vehicle = "mpc"
predictor = { type = "kalman", sigma_a = 0.5 }

[conditions.defaults]
"""


def test_a_toml_experiment_file_gives_every_field(tmp_path):
    path = tmp_path / "exp.toml"
    path.write_text(TOML)
    config = ExperimentConfig.from_toml(path)
    assert config == ExperimentConfig(
        preset="reference",
        episodes=3,
        d_fronts=(21.5,),
        speeds=(2.0, 10.0),
        seed=7,
        overrides={"d_safe": 2.5},
        layers={"gap_estimator": "time_gap"},
        conditions=(
            Condition("vkc", {"vehicle": "vkc"}),
            Condition(
                "mpc-kalman", {"vehicle": "mpc", "predictor": {"type": "kalman", "sigma_a": 0.5}}
            ),
            Condition("defaults", {}),
        ),
    )
    resolved = config.resolved()
    assert resolved.names() == ("vkc", "mpc-kalman", "defaults")
    assert resolved.conditions[2].config() == DEFAULT_LAYERS
    assert read_experiment_file(path)["episodes"] == 3
    (tmp_path / "empty.toml").write_text("")
    assert read_experiment_file(tmp_path / "empty.toml") == {}
    assert ExperimentConfig.from_toml(tmp_path / "empty.toml") == ExperimentConfig()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("episode = 3", r"unknown key\(s\) \['episode'\] \('episode': did you mean 'episodes'\?\)"),
        ('episodes = "3"', "episodes = '3': expected an integer"),
        ("episodes = true", "episodes = True: expected an integer"),
        ("speeds = 2", "speeds = 2: expected a list of numbers"),
        ('speeds = [2, "x"]', "expected a list of numbers"),
        ("preset = 1", "preset = 1: expected the name of a preset"),
        ("overrides = 1", "expected a table of parameters by name"),
        ("layers = [1]", "expected a table of layer specs by kind"),
        ('conditions = ["vkc"]', "expected a table of conditions"),
        ('[conditions]\nvkc = "vkc"', "conditions.vkc = 'vkc': expected a table of layer specs"),
        ("episodes = = 3", "not valid TOML"),
        ("[conditions]", r"conditions = \{\}: no conditions; give at least one"),
        ("overrides = {d_safe = -1}", r"overrides\.d_safe = -1: must be >= 0 \[m\]"),
        ("overrides = {d_saf = 1}", r"overrides: unknown parameter\(s\) \['d_saf'\]"),
    ],
)
def test_a_bad_experiment_file_says_what_is_wrong(tmp_path, text, message):
    path = tmp_path / "exp.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as error:
        read_experiment_file(path)
    assert str(error.value).startswith(f"experiment file {str(path)!r}: ")


def test_a_missing_experiment_file_is_an_error(tmp_path):
    with pytest.raises(ValueError, match=r"experiment file .*nope\.toml.*No such file"):
        read_experiment_file(tmp_path / "nope.toml")


def test_config_fields_lists_the_valid_keys():
    with pytest.raises(ValueError, match="valid keys: preset, episodes, d_fronts"):
        config_fields({"x": 1}, "here")


def test_the_conditions_of_a_010_configuration_are_mapped():
    old = {
        "version": "0.1.0",
        "controllers": ["vkc", "mpc"],
        "predictor": "kalman",
        "learned": {
            "ppo": {"vehicle_policy": "v.pt"},
            "ped": {"pedestrian_policy": "p.pt", "vehicle": "vkc"},
        },
    }
    conditions = stored_conditions(old)
    assert list(conditions) == ["vkc", "mpc", "ppo", "ped"]
    assert conditions["mpc"] == {**DEFAULT_LAYERS, "vehicle": "mpc", "predictor": "kalman"}
    assert conditions["ppo"]["vehicle"] == {"type": "policy", "checkpoint": "v.pt"}
    assert conditions["ped"]["pedestrian"] == {"type": "policy", "checkpoint": "p.pt"}
    assert conditions["ped"]["vehicle"] == "vkc"
    assert set(conditions["ped"]) == set(KIND_NAMES)
    assert stored_conditions({}) == {}
    new = ExperimentConfig(**GRID).resolved().as_dict()
    assert stored_conditions(new) == new["conditions"]


def test_conditions_are_ordered_as_given_then_the_papers_then_sorted():
    assert order_conditions(["z", "MPC", "b", "vkc", "a"], ["b"]) == ["b", "vkc", "MPC", "a", "z"]
    assert [c.name for c in PAPER_CONDITIONS] == ["vkc", "oac", "mpc"]


def test_the_experiment_file_of_the_docs_is_an_experiment(tmp_path):
    page = (Path(__file__).parents[2] / "docs" / "experiments.md").read_text()
    (block,) = re.findall(r"^```toml\n(.*?)^```$", page, flags=re.DOTALL | re.MULTILINE)
    path = tmp_path / "exp.toml"
    path.write_text(block)
    config = ExperimentConfig.from_toml(path).resolved()
    assert config.names() == ("vkc", "oac", "mpc", "mpc-kalman")
    assert (config.preset, config.episodes, config.speeds) == ("reference", 50, (2.0, 6.0, 10.0))
    assert config.conditions[3].config()["predictor"] == {"type": "kalman", "sigma_a": 0.5}


def test_a_preset_file_is_stored_as_its_base_and_its_parameters(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('base = "reference"\n[parameters]\nped_speed_mean = 1.24\nd_safe = 2.0\n')
    config = ExperimentConfig(preset=str(path), episodes=1, overrides={"d_safe": 2.5})
    resolved = config.resolved()
    assert resolved.preset == "reference"
    assert dict(resolved.overrides) == {"ped_speed_mean": 1.24, "d_safe": 2.5}  # ours last
    assert resolved.params() == config.params()
    assert resolved.as_dict()["preset"] == "reference"  # the values, not the file's name
