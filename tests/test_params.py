"""Parameters: validation, the presets (Table I and the reference code)."""

import dataclasses
import math
import re

import pytest

from vpi_marl.params import PRESETS, Params, make_params


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("dt", 0.0),
        ("dt", -0.1),
        ("dt", math.nan),
        ("lane_width", 0.0),
        ("lane_width", -3.2),
        ("gap_std", -1.0),
        ("ped_speed_std", -0.2),
        ("d_safe", -0.5),
        ("u_min", 1.0),
    ],
)
def test_invalid_value_names_parameter_and_value(name, value):
    pattern = re.escape(f"{name} = {value!r}")
    with pytest.raises(ValueError, match=pattern):
        make_params(**{name: value})
    with pytest.raises(ValueError, match=pattern):
        Params(**{name: value})


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ((), "speed_grid = (): expected at least one value"),
        ((2.0, -1.0), "speed_grid = (2.0, -1.0): element -1.0: must be >= 0 [m/s]"),
        ((2.0, math.inf), "speed_grid = (2.0, inf): element inf: expected a finite number"),
        (("2",), "speed_grid = ('2',): element '2': expected a finite number"),
    ],
)
def test_a_grid_is_non_empty_and_each_value_finite_and_non_negative(value, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        make_params(speed_grid=value)


def test_u_min_not_below_u_max():
    with pytest.raises(ValueError, match=re.escape("u_min = 0.0 must be < u_max = 0.0")):
        make_params(u_min=0.0, u_max=0.0)


def test_unknown_parameter_name():
    with pytest.raises(ValueError, match="d_saf") as info:
        make_params(d_saf=1.0)
    assert "'d_safe'" in str(info.value)


def test_unknown_preset():
    with pytest.raises(ValueError, match=re.escape("preset = 'papr'")):
        make_params("papr")


def test_override_by_name():
    params = make_params("paper", d_safe=2.5)
    assert params.d_safe == 2.5
    assert make_params("paper").d_safe == 3.0


def test_paper_preset_is_table_one():
    p = make_params("paper")
    table = {
        "ped_max_speed": 2.5,
        "ped_max_accel": 5.0,
        "ped_mass": 80.0,
        "ped_radius": 0.27,
        "ped_speed_mean": 1.4,
        "ped_speed_std": 0.2,
        "gap_mean": 2.5,
        "gap_std": 4.0,
        "repulsion_strength": 200.0,
        "repulsion_decay": 2.6,
        "sigma_des": 1.0,
        "k_des": 300.0,
        "vehicle_mass": 2000.0,
        "drag": 100.0,
        "u_min": -7.0,
        "u_max": 7.0,
        "v_min": 0.0,
        "v_max": 22.5,
        "du_min": -5.0,
        "du_max": 5.0,
        "d_safe": 3.0,
        "mpc_horizon": 15,
        "k_p": 1.0,
        "k_i": 0.1,
        "w_v": 1.0,
        "w_u": 1.0,
        # reference-code geometry and timing
        "dt": 0.1,
        "time_limit": 10.0,
        "lane_width": 3.2,
        "num_lanes": 2,
        "ped_start_y": -2.0,
        "wait_y": -0.5,
        "wait_tolerance": 0.5,
        "destination_y": 10.0,
        "finish_tolerance": 0.5,
        "vehicle_length": 4.5,
        "vehicle_width": 2.0,
        "rear_overhang": 1.0,
        "contour_extension": 0.2,
        "prediction_steps": 15,  # N_pred: Table I's one horizon drives the predictor too
    }
    assert {name: getattr(p, name) for name in table} == table
    assert p.sigma_des_squared is True
    assert p.obstruction_radius == "pedestrian_radius"
    assert p.obstruction_includes_current is False
    assert p.integral_includes_dt is True and p.pi_anti_windup is True  # eq. 10, physical
    assert p.d_front_grid == (11.5, 16.5, 21.5, 26.5, 31.5, 36.5)
    assert p.speed_grid == (2.0, 4.0, 6.0, 8.0, 10.0)


def test_reference_preset_differences():
    paper, ref = PRESETS["paper"], PRESETS["reference"]
    assert (paper.gap_mean, paper.gap_std) == (2.5, 4.0)
    assert (ref.gap_mean, ref.gap_std) == (4.0, 2.5)  # swapped
    assert (paper.mpc_horizon, ref.mpc_horizon) == (15, 30)
    # one horizon per preset: the predictor's is the MPC's
    assert (paper.prediction_steps, ref.prediction_steps) == (15, 30)
    assert (paper.pi_anti_windup, ref.pi_anti_windup) == (True, False)
    assert ref.sigma_des_squared is False
    assert ref.obstruction_radius == "velocity_x"
    assert ref.obstruction_includes_current is True
    assert ref.collision_only_while_crossing is True
    # everything else is shared
    differing = {
        "gap_mean",
        "gap_std",
        "mpc_horizon",
        "sigma_des_squared",
        "obstruction_radius",
        "obstruction_includes_current",
        "collision_only_while_crossing",
        "finish_rule",
        "pi_anti_windup",
        "prediction_steps",
    }
    same = {f.name for f in dataclasses.fields(Params)} - differing
    assert {n: getattr(ref, n) for n in same} == {n: getattr(paper, n) for n in same}
    assert {n for n in differing if getattr(ref, n) != getattr(paper, n)} == differing


def _preset_file(tmp_path, text):
    path = tmp_path / "mine.toml"
    path.write_text(text)
    return path


def test_a_preset_file_is_a_base_preset_and_its_parameters(tmp_path):
    path = _preset_file(tmp_path, 'base = "reference"\n[parameters]\nped_speed_mean = 1.24\n')
    assert make_params(path) == make_params("reference", ped_speed_mean=1.24)
    assert make_params(str(path), ped_speed_mean=1.3, d_safe=2.5) == make_params(
        "reference", ped_speed_mean=1.3, d_safe=2.5
    )  # the caller's overrides come last
    only = _preset_file(tmp_path, "[parameters]\nd_safe = 2.0\n")
    assert make_params(only) == make_params("paper", d_safe=2.0)  # the base: paper


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("base = = 1", "not valid TOML"),
        ('bass = "paper"', r"unknown key\(s\) \['bass'\] \('bass': did you mean 'base'\?\)"),
        ('base = "table1"', r"base = 'table1': expected one of \['paper', 'reference'\]"),
        ("parameters = 3", "parameters = 3: expected a table by name"),
        ("[parameters]\nd_saf = 1.0", r"unknown parameter\(s\) \['d_saf'\]"),
        ("[parameters]\nd_safe = -1.0", r"d_safe = -1.0: must be >= 0 \[m\]"),
    ],
)
def test_a_bad_preset_file_is_named_with_what_is_wrong(tmp_path, text, message):
    path = _preset_file(tmp_path, text)
    with pytest.raises(ValueError, match=rf"^preset file '{re.escape(str(path))}': {message}"):
        make_params(path)


def test_a_missing_preset_file_and_an_unknown_name_are_errors(tmp_path):
    with pytest.raises(ValueError, match=r"preset file '.*nope.toml': No such file"):
        make_params(tmp_path / "nope.toml")
    with pytest.raises(ValueError, match=r"expected one of \['paper', 'reference'\] or a preset"):
        make_params("mine")
