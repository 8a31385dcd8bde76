"""crossing_v0's ``infos`` levels: the episode metrics as numbers, or nothing."""

import math

import numpy as np
import pytest

from vpi_marl import crossing_v0

OPTIONS = {"d_front": 16.5, "vehicle_speed": 10.0, "gap_threshold": 4.27, "ped_desired_speed": 1.59}


def _run(infos):
    env = crossing_v0.parallel_env(pedestrian="social_force", infos=infos)
    _, info = env.reset(seed=0, options=OPTIONS)
    history = [info]
    while env.agents:
        *_, info = env.step({"vehicle": np.array([0.0], np.float32)})
        history.append(info)
    return history


def test_episode_infos_are_floats_with_fixed_keys_and_end_at_the_episode_metrics():
    history = _run("episode")
    for info in history:
        assert tuple(info["vehicle"]) == crossing_v0.EPISODE_INFO_KEYS
        assert all(type(value) is float for value in info["vehicle"].values())
    last = history[-1]["vehicle"]
    full = _run("full")[-1]["vehicle"]
    assert last["min_distance"] == full["min_distance"]
    assert last["collided"] == float(full["collided"])
    assert last["t"] == full["t"]
    assert math.isnan(history[0]["vehicle"]["accepted_gap"])


def test_episode_infos_at_the_end_are_the_simulation_metrics():
    env = crossing_v0.parallel_env(pedestrian="social_force", infos="episode")
    env.reset(seed=3)
    while env.agents:
        *_, infos = env.step({"vehicle": np.array([-1.0], np.float32)})
    metrics = env.sim.metrics()
    for key in ("min_distance", "mean_speed", "max_abs_accel", "waiting_time"):
        assert infos["vehicle"][key] == pytest.approx(metrics[key]), key
    gap = metrics["accepted_gap"]
    if gap is None:
        assert math.isnan(infos["vehicle"]["accepted_gap"])
    else:
        assert infos["vehicle"]["accepted_gap"] == pytest.approx(min(gap, 100.0))


def test_no_infos_gives_empty_dicts():
    assert all(info["vehicle"] == {} for info in _run("none"))


def test_unknown_infos_level_is_refused():
    with pytest.raises(ValueError, match="infos = 'some'"):
        crossing_v0.parallel_env(infos="some")
