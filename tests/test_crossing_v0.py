"""crossing_v0: PettingZoo's own tests on the default constructors, and the documented behaviour."""

import importlib.util
import itertools
import math
import numbers
import pickle
import warnings

import numpy as np
import pettingzoo
import pytest
from gymnasium.error import DependencyNotInstalled
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test

import vpi_marl
from vpi_marl import crossing_v0, registry
from vpi_marl.kinds import STEP_KINDS
from vpi_marl.params import make_params
from vpi_marl.phases import Phase

PRESETS = ("paper", "reference")
HAVE_PYGAME = importlib.util.find_spec("pygame") is not None
OPTIONS = {"d_front": 16.5, "vehicle_speed": 10.0, "gap_threshold": 4.27, "ped_desired_speed": 1.59}


STEP_KIND_NAMES = [kind.name for kind in STEP_KINDS]


def _combinations():
    """Every combination of the road users' registered layers that builds by name, with a
    learned one (in the default scenario; each scenario has its own tests)."""
    names = [
        sorted(n for n, e in registry.layers()[kind].items() if not e.required_settings)
        for kind in STEP_KIND_NAMES
    ]
    for chosen in itertools.product(*names):
        if "learned" in chosen:
            yield dict(zip(STEP_KIND_NAMES, chosen, strict=True))


COMBINATIONS = list(_combinations())
CASES = [(preset, layers) for preset in PRESETS for layers in COMBINATIONS]


def _id(case):
    preset, layers = case
    return preset + "-" + "-".join(layers.values())


@pytest.fixture
def quiet():
    """PettingZoo's tests pass a dummy reset option and advise on unbounded spaces."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        yield


# -- the ecosystem's checks, on the default constructors ---------------------------------
def test_the_defaults_pass_every_pettingzoo_test(quiet):
    parallel_api_test(crossing_v0.parallel_env(), 300)
    api_test(crossing_v0.env(), num_cycles=200)
    parallel_seed_test(crossing_v0.parallel_env)
    assert crossing_v0.parallel_env().possible_agents == ["pedestrian", "vehicle"]


def test_the_combinations_cover_every_registered_layer():
    assert len(COMBINATIONS) >= 100
    for kind in STEP_KIND_NAMES:
        used = {c[kind] for c in COMBINATIONS}
        assert used == {n for n, e in registry.layers()[kind].items() if not e.required_settings}
        assert "learned" in used, kind


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_parallel_api(quiet, case):
    preset, layers = case
    parallel_api_test(crossing_v0.parallel_env(preset=preset, **layers), 200)


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_aec_api(quiet, case):
    preset, layers = case
    api_test(crossing_v0.env(preset=preset, **layers), num_cycles=100)


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_parallel_seed(quiet, case):
    preset, layers = case
    parallel_seed_test(lambda: crossing_v0.parallel_env(preset=preset, **layers))


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_render(real_time_off, case):
    preset, layers = case
    render_test(
        lambda render_mode: crossing_v0.env(preset=preset, render_mode=render_mode, **layers)
    )


# -- agents, spaces and actions --------------------------------------------------------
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
        assert {"ped_phase", "gap", "collided", "t"} <= set(infos[agent])


def test_agents_are_the_roles_with_a_learned_layer():
    assert crossing_v0.parallel_env(vehicle="oac").possible_agents == ["pedestrian"]
    assert crossing_v0.parallel_env(pedestrian="social_force").possible_agents == ["vehicle"]
    env = crossing_v0.parallel_env(pedestrian="social_force", vehicle="oac", predictor="learned")
    assert env.possible_agents == ["vehicle"]
    env = crossing_v0.parallel_env(
        pedestrian="social_force", vehicle="oac", pedestrian_dynamics="learned"
    )
    assert env.possible_agents == ["pedestrian"]
    with pytest.raises(
        crossing_v0.NoAgentsError, match="at least one layer must be learned"
    ) as info:
        crossing_v0.parallel_env(pedestrian="social_force", vehicle="oac")
    assert info.value.names["vehicle"] == "oac"
    again = pickle.loads(pickle.dumps(info.value))  # as from a worker process
    assert (str(again), again.names) == (str(info.value), info.value.names)


@pytest.mark.parametrize("kind", STEP_KIND_NAMES)
def test_any_kind_can_be_learned_and_its_output_is_the_action(kind):
    others = {"pedestrian": "social_force", "vehicle": "oac"}
    env = crossing_v0.parallel_env(**{**others, kind: "learned"})
    (agent,) = env.possible_agents
    layer = getattr(env.layers, kind)
    assert env.action_space(agent) is layer.action_space
    env.reset(seed=0)
    env.step({agent: env.action_space(agent).sample()})


def test_several_learned_layers_of_a_role_take_a_dict_action():
    env = crossing_v0.parallel_env(vehicle="learned", predictor="learned")
    space = env.action_space("vehicle")
    assert set(space.spaces) == {"vehicle", "predictor"}
    assert space["predictor"].shape == (15, 4) and space["vehicle"].shape == (1,)
    assert env.action_space("pedestrian").shape == (2,)
    env.reset(seed=0)
    prediction = np.zeros((15, 4), np.float32)
    env.step({"pedestrian": [0.0, 1.0], "vehicle": {"vehicle": [0.5], "predictor": prediction}})
    assert env.layers.vehicle.u_cmd == 0.5
    assert np.array_equal(env.layers.predictor.offsets, prediction)
    with pytest.raises(ValueError, match=r"'vehicle': missing kind\(s\) \['predictor'\]"):
        env.step({"pedestrian": [0.0, 1.0], "vehicle": {"vehicle": [0.5]}})
    with pytest.raises(ValueError, match=r"unknown kind\(s\) \['gap'\]"):
        env.step(
            {"pedestrian": [0.0, 1.0], "vehicle": {"vehicle": [0.5], "predictor": 0, "gap": 1}}
        )
    with pytest.raises(ValueError, match="expected a dict keyed by kind"):
        env.step({"pedestrian": [0.0, 1.0], "vehicle": [0.5]})
    with pytest.raises(ValueError, match=r"'vehicle\.predictor' has shape \(4,\)"):
        env.step({"pedestrian": [0.0, 1.0], "vehicle": {"vehicle": [0.5], "predictor": [0] * 4}})
    bad = np.full((15, 4), np.nan)
    with pytest.raises(ValueError, match=r"'vehicle\.predictor' is not finite"):
        env.step({"pedestrian": [0.0, 1.0], "vehicle": {"vehicle": [0.5], "predictor": bad}})


def test_a_multidimensional_action_is_clipped_to_its_box():
    env = crossing_v0.parallel_env(pedestrian="social_force", vehicle="oac", predictor="learned")
    env.reset(seed=0)
    env.step({"vehicle": np.full((15, 4), 1e3)})
    assert np.array_equal(env.layers.predictor.offsets, env.action_space("vehicle").high)


def test_module_follows_pettingzoo_layout():
    assert crossing_v0.metadata["name"] == "crossing_v0"
    assert "rgb_array" in crossing_v0.metadata["render_modes"]
    assert ("human" in crossing_v0.metadata["render_modes"]) is HAVE_PYGAME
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


def test_layer_specs_with_settings_reach_the_layers():
    env = crossing_v0.parallel_env(predictor={"type": "kalman", "sigma_a": 0.5})
    assert env.layers.predictor.accel_std == 0.5
    assert env.layers.names["predictor"] == "kalman(sigma_a=0.5)"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"predictor": "oracle"}, r"predictor = 'oracle' is not registered; registered: \["),
        ({"predictor": {"type": "kalman", "sigma": 1}}, r"predictor 'kalman': unknown setting"),
        ({"predictor": {"type": "kalman", "sigma_a": -1}}, r"sigma_a = -1: must be > 0"),
        ({"predictor": {"type": "kalman", "sigma_a": "a"}}, r"sigma_a = 'a': expected a finite"),
        ({"predictor": {"sigma_a": 1}}, r"a spec mapping needs 'type'"),
        ({"predictor": 3}, r"predictor = 3: expected a registered name or"),
        ({"vehicle": "policy"}, r"vehicle 'policy': checkpoint is required"),
        ({"lane_width": -1}, r"lane_width = -1"),
        ({"render_mode": "video"}, r"render_mode = 'video'"),
        ({"infos": "some"}, r"infos = 'some'"),
        (
            {"vehicel": "oac"},
            r"unknown keyword argument\(s\) \['vehicel'\] \('vehicel': did you mean 'vehicle'\?\); "
            r"valid keyword arguments: preset, render_mode, rewards, strict_options, infos, "
            r"the layer kinds gap_estimator, .* and the model "
            r"parameters dt, ",
        ),
        ({"info": "full"}, r"\['info'\] \('info': did you mean 'infos'\?\)"),
        ({"strict_options": "yes"}, r"strict_options = 'yes': expected True or False"),
        ({"rewards": lambda sim: (0.0, 0.0)}, r"rewards = .*: expected a reward function"),
        ({"rewards": 1.0}, r"rewards = 1.0: expected a reward function"),
    ],
)
def test_bad_arguments_name_what_is_wrong_and_what_is_allowed(kwargs, message):
    with pytest.raises(ValueError, match=message):
        crossing_v0.parallel_env(**kwargs)


@pytest.mark.skipif(HAVE_PYGAME, reason="with pygame installed human rendering is offered")
def test_human_rendering_without_pygame_says_how_to_install_it():
    with pytest.raises(DependencyNotInstalled, match=r"pip install 'vpi-marl\[human\]'"):
        crossing_v0.parallel_env(render_mode="human")


def test_parameter_overrides_reach_the_model():
    env = crossing_v0.parallel_env(d_safe=2.5, time_limit=1.0)
    assert env.params.d_safe == 2.5
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, _, _, truncations, _ = env.step({a: env.action_space(a).sample() for a in env.agents})
        steps += 1
    assert steps == 10 and all(truncations.values())


# -- reset options -----------------------------------------------------------------------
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


def test_an_unknown_reset_option_warns_naming_it_and_the_valid_keys():
    env = crossing_v0.parallel_env()
    with pytest.warns(UserWarning) as record:
        env.reset(seed=0, options={"speed": 3.0, "d_front": 21.5})
    (warning,) = record
    message = str(warning.message)
    assert "['speed']" in message
    assert "['d_front', 'vehicle_speed', 'gap_threshold', 'ped_desired_speed']" in message
    assert env.sim.scenario.d_front == 21.5  # the known keys still apply
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['speed'\]; valid options"):
        crossing_v0.parallel_env(strict_options=True).reset(options={"speed": 3.0})


def test_bad_option_values_are_errors():
    with pytest.raises(ValueError, match=r"options\['vehicle_speed'\] = 99"):
        crossing_v0.parallel_env().reset(options={"vehicle_speed": 99.0})
    with pytest.raises(ValueError, match=r"options\['d_front'\] = 'far'"):
        crossing_v0.parallel_env().reset(options={"d_front": "far"})


# -- actions -------------------------------------------------------------------------------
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
    pedestrian = env.unwrapped.layers.pedestrian
    before = (pedestrian.vx_cmd, pedestrian.vy_cmd)
    with pytest.raises(ValueError, match=r"no action for agent\(s\) \['vehicle'\]"):
        env.step({"pedestrian": [0.0, 1.0]})
    with pytest.raises(ValueError, match="unknown agent"):
        env.step({"pedestrian": [0.0, 1.0], "vehicle": [0.0], "cyclist": [0.0]})
    with pytest.raises(ValueError, match=r"action for 'vehicle' = .* is not finite"):
        env.step({"pedestrian": [0.0, 1.0], "vehicle": [np.nan]})
    assert (pedestrian.vx_cmd, pedestrian.vy_cmd) == before != (0.0, 1.0)  # nothing applied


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


# -- episode end ---------------------------------------------------------------------------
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
    assert infos["pedestrian"]["ped_phase"] == Phase.FINISH
    assert t < 10.0


# -- infos -----------------------------------------------------------------------------------
def _run(infos, **kwargs):
    env = crossing_v0.parallel_env(pedestrian="social_force", infos=infos, **kwargs)
    _, info = env.reset(seed=0, options=OPTIONS)
    history = [info]
    while env.agents:
        *_, info = env.step({"vehicle": np.array([0.0], np.float32)})
        history.append(info)
    return history


def test_default_infos_are_numbers_only_with_the_same_keys_every_step():
    history = _run("step", vehicle="mpc", vehicle_dynamics="learned")  # the MPC reports one
    keys = (*crossing_v0.STEP_INFO_KEYS, "mpc_infeasible_steps")
    for info in history:
        assert tuple(info["vehicle"]) == keys
        for value in info["vehicle"].values():
            assert isinstance(value, numbers.Real), value
    phases = [info["vehicle"]["ped_phase"] for info in history]
    assert phases[0] is Phase.APPROACH and Phase.CROSS in phases
    assert [int(p) for p in dict.fromkeys(phases)] == [0, 1, 2, 3]


def test_full_infos_add_the_phase_name_and_every_layer_entry():
    full = _run("full", vehicle="mpc", vehicle_dynamics="learned")
    step = _run("step", vehicle="mpc", vehicle_dynamics="learned")
    for rich, plain in zip(full, step, strict=True):
        rich, plain = rich["vehicle"], plain["vehicle"]
        assert rich["ped_state"] == Phase(plain["ped_phase"]).label
        assert {k: v for k, v in rich.items() if k != "ped_state"} == plain


def test_episode_infos_are_floats_with_fixed_keys_and_end_at_the_episode_metrics():
    history = _run("episode")
    for info in history:
        assert tuple(info["vehicle"]) == crossing_v0.EPISODE_INFO_KEYS
        assert all(type(value) is float for value in info["vehicle"].values())
    last = history[-1]["vehicle"]
    step = _run("step")[-1]["vehicle"]
    assert last["min_distance"] == step["min_distance"]
    assert last["collided"] == float(step["collided"])
    assert last["t"] == step["t"]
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


def test_mpc_fallback_count_is_in_the_infos():
    env = crossing_v0.parallel_env(vehicle="mpc")
    _, infos = env.reset(seed=0, options={"d_front": 11.5, "vehicle_speed": 10.0})
    assert infos["pedestrian"]["mpc_infeasible_steps"] == 0
    counts = []
    while env.agents:
        _, _, _, _, infos = env.step({"pedestrian": [0.0, 1.5]})
        counts.append(infos["pedestrian"]["mpc_infeasible_steps"])
    assert counts == sorted(counts) and counts[-1] > 0  # too close to stop: it falls back


# -- rendering, state, rewards ---------------------------------------------------------------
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


def test_the_env_takes_a_preset_file(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('base = "reference"\n[parameters]\nd_safe = 2.0\n')
    env = crossing_v0.parallel_env(preset=str(path))
    assert env.unwrapped.params == make_params("reference", d_safe=2.0)
