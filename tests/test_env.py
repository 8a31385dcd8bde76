"""crossing_v0: PettingZoo's own API, seed and render tests, and the documented behaviour."""

import itertools
import warnings

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test

import vpi_marl
from vpi_marl import crossing_v0, registry

LEARNED_PEDESTRIAN_OPTIONS = ("learned", "social_force")


def _combinations():
    """Every combination of registered layers with at least one learned role."""
    vehicles = registry.names("vehicle")
    for pedestrian, vehicle, predictor, gap in itertools.product(
        registry.names("pedestrian"),
        vehicles,
        registry.names("predictor"),
        registry.names("gap_estimator"),
    ):
        if "learned" in (pedestrian, vehicle):
            yield {
                "pedestrian": pedestrian,
                "vehicle": vehicle,
                "predictor": predictor,
                "gap_estimator": gap,
            }


COMBINATIONS = list(_combinations())


def _id(layers):
    return "-".join(layers.values())


def test_the_readme_example():
    env = crossing_v0.parallel_env(preset="paper", render_mode=None)
    obs, infos = env.reset(seed=0)
    assert env.agents == ["pedestrian", "vehicle"]
    obs, rewards, terminations, truncations, infos = env.step(
        {a: env.action_space(a).sample() for a in env.agents}
    )
    assert not any(terminations.values()) and not any(truncations.values())
    for agent in ("pedestrian", "vehicle"):
        assert env.observation_space(agent).contains(obs[agent])
        assert isinstance(rewards[agent], float)
        assert {"ped_state", "gap", "collided", "t"} <= set(infos[agent])


def test_the_combinations_cover_both_learned_roles_and_every_builtin():
    assert len(COMBINATIONS) >= 4
    assert {c["vehicle"] for c in COMBINATIONS} >= {"learned", "vkc", "oac"}


@pytest.mark.parametrize("layers", COMBINATIONS, ids=_id)
def test_parallel_api(layers):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the API test's dummy reset option
        parallel_api_test(crossing_v0.parallel_env(strict_options=False, **layers), 300)


@pytest.mark.parametrize("layers", COMBINATIONS, ids=_id)
def test_parallel_seed(layers):
    parallel_seed_test(lambda: crossing_v0.parallel_env(**layers))


def test_aec_api():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the API test's dummy reset option
        api_test(crossing_v0.env(strict_options=False), num_cycles=200)


def test_render_modes():
    pytest.importorskip("pygame", reason="render_mode='human' needs the 'human' extra")
    render_test(lambda render_mode: crossing_v0.env(render_mode=render_mode))


def test_rgb_frame_shows_vehicle_pedestrian_and_prediction():
    env = crossing_v0.parallel_env(render_mode="rgb_array", vehicle="oac")
    env.reset(seed=0, options={"d_front": 11.5})
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    colours = {tuple(c) for c in frame.reshape(-1, 3).astype(int).tolist()}
    from vpi_marl import rendering

    for colour in (rendering.VEHICLE, rendering.PEDESTRIAN, rendering.ROAD):
        assert colour in colours
    assert any(abs(c[0] - 150) < 40 and c[2] > 150 for c in colours)  # purple predictions


def test_agents_are_the_learned_roles():
    assert crossing_v0.parallel_env(vehicle="oac").possible_agents == ["pedestrian"]
    assert crossing_v0.parallel_env(pedestrian="social_force").possible_agents == ["vehicle"]
    with pytest.raises(ValueError, match="at least one role must be learned"):
        crossing_v0.parallel_env(pedestrian="social_force", vehicle="oac")


def test_module_follows_pettingzoo_layout():
    assert crossing_v0.metadata["name"] == "crossing_v0"
    assert set(crossing_v0.metadata["render_modes"]) == {"human", "rgb_array"}
    assert crossing_v0.metadata["render_fps"] == 10
    assert isinstance(crossing_v0.raw_env(), pettingzoo.ParallelEnv)
    assert isinstance(crossing_v0.env(), pettingzoo.AECEnv)


def test_render_fps_follows_dt_per_instance():
    env = crossing_v0.parallel_env(dt=0.05)
    assert env.metadata["render_fps"] == pytest.approx(20.0)
    assert crossing_v0.env(dt=0.05).metadata["render_fps"] == pytest.approx(20.0)
    assert crossing_v0.parallel_env().metadata["render_fps"] == pytest.approx(10.0)
    assert crossing_v0.metadata["render_fps"] == 10  # the class default: the paper's dt
    assert env.metadata["render_modes"] == crossing_v0.metadata["render_modes"]


def test_pettingzoo_registry():
    env = pettingzoo.make("parallel", vpi_marl.ENV_ID, vehicle="vkc")
    assert env.possible_agents == ["pedestrian"]
    assert isinstance(pettingzoo.make("aec", vpi_marl.ENV_ID), pettingzoo.AECEnv)


def test_spaces_are_float32_built_once_and_observations_stay_inside():
    env = crossing_v0.parallel_env()
    for agent in env.possible_agents:
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
        assert env.observation_space(agent).dtype == np.float32
        assert env.action_space(agent).dtype == np.float32
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        for agent in env.possible_agents:
            env.action_space(agent).seed(seed)
        while env.agents:
            for agent, o in obs.items():
                assert env.observation_space(agent).contains(o), (agent, o)
            obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})


def test_parameter_overrides_reach_the_model():
    env = crossing_v0.parallel_env(d_safe=2.5, time_limit=1.0)
    assert env.params.d_safe == 2.5
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, _, _, truncations, _ = env.step({a: env.action_space(a).sample() for a in env.agents})
        steps += 1
    assert steps == 10 and all(truncations.values())


def test_reset_options_fix_the_scenario():
    env = crossing_v0.parallel_env()
    options = {"d_front": 21.5, "vehicle_speed": 8.0, "gap_threshold": 3.0}
    options["ped_desired_speed"] = 1.5
    obs, infos = env.reset(seed=0, options=options)
    assert obs["vehicle"][0] == pytest.approx(21.5)
    assert obs["vehicle"][1] == obs["vehicle"][2] == pytest.approx(8.0)
    assert infos["pedestrian"]["gap_threshold"] == 3.0
    assert infos["pedestrian"]["ped_desired_speed"] == 1.5
    assert infos["pedestrian"]["gap"] == pytest.approx(21.5 / 8.0)


def test_unknown_reset_option_is_an_error_unless_lenient():
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['speed'\]"):
        crossing_v0.parallel_env().reset(options={"speed": 3.0})
    with pytest.warns(UserWarning, match="ignoring unknown option"):
        crossing_v0.parallel_env(strict_options=False).reset(options={"speed": 3.0})


@pytest.mark.parametrize(
    ("action", "message"),
    [
        ([np.nan, 1.0], "not finite"),
        ([np.inf, 1.0], "not finite"),
        ([1.0, 1.0, 1.0], "shape"),
        ([[1.0], [1.0]], "shape"),
        ([[1.0, 1.0]], "shape"),
        ("fast", "not numeric"),
    ],
)
def test_bad_actions_raise_naming_the_agent_and_space(action, message):
    env = crossing_v0.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=rf"'pedestrian'.*{message}.*Box"):
        env.step({"pedestrian": action, "vehicle": [0.0]})


def test_out_of_range_actions_are_clipped_to_the_space():
    env = crossing_v0.parallel_env(pedestrian="social_force")
    env.reset(seed=0, options={"vehicle_speed": 5.0})
    obs, *_ = env.step({"vehicle": np.array([100.0])})
    assert obs["vehicle"][3] == pytest.approx(0.5)  # u_max, then the rate limit 5 m/s^3 * dt
    obs, *_ = env.step({"vehicle": 3.0})  # a scalar is accepted for a (1,) space
    assert obs["vehicle"][3] == pytest.approx(1.0)


def test_missing_or_unknown_agents_in_actions_are_errors():
    env = crossing_v0.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="no action for agent 'vehicle'"):
        env.step({"pedestrian": [0.0, 1.0]})
    with pytest.raises(ValueError, match="unknown agent"):
        env.step({"pedestrian": [0.0, 1.0], "vehicle": [0.0], "cyclist": [0.0]})


def test_step_before_reset_and_after_the_end_are_errors():
    env = crossing_v0.parallel_env(time_limit=0.2)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step({})
    env.reset(seed=0)
    env.step({"pedestrian": [0.0, 1.0], "vehicle": [0.0]})
    env.step({"pedestrian": [0.0, 1.0], "vehicle": [0.0]})
    assert env.agents == []
    with pytest.raises(RuntimeError, match="episode ended"):
        env.step({"pedestrian": [0.0, 1.0], "vehicle": [0.0]})


def test_collision_terminates_every_agent():
    env = crossing_v0.parallel_env(vehicle="vkc")
    env.reset(seed=0, options={"d_front": 5.0, "vehicle_speed": 6.0})
    for _ in range(100):
        _, rewards, terminations, truncations, infos = env.step({"pedestrian": [0.0, 2.5]})
        if not env.agents:
            break
    assert infos["pedestrian"]["collided"] and terminations["pedestrian"]
    assert not truncations["pedestrian"]
    assert rewards["pedestrian"] <= -10.0


def test_episode_terminates_when_both_roles_are_done():
    env = crossing_v0.parallel_env(vehicle="vkc")
    env.reset(seed=0, options={"d_front": 11.5, "vehicle_speed": 10.0})
    t = 0.0
    while env.agents:
        walk = 2.0 if t >= 2.0 else 0.0
        _, _, terminations, truncations, infos = env.step({"pedestrian": [0.0, walk]})
        t = infos["pedestrian"]["t"]
    assert terminations["pedestrian"] and not truncations["pedestrian"]
    assert infos["pedestrian"]["ped_done"] and infos["pedestrian"]["vehicle_done"]
    assert t < 10.0


def test_invalid_render_mode_and_unknown_layer_are_errors():
    with pytest.raises(ValueError, match="render_mode = 'video'"):
        crossing_v0.parallel_env(render_mode="video")
    with pytest.raises(ValueError, match=r"predictor = 'oracle' is not registered"):
        crossing_v0.parallel_env(predictor="oracle")
    with pytest.raises(ValueError, match="lane_width = -1"):
        crossing_v0.parallel_env(lane_width=-1)


def test_mpc_fallback_count_is_in_the_infos():
    env = crossing_v0.parallel_env(vehicle="mpc")
    _, infos = env.reset(seed=0, options={"d_front": 11.5, "vehicle_speed": 10.0})
    assert infos["pedestrian"]["mpc_infeasible_steps"] == 0
    counts = []
    while env.agents:
        _, _, _, _, infos = env.step({"pedestrian": [0.0, 1.5]})
        counts.append(infos["pedestrian"]["mpc_infeasible_steps"])
    assert counts == sorted(counts) and counts[-1] > 0  # too close to stop: it falls back


def test_global_state_for_centralised_critics():
    env = crossing_v0.parallel_env(vehicle="oac")
    env.reset(seed=0, options={"d_front": 21.5, "vehicle_speed": 8.0, "gap_threshold": 3.0})
    state = env.state()
    assert env.state_space.contains(state)
    assert state[6] == pytest.approx(21.5) and state[7] == pytest.approx(8.0)
    assert state[5] == pytest.approx(3.0) and state[-1] == 0.0
    env.step({"pedestrian": [0.0, 1.0]})
    assert env.state()[-1] == pytest.approx(0.1)
    assert env.state_space.contains(env.state())


def test_no_proximity_penalty_for_a_pedestrian_waiting_at_the_kerb():
    env = crossing_v0.parallel_env(pedestrian="social_force", d_safe=3.0)
    env.reset(seed=0, options={"d_front": 11.5, "vehicle_speed": 8.0, "gap_threshold": 99.0})
    distances, rewards = [], []
    while env.agents:
        _, reward, _, _, infos = env.step({"vehicle": [0.0]})
        distances.append(infos["vehicle"]["distance"])
        rewards.append(reward["vehicle"])
    passing = [r for d, r in zip(distances, rewards, strict=True) if d < 1.5]
    assert passing, "the vehicle never passed the waiting pedestrian"
    assert max(passing) > -0.2  # speed tracking and smoothness only, no proximity term
