"""Scenario sampling: the paper's grid, the humans' normal draws, the options that fix them."""

import math
from collections import Counter

import numpy as np
import pytest

from vpi_marl.params import make_params
from vpi_marl.scenario import OPTION_KEYS, QUALITATIVE_SCENARIO, Scenario, sample_scenario


def test_the_qualitative_scenario_is_the_one_of_the_papers_fig_4():
    # Sec. VI-A, Fig. 4: d_front,0 = 16.5 m, 10 m/s, tau_gap = 4.27 s, v0 = 1.59 m/s
    assert QUALITATIVE_SCENARIO == {
        "d_front": 16.5,
        "vehicle_speed": 10.0,
        "gap_threshold": 4.27,
        "ped_desired_speed": 1.59,
    }
    assert tuple(QUALITATIVE_SCENARIO) == OPTION_KEYS
    params = make_params()
    assert QUALITATIVE_SCENARIO["d_front"] in params.d_front_grid
    assert QUALITATIVE_SCENARIO["vehicle_speed"] in params.speed_grid
    for seed in (0, 1, 2):
        drawn = sample_scenario(params, np.random.default_rng(seed), QUALITATIVE_SCENARIO)
        assert drawn == Scenario(**QUALITATIVE_SCENARIO)


def test_the_same_generator_state_draws_the_same_scenario():
    params = make_params()
    first = [sample_scenario(params, np.random.default_rng(7)) for _ in range(3)]
    assert first[0] == first[1] == first[2]
    rng = np.random.default_rng(7)
    successive = [sample_scenario(params, rng) for _ in range(20)]
    assert successive[0] == first[0]
    assert len(set(successive)) > 1  # the generator advances: not one scenario forever


def test_the_draws_are_the_grid_start_then_tau_gap_then_v0_in_that_order():
    params = make_params()
    scenario = sample_scenario(params, np.random.default_rng(3))
    rng = np.random.default_rng(3)
    d_front = params.d_front_grid[rng.integers(len(params.d_front_grid))]
    speed = params.speed_grid[rng.integers(len(params.speed_grid))]
    gap = rng.normal(params.gap_mean, params.gap_std)
    v0 = rng.normal(params.ped_speed_mean, params.ped_speed_std)
    while not 0.0 < v0 <= params.ped_max_speed:
        v0 = rng.normal(params.ped_speed_mean, params.ped_speed_std)
    assert scenario == Scenario(d_front, speed, gap, v0)


@pytest.mark.parametrize("key", OPTION_KEYS)
def test_fixing_one_option_leaves_the_other_draws_and_the_generator_unchanged(key):
    params = make_params()
    free_rng, fixed_rng = np.random.default_rng(11), np.random.default_rng(11)
    free = sample_scenario(params, free_rng)
    value = {"d_front": 5.0, "vehicle_speed": 3.0, "gap_threshold": -1.0}.get(key, 2.0)
    fixed = sample_scenario(params, fixed_rng, {key: value})
    assert getattr(fixed, key) == value
    for other in OPTION_KEYS:
        if other != key:
            assert getattr(fixed, other) == getattr(free, other)
    assert fixed_rng.random() == free_rng.random()  # every draw was still made


def test_the_start_is_uniform_on_the_grid_and_the_humans_are_normal():
    params = make_params()  # mu_gap = 2.5 s, sigma_gap = 4.0 s, mu_v0 = 1.4, sigma_v0 = 0.2
    rng = np.random.default_rng(0)
    drawn = [sample_scenario(params, rng) for _ in range(6000)]
    d_fronts = Counter(s.d_front for s in drawn)
    speeds = Counter(s.vehicle_speed for s in drawn)
    assert set(d_fronts) == set(params.d_front_grid) and set(speeds) == set(params.speed_grid)
    assert all(abs(n / 6000 - 1 / 6) < 0.02 for n in d_fronts.values())
    assert all(abs(n / 6000 - 1 / 5) < 0.02 for n in speeds.values())
    gaps = np.array([s.gap_threshold for s in drawn])
    v0s = np.array([s.ped_desired_speed for s in drawn])
    assert gaps.mean() == pytest.approx(2.5, abs=0.2) and gaps.std() == pytest.approx(4.0, rel=0.05)
    assert (gaps < 0.0).any()  # tau_gap is not truncated
    assert v0s.mean() == pytest.approx(1.4, abs=0.02) and v0s.std() == pytest.approx(0.2, rel=0.05)


def test_v0_is_redrawn_into_zero_to_the_pedestrian_speed_limit():
    params = make_params(ped_speed_mean=2.0, ped_speed_std=3.0)  # most draws out of range
    rng = np.random.default_rng(1)
    v0s = [sample_scenario(params, rng).ped_desired_speed for _ in range(500)]
    assert all(0.0 < v0 <= params.ped_max_speed for v0 in v0s)
    assert len(set(v0s)) == 500
    constant = make_params(ped_speed_std=0.0, gap_std=0.0)
    scenario = sample_scenario(constant, np.random.default_rng(2))
    assert (scenario.ped_desired_speed, scenario.gap_threshold) == (1.4, 2.5)


def test_option_values_at_their_bounds_are_accepted_as_floats():
    params = make_params()
    options = {
        "d_front": np.int64(12),
        "vehicle_speed": params.v_max,
        "gap_threshold": np.float32(0.5),
        "ped_desired_speed": params.ped_max_speed,
    }
    scenario = sample_scenario(params, np.random.default_rng(0), options)
    assert scenario == Scenario(12.0, 22.5, 0.5, 2.5)
    assert all(type(getattr(scenario, key)) is float for key in OPTION_KEYS)
    assert (
        sample_scenario(params, np.random.default_rng(0), {"vehicle_speed": 0.0}).vehicle_speed
        == 0.0
    )


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"v0": 1.0}, r"unknown option\(s\) \['v0'\]; valid options: \['d_front'"),
        ({"d_front": math.nan}, r"options\['d_front'\] = nan: expected a finite number"),
        ({"gap_threshold": math.inf}, r"options\['gap_threshold'\] = inf: expected a finite"),
        ({"gap_threshold": True}, r"options\['gap_threshold'\] = True: expected a finite"),
        ({"d_front": None}, r"options\['d_front'\] = None: expected a finite number"),
        ({"vehicle_speed": -0.5}, r"must lie in \[v_min, v_max\] = \[0.0, 22.5\] m/s"),
        ({"ped_desired_speed": 0.0}, r"must lie in \(0, ped_max_speed\] = \(0, 2.5\] m/s"),
        ({"ped_desired_speed": 2.6}, r"options\['ped_desired_speed'\] = 2.6: must lie in"),
    ],
)
def test_bad_options_are_value_errors_naming_the_option(options, message):
    with pytest.raises(ValueError, match=message):
        sample_scenario(make_params(), np.random.default_rng(0), options)
