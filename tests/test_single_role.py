"""The single-role Gymnasium envs: registration, check_env, rollouts and crossing_v0 parity."""

import importlib.util
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vpi_marl
from vpi_marl import crossing_v0
from vpi_marl.pedestrian_v0 import PedestrianEnv
from vpi_marl.phases import Phase
from vpi_marl.single_role import SingleRoleEnv
from vpi_marl.vehicle_v0 import VehicleEnv

HAVE_PYGAME = importlib.util.find_spec("pygame") is not None

# (id, the simulated role's keyword, its built-in layers)
OTHER_ROLE = {
    vpi_marl.VEHICLE_ENV_ID: ("pedestrian", ["social_force"]),
    vpi_marl.PEDESTRIAN_ENV_ID: ("vehicle", ["vkc", "oac", "mpc"]),
}
CASES = [(env_id, kw, name) for env_id, (kw, names) in OTHER_ROLE.items() for name in names]
ROLE_OF = {vpi_marl.VEHICLE_ENV_ID: "vehicle", vpi_marl.PEDESTRIAN_ENV_ID: "pedestrian"}


def _id(case):
    return f"{case[0].split('/')[1]}-{case[2]}"


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_check_env(case):
    env_id, kw, name = case
    env = gymnasium.make(env_id, **{kw: name})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # anything check_env warns about is a failure, but
        # its advice on unbounded observations and unnormalised actions (documented)
        warnings.filterwarnings("ignore", message=".*(infinity|normalized)", category=UserWarning)
        check_env(env.unwrapped)  # the render check included: every mode offered here
    env.close()


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_rollout_until_the_episode_ends(case):
    env_id, kw, name = case
    env = gymnasium.make(env_id, **{kw: name})
    env.action_space.seed(0)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert info["ped_phase"] is Phase.APPROACH
    total, steps = 0.0, 0
    terminated = truncated = False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert isinstance(reward, float) and np.isfinite(reward)
        total += reward
        steps += 1
    assert steps <= 100
    # terminated and truncated are exclusive; truncation only at the time limit
    assert terminated != truncated
    if truncated:
        assert steps == 100 and info["t"] == pytest.approx(10.0)
    else:
        assert info["collided"] or (info["ped_done"] and info["vehicle_done"])
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.action_space.sample())
    env.close()


def test_the_simulated_role_acts_inside_the_env():
    env = gymnasium.make(vpi_marl.PEDESTRIAN_ENV_ID, vehicle="mpc")
    _, info = env.reset(seed=0, options={"d_front": 11.5, "vehicle_speed": 10.0})
    assert "mpc_infeasible_steps" in info
    # the pedestrian stands still in the lane: the MPC must brake for it
    for _ in range(20):
        *_, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["vehicle_speed"] < 10.0


def _rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out = [(obs.copy(), None, info["gap_threshold"])]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        out.append((obs.copy(), reward, terminated))
        if terminated or truncated:
            break
    return out


@pytest.mark.parametrize("env_id", list(OTHER_ROLE))
def test_same_episode_as_crossing_v0_for_the_same_seed(env_id):
    role = ROLE_OF[env_id]
    kw, (name, *_) = OTHER_ROLE[env_id]
    env = gymnasium.make(env_id, **{kw: name})
    env.action_space.seed(1)
    actions = [env.action_space.sample() for _ in range(40)]
    for seed in (0, 7):
        single = _rollout(env, seed, actions)
        parallel = crossing_v0.parallel_env(**{kw: name})
        obs, infos = parallel.reset(seed=seed)
        assert np.array_equal(single[0][0], obs[role])
        assert single[0][2] == infos[role]["gap_threshold"]
        for (s_obs, s_reward, s_term), action in zip(single[1:], actions, strict=False):
            obs, rewards, terminations, *_ = parallel.step({role: action})
            assert np.array_equal(s_obs, obs[role])
            assert s_reward == rewards[role] and s_term == terminations[role]


def test_seeding_one_generator():
    env = VehicleEnv()
    first = [env.reset(seed=5)[0]] + [env.reset()[0] for _ in range(3)]
    again = [env.reset(seed=5)[0]] + [env.reset()[0] for _ in range(3)]
    for a, b in zip(first, again, strict=True):
        assert np.array_equal(a, b)
    # the unseeded resets continue the one stream: different scenarios
    assert len({tuple(o) for o in first}) > 1
    # the Gymnasium generator is the one the scenario is drawn from
    env.np_random = np.random.default_rng(5)
    assert np.array_equal(env.reset()[0], first[0])
    assert env.crossing_env.np_random is env.np_random


def test_options_and_strict_options():
    env = PedestrianEnv()
    obs, info = env.reset(seed=0, options={"d_front": 21.5, "gap_threshold": 4.0})
    assert obs[5] == pytest.approx(-21.5)  # front bumper minus own x
    assert info["gap_threshold"] == 4.0
    with pytest.warns(UserWarning, match=r"ignoring unknown option\(s\) \['d_fornt'\]"):
        env.reset(seed=0, options={"d_fornt": 21.5})
    strict = PedestrianEnv(strict_options=True)
    with pytest.raises(ValueError, match="unknown option"):
        strict.reset(options={"d_fornt": 21.5})


def test_render_mode_is_passed_through():
    env = gymnasium.make(vpi_marl.VEHICLE_ENV_ID, render_mode="rgb_array")
    assert env.render_mode == "rgb_array" and env.unwrapped.crossing_env.render_mode == "rgb_array"
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    with pytest.raises(ValueError, match="render_mode = 'video'"):
        VehicleEnv(render_mode="video")


def test_spaces_are_crossing_v0s_and_params_pass_through():
    env = PedestrianEnv(preset="reference", vehicle="vkc", d_safe=2.5)
    parallel = crossing_v0.parallel_env(preset="reference", vehicle="vkc", d_safe=2.5)
    assert env.observation_space == parallel.observation_space("pedestrian")
    assert env.action_space == parallel.action_space("pedestrian")
    assert env.crossing_env.params.d_safe == 2.5
    assert env.crossing_env.params.mpc_horizon == 30  # the reference preset
    assert VehicleEnv().action_space.shape == (1,)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: VehicleEnv(pedestrian="learned"), "pedestrian = 'learned' takes actions"),
        (lambda: PedestrianEnv(vehicle="learned"), "vehicle = 'learned' takes actions"),
        (
            lambda: PedestrianEnv(pedestrian="social_force"),
            r"no layer of the pedestrian takes actions \(gap_estimator = 'time_gap', pedestrian "
            r"= 'social_force', pedestrian_dynamics = 'point_mass'\), but this env learns the "
            r"pedestrian: choose an action-driven layer such as pedestrian='learned'$",
        ),
        (
            lambda: VehicleEnv(vehicle="mpc"),
            r"no layer of the vehicle takes actions \(predictor = 'constant_velocity', vehicle = "
            r"'mpc', vehicle_dynamics = 'longitudinal'\), but",
        ),
        (
            lambda: VehicleEnv(pedestrian_dynamics="learned"),
            "pedestrian_dynamics = 'learned' takes actions, but this env simulates",
        ),
        (lambda: VehicleEnv(pedestrian="walker"), "pedestrian = 'walker' is not registered"),
        (lambda: VehicleEnv(preset="table1"), "preset = 'table1'"),
        (lambda: VehicleEnv(d_saf=2.0), "unknown keyword argument.*did you mean 'd_safe'"),
        (lambda: VehicleEnv(d_safe=-1.0), "d_safe"),
        (lambda: VehicleEnv(rewards=None, predictor="oracle"), "predictor = 'oracle'"),
        (lambda: SingleRoleEnv("cyclist"), "role = 'cyclist'"),
    ],
)
def test_bad_arguments_raise_clear_errors(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_bad_actions_raise_clear_errors():
    env = VehicleEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.array([np.nan], dtype=np.float32))
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step(np.zeros(2))
    env.step(100.0)  # clipped to u_max, like crossing_v0
    assert env.crossing_env.sim.world.veh_u <= env.crossing_env.params.u_max


def test_make_without_importing_vpi_marl_first():
    code = (
        "import sys, gymnasium\n"
        "assert 'vpi_marl' not in sys.modules\n"
        "for env_id in ('vpi_marl/Vehicle-v0', 'vpi_marl/Pedestrian-v0'):\n"
        "    env = gymnasium.make('vpi_marl:' + env_id)\n"
        "    obs, info = env.reset(seed=0)\n"
        "    env.step(env.action_space.sample())\n"
        "    print(env.spec.id, obs.shape)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "VPI_MARL_DISABLE_PLUGIN_AUTOLOAD": "1"},
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split("\n")[:2] == [
        "vpi_marl/Vehicle-v0 (11,)",
        "vpi_marl/Pedestrian-v0 (10,)",
    ]


def test_ids_are_registered_once_by_import():
    spec = gymnasium.spec(vpi_marl.VEHICLE_ENV_ID)
    assert spec.entry_point == "vpi_marl.vehicle_v0:VehicleEnv"
    assert spec.max_episode_steps is None  # the env truncates at time_limit itself
    assert gymnasium.spec(vpi_marl.PEDESTRIAN_ENV_ID).entry_point.endswith(":PedestrianEnv")


def test_the_docs_example_runs():
    page = (Path(__file__).parent.parent / "docs" / "gymnasium.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", page, flags=re.DOTALL)
    namespace: dict = {}
    exec(blocks[0], namespace)  # the first: an episode with check_env's env
    assert namespace["done"] and np.isfinite(namespace["episode_return"])


def _run_to_the_end(env, action, options):
    env.reset(seed=0, options=options)
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(action)
        steps += 1
        if terminated or truncated:
            return terminated, truncated, info, steps


SCENE = {"d_front": 11.5, "vehicle_speed": 10.0, "gap_threshold": 100.0}


def test_terminated_on_a_collision():
    # VKC keeps its speed; the pedestrian walks straight into the lane
    env = PedestrianEnv(vehicle="vkc")
    terminated, truncated, info, steps = _run_to_the_end(
        env, np.array([0.0, 1.5], dtype=np.float32), {**SCENE, "gap_threshold": 0.0}
    )
    assert (terminated, truncated, info["collided"]) == (True, False, True) and steps < 100


def test_terminated_when_both_roles_are_done_and_truncated_at_the_time_limit():
    env = VehicleEnv()
    terminated, truncated, info, _ = _run_to_the_end(env, np.zeros(1, np.float32), SCENE)
    assert (terminated, truncated, info["collided"]) == (True, False, False)
    assert info["ped_done"] and info["vehicle_done"]
    # braking to a stop: the vehicle never passes the crossing
    terminated, truncated, info, steps = _run_to_the_end(env, np.array([-7.0], np.float32), SCENE)
    assert (terminated, truncated, steps) == (False, True, 100) and not info["vehicle_done"]


def test_vectorised_through_make_vec_across_episode_ends():
    envs = gymnasium.make_vec(vpi_marl.VEHICLE_ENV_ID, num_envs=2, vectorization_mode="sync")
    envs.action_space.seed(0)
    obs, _ = envs.reset(seed=0)
    ended = 0
    for _ in range(150):  # every episode ends within 100 steps: autoreset runs
        obs, rewards, terminated, truncated, _ = envs.step(envs.action_space.sample())
        ended += int(np.sum(terminated | truncated))
    assert obs.shape == (2, 11) and rewards.shape == (2,) and ended >= 2
    envs.close()


def _observation_table(doc: str, heading: str) -> list[str]:
    """The lines of the reST table after ``heading``, up to its third ``=====`` rule."""
    lines = doc[doc.index(heading) :].splitlines()
    rules = [i for i, line in enumerate(lines) if line.startswith("=====  =")]
    return lines[rules[0] : rules[2] + 1]


def test_the_cards_observation_tables_are_crossing_v0s():
    """The single-role cards repeat crossing_v0's tables for help(); they must not drift."""
    from vpi_marl import crossing_v0, pedestrian_v0, vehicle_v0

    card = crossing_v0.__doc__
    assert _observation_table(vehicle_v0.__doc__, "Observation (float32)") == (
        _observation_table(card, "Vehicle observation")
    )
    assert _observation_table(pedestrian_v0.__doc__, "Observation (float32)") == (
        _observation_table(card, "Pedestrian observation")
    )


def test_render_fps_follows_dt():
    env = VehicleEnv(dt=0.05)
    assert env.metadata["render_fps"] == pytest.approx(20.0)
    assert VehicleEnv.metadata["render_fps"] == pytest.approx(10.0)
    assert env.metadata["render_modes"] == VehicleEnv.metadata["render_modes"]


PLAIN_INSTALL_CHECK = """
import sys, warnings
sys.modules["pygame"] = None  # as on a plain install: no human extra
import gymnasium
from gymnasium.utils.env_checker import check_env
import vpi_marl
from vpi_marl import crossing_v0
assert crossing_v0.metadata["render_modes"] == ["rgb_array"]
for env_id in (vpi_marl.VEHICLE_ENV_ID, vpi_marl.PEDESTRIAN_ENV_ID):
    env = gymnasium.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*(infinity|normalized)", category=UserWarning)
        check_env(env.unwrapped)
    env.close()
print("passed")
"""


def test_check_env_with_the_render_check_passes_without_pygame():
    out = subprocess.run(
        [sys.executable, "-c", PLAIN_INSTALL_CHECK],
        capture_output=True,
        text=True,
        env={**os.environ, "VPI_MARL_DISABLE_PLUGIN_AUTOLOAD": "1"},
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "passed"
