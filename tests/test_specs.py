"""Layer specs: a registered name or {"type": name, **settings}, checked when made."""

import json
from dataclasses import dataclass

import numpy as np
import pytest

from tests.broken_plugins import registered
from vpi_marl.kinds import DEFAULT_LAYERS, KIND_NAMES
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.layers.kalman import KalmanSettings
from vpi_marl.params import make_params
from vpi_marl.settings import Settings, setting
from vpi_marl.specs import (
    LayerSpec,
    layer_specs,
    parse_layer_text,
    parse_spec_text,
    spec_text,
    split_layer_kwargs,
)


def test_a_name_and_a_mapping_are_specs():
    plain = LayerSpec.of("predictor", "kalman")
    tuned = LayerSpec.of("predictor", {"type": "kalman", "sigma_a": 0.5})
    assert (plain.type, plain.given, plain.label) == ("kalman", (), "kalman")
    assert tuned.given == (("sigma_a", 0.5),) and tuned.label == "kalman(sigma_a=0.5)"
    assert plain.as_config() == "kalman"
    assert tuned.as_config() == {"type": "kalman", "sigma_a": 0.5}
    assert LayerSpec.of("predictor", tuned) is tuned
    assert tuned.settings() == KalmanSettings(sigma_a=0.5)
    assert plain.settings() == KalmanSettings()
    assert LayerSpec.of("vehicle", "oac").settings() is None
    assert tuned.build(make_params()).accel_std == 0.5


def test_the_config_form_round_trips():
    spec = LayerSpec.of("predictor", {"type": "kalman", "sigma_v": 0.2, "sigma_a": 0.5})
    assert LayerSpec.of("predictor", spec.as_config()) == spec  # settings kept sorted


@pytest.mark.parametrize(
    ("kind", "spec", "message"),
    [
        ("cyclist", "bike", r"layer kind = 'cyclist': expected one of \['gap_estimator'"),
        ("predictor", "oracle", r"predictor = 'oracle' is not registered; registered: \["),
        ("predictor", 3, r"predictor = 3: expected a registered name or \{'type': name"),
        ("predictor", {"sigma_a": 1.0}, r"a spec mapping needs 'type'.*'constant_velocity'"),
        ("predictor", {"type": 3}, r"a spec mapping needs 'type'"),
        ("vehicle", {"type": "oac", "gain": 1}, r"vehicle 'oac' takes no settings; got \['gain'\]"),
        ("predictor", {"type": "kalman", "sigma": 1}, r"'sigma': did you mean 'sigma_[apv]'"),
        ("predictor", {"type": "kalman", "sigma_a": 0}, r"predictor 'kalman': sigma_a = 0: must"),
        ("predictor", {"type": "kalman", "sigma_a": "x"}, r"sigma_a = 'x': expected a finite"),
        ("vehicle", "policy", r"vehicle 'policy': checkpoint is required"),
    ],
)
def test_bad_specs_name_the_kind_the_layer_and_what_is_allowed(kind, spec, message):
    with pytest.raises(ValueError, match=message):
        LayerSpec.of(kind, spec)


def test_a_spec_of_another_kind_is_refused():
    with pytest.raises(ValueError, match="a spec of kind 'predictor'"):
        LayerSpec.of("vehicle", LayerSpec.of("predictor", "kalman"))


def test_layer_specs_fill_every_kind_with_its_default():
    specs = layer_specs(predictor="kalman")
    assert list(specs) == list(KIND_NAMES)
    assert {k: s.type for k, s in specs.items()} == {**DEFAULT_LAYERS, "predictor": "kalman"}
    with pytest.raises(ValueError, match=r"unknown layer kind\(s\) \['cyclist'\]; valid kinds"):
        layer_specs(cyclist="bike")


def test_split_layer_kwargs_separates_layers_from_the_rest():
    layers, rest = split_layer_kwargs({"predictor": "kalman", "d_safe": 2.5, "vehicle": "mpc"})
    assert layers == {"predictor": "kalman", "vehicle": "mpc"}
    assert rest == {"d_safe": 2.5}
    with pytest.raises(ValueError, match=r"valid keyword arguments: the layer kinds gap_"):
        split_layer_kwargs({"d_saf": 1.0})
    with pytest.raises(ValueError, match=r"valid keyword arguments: seed, the layer kinds"):
        split_layer_kwargs({"d_saf": 1.0}, ("seed",))


@pytest.mark.parametrize(
    ("text", "spec"),
    [
        ("kalman", "kalman"),
        ("kalman:sigma_a=0.5", {"type": "kalman", "sigma_a": 0.5}),
        (
            " kalman : sigma_a = 0.5 , sigma_v=0.2",
            {"type": "kalman", "sigma_a": 0.5, "sigma_v": 0.2},
        ),
        (
            "policy:checkpoint=results/x/final.pt",
            {"type": "policy", "checkpoint": "results/x/final.pt"},
        ),
        ("policy:checkpoint=3", {"type": "policy", "checkpoint": "3"}),  # text stays text
    ],
)
def test_the_command_line_form(text, spec):
    kind = "vehicle" if text.startswith("policy") else "predictor"
    assert parse_spec_text(kind, text) == spec


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (":sigma_a=1", r"expected NAME\[:KEY=VALUE,...\]"),
        ("kalman:sigma_a", r"'sigma_a' is not KEY=VALUE"),
        ("kalman:=1", r"'=1' is not KEY=VALUE"),
        ("kalman:sigma_a=1,sigma_a=2", r"'sigma_a' is given twice"),
        ("oracle:x=1", r"predictor = 'oracle' is not registered"),
    ],
)
def test_command_line_text_that_does_not_parse(text, message):
    with pytest.raises(ValueError, match=message):
        parse_spec_text("predictor", text)


@dataclass(frozen=True)
class WeightsSettings(Settings):
    weights: tuple[float, ...] = setting((1.0,), "-", "weights of the past steps")
    name: str = setting("w", "-", "a label")


def test_a_comma_inside_brackets_or_quotes_belongs_to_the_value():
    with registered("weighted", ("predictor", "weighted", _predictor, WeightsSettings)):
        text = 'weighted:weights=[0.5, 0.25],name="a,b",weights2'
        with pytest.raises(ValueError, match="'weights2' is not KEY=VALUE"):
            parse_spec_text("predictor", text)
        spec = parse_spec_text("predictor", "weighted:weights=[0.5, 0.25],name=a")
        assert spec == {"type": "weighted", "weights": [0.5, 0.25], "name": "a"}
        assert LayerSpec.of("predictor", spec).settings().weights == (0.5, 0.25)
        quoted = parse_spec_text("predictor", 'weighted:name="a,\\"b\\"",weights=[1]')
        assert quoted == {"type": "weighted", "name": 'a,"b"', "weights": [1]}
        # an apostrophe is text, not a quote
        plain = parse_spec_text("predictor", "weighted:name=Bob's,weights=[0.5]")
        assert plain == {"type": "weighted", "name": "Bob's", "weights": [0.5]}
        for bad, what in [
            ("weighted:weights=[0.5,name=a", "leaves a bracket open"),
            ("weighted:weights=0.5],name=a", "closes a bracket it did not open"),
            ('weighted:name="a,weights=[1]', "leaves a double quote open"),
        ]:
            with pytest.raises(ValueError, match=what):
                parse_spec_text("predictor", bad)


def test_the_layer_flag_form():
    assert parse_layer_text("predictor=kalman:sigma_a=0.5") == (
        "predictor",
        {"type": "kalman", "sigma_a": 0.5},
    )
    assert parse_layer_text("vehicle=mpc") == ("vehicle", "mpc")
    with pytest.raises(ValueError, match=r"expected KIND=NAME\[:KEY=VALUE,...\].*kinds: gap_"):
        parse_layer_text("kalman")
    with pytest.raises(
        ValueError,
        match=r"unknown kind\(s\) \['predictr'\] \('predictr': did you mean 'predictor'\?\); "
        "valid kinds: gap_estimator",
    ):
        parse_layer_text("predictr=kalman")


@dataclass(frozen=True)
class RoundTripSettings(Settings):
    label: str | None = setting(None, "-", "a label, or None")
    flag: bool = setting(False, "-", "a switch")
    weights: tuple[float, ...] = setting((1.0,), "-", "weights")


def _predictor(params, settings):
    """A factory taking its settings: the constant-velocity predictor."""
    return ConstantVelocityPredictor(params)


@pytest.fixture
def round_trip_layer():
    with registered("round_trip", ("predictor", "round_trip", _predictor, RoundTripSettings)):
        yield


@pytest.mark.parametrize(
    "settings",
    [
        {},
        {"label": None},
        {"label": "null"},
        {"label": ""},
        {"label": " lead"},
        {"label": "trail "},
        {"label": "a,b"},
        {"label": 'say "hi"'},
        {"label": "C:\\data\\x.pt"},
        {"label": "Bob's [draft] {1}"},
        {"flag": True, "weights": [0.5, 0.25]},
    ],
)
def test_spec_text_is_read_back_by_parse_spec_text(round_trip_layer, settings):
    spec = {"type": "round_trip", **settings} if settings else "round_trip"
    assert parse_spec_text("predictor", spec_text(spec)) == spec
    LayerSpec.of("predictor", parse_spec_text("predictor", spec_text(spec)))  # and it checks


def test_spec_text_writes_plain_values_plainly():
    assert spec_text({"type": "kalman", "sigma_a": 0.5}) == "kalman:sigma_a=0.5"
    assert spec_text({"type": "policy", "checkpoint": "runs/final.pt"}) == (
        "policy:checkpoint=runs/final.pt"
    )


def test_a_double_quoted_value_must_be_one_json_string():
    with pytest.raises(ValueError, match=r'checkpoint = "C:\\d\\x": a double-quoted value must be'):
        parse_spec_text("vehicle", 'policy:checkpoint="C:\\d\\x"')
    with pytest.raises(ValueError, match="a double-quoted value must be one JSON string"):
        parse_spec_text("vehicle", 'policy:checkpoint="a" "b"')


@pytest.mark.parametrize(
    ("value", "label"),
    [
        (np.float32(0.5), "kalman(sigma_a=0.5)"),
        (np.float64(0.25), "kalman(sigma_a=0.25)"),
        (np.int64(2), "kalman(sigma_a=2)"),
        (0.5, "kalman(sigma_a=0.5)"),
        (1, "kalman(sigma_a=1)"),  # as given: a stored label of an int stays
    ],
)
def test_numpy_settings_are_plain_in_the_label_and_the_config(value, label):
    spec = LayerSpec.of("predictor", {"type": "kalman", "sigma_a": value})
    assert spec.label == label
    assert json.loads(json.dumps(spec.as_config())) == spec.as_config()
    assert type(dict(spec.given)["sigma_a"]) in (int, float)


def test_a_numpy_array_setting_is_a_plain_list_in_the_label():
    speeds = np.array([1.0, 1.5])
    spec = LayerSpec.of("scenario", {"type": "crowd_crossing", "desired_speeds": speeds})
    assert spec.label == "crowd_crossing(desired_speeds=[1.0, 1.5])"
    assert spec.as_config() == {"type": "crowd_crossing", "desired_speeds": [1.0, 1.5]}
    listed = LayerSpec.of(
        "scenario", {"type": "crowd_crossing", "desired_speeds": [np.float64(1.0), 1.5]}
    )
    assert listed.label == spec.label
    assert spec.settings() == listed.settings()
