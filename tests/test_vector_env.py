"""The native Gymnasium vector envs: make_vec, row-by-row parity with SyncVectorEnv, autoreset."""

import os
import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium.vector.utils import batch_space

import vpi_marl
from vpi_marl.crossing_v0 import STEP_INFO_KEYS
from vpi_marl.vector import (
    AutoresetMode,
    PedestrianVectorEnv,
    SingleRoleVectorEnv,
    VehicleVectorEnv,
    autoreset_mode_of,
)

# The vehicle's observation runs the constant-velocity predictor through the per-episode
# adapter until it has a batched form; its one-time notice is not under test here.
pytestmark = pytest.mark.filterwarnings("ignore::vpi_marl.batched.adapter.PerEpisodeAdapterWarning")

needs_autoreset_mode = pytest.mark.skipif(
    AutoresetMode is None, reason="Gymnasium 1.0 has no AutoresetMode (next-step only)"
)

# (id, the simulated role's layer: the default)
CASES = [
    (vpi_marl.VEHICLE_ENV_ID, {}),
    (vpi_marl.PEDESTRIAN_ENV_ID, {}),
]
# row 1 brakes or stands (truncated), row 2 keeps its speed or walks across (terminated)
STILL = {vpi_marl.VEHICLE_ENV_ID: [-7.0], vpi_marl.PEDESTRIAN_ENV_ID: [0.0, 0.0]}
GO = {vpi_marl.VEHICLE_ENV_ID: [0.0], vpi_marl.PEDESTRIAN_ENV_ID: [0.0, 1.5]}


def _id(case):
    return case[0].split("/")[1]


def _actions(env_id, space, steps, seed):
    """Random actions, 20 % beyond the bounds (clipped) in row 0; rows 1 and 2 fixed."""
    box = space.shape[1:]
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        action = rng.uniform(space.low, space.high).astype(np.float32) * 1.2
        action[1] = np.broadcast_to(STILL[env_id], box)
        action[2] = np.broadcast_to(GO[env_id], box)
        out.append(action)
    return out


def _sync_with_the_rows_generators(env_id, num_envs, seed, **kwargs):
    """make_vec's SyncVectorEnv whose env i draws from row i's generator."""
    sync = gymnasium.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync", **kwargs)
    for i, env in enumerate(sync.envs):
        rows = np.random.SeedSequence(seed, spawn_key=(i,))
        env.unwrapped.np_random = np.random.default_rng(rows)
    return sync


def _assert_infos_equal(native, sync, keys=STEP_INFO_KEYS):
    for key in keys:
        mask = sync[f"_{key}"]
        np.testing.assert_array_equal(native[f"_{key}"], mask, err_msg=key)
        np.testing.assert_array_equal(
            native[key][mask].astype(float), sync[key][mask].astype(float), err_msg=key
        )


def _run_side_by_side(env_id, kwargs, autoreset_mode, steps=230, num_envs=3, seed=11):
    native = gymnasium.make_vec(
        env_id,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        autoreset_mode=autoreset_mode,
        **kwargs,
    )
    vector_kwargs = {} if AutoresetMode is None else {"autoreset_mode": autoreset_mode}
    sync = _sync_with_the_rows_generators(
        env_id, num_envs, seed, vector_kwargs=vector_kwargs, **kwargs
    )
    obs, infos = native.reset(seed=seed)
    s_obs, s_infos = sync.reset()
    np.testing.assert_array_equal(obs, s_obs)
    _assert_infos_equal(infos, s_infos)
    ends = {"terminated": 0, "truncated": 0}
    for action in _actions(env_id, native.action_space, steps, seed):
        obs, rewards, terminated, truncated, infos = native.step(action)
        s_obs, s_rewards, s_terminated, s_truncated, s_infos = sync.step(action)
        np.testing.assert_array_equal(obs, s_obs)
        assert obs.dtype == np.float32 and native.observation_space.contains(obs)
        np.testing.assert_array_equal(rewards, s_rewards)
        assert rewards.dtype == s_rewards.dtype == np.float64
        np.testing.assert_array_equal(terminated, s_terminated)
        np.testing.assert_array_equal(truncated, s_truncated)
        assert terminated.dtype == truncated.dtype == np.bool_
        _assert_infos_equal(infos, s_infos)
        ends["terminated"] += int(terminated.sum())
        ends["truncated"] += int(truncated.sum())
        yield infos, s_infos, terminated | truncated
    # both kinds of end happened, and episodes after them were compared too
    assert ends["terminated"] >= 1 and ends["truncated"] >= 1 and sum(ends.values()) >= 4, ends
    native.close()
    sync.close()


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_every_row_equals_sync_vector_env_next_step(case):
    env_id, kwargs = case
    mode = autoreset_mode_of("NextStep")
    restarted = 0
    previous = None
    for infos, _, ended in _run_side_by_side(env_id, kwargs, mode):
        if previous is not None and previous.any():
            # the step after an end starts the next episode
            assert (infos["t"][previous] == 0.0).all()
            restarted += int(previous.sum())
        previous = ended
    assert restarted >= 4


@needs_autoreset_mode
@pytest.mark.parametrize("case", CASES, ids=_id)
def test_every_row_equals_sync_vector_env_same_step(case):
    env_id, kwargs = case
    seen = 0
    for infos, s_infos, ended in _run_side_by_side(env_id, kwargs, AutoresetMode.SAME_STEP):
        if not ended.any():
            assert "final_obs" not in infos and "final_obs" not in s_infos
            continue
        seen += int(ended.sum())
        np.testing.assert_array_equal(infos["_final_obs"], s_infos["_final_obs"])
        np.testing.assert_array_equal(infos["_final_info"], s_infos["_final_info"])
        for row in range(len(ended)):
            if ended[row]:
                np.testing.assert_array_equal(infos["final_obs"][row], s_infos["final_obs"][row])
            else:
                assert infos["final_obs"][row] is None
        _assert_infos_equal(infos["final_info"], s_infos["final_info"])
        # the new episode's infos at the top, the ended one's in final_info
        assert (infos["t"][ended] == 0.0).all() and (infos["final_info"]["t"][ended] > 0).all()
    assert seen >= 4


def test_make_vec_gives_the_native_env_with_its_spaces_and_metadata():
    for env_id, cls in (
        (vpi_marl.VEHICLE_ENV_ID, VehicleVectorEnv),
        (vpi_marl.PEDESTRIAN_ENV_ID, PedestrianVectorEnv),
    ):
        envs = gymnasium.make_vec(env_id, num_envs=4)  # the vector entry point by default
        assert type(envs) is cls and isinstance(envs, gymnasium.vector.VectorEnv)
        single = gymnasium.make(env_id)
        assert envs.num_envs == 4 and envs.render_mode is None
        assert envs.single_observation_space == single.observation_space
        assert envs.single_action_space == single.action_space
        assert envs.observation_space == batch_space(single.observation_space, 4)
        assert envs.action_space == batch_space(single.action_space, 4)
        assert envs.metadata["autoreset_mode"] == autoreset_mode_of("NextStep")
        assert envs.spec.id == env_id
        spec = gymnasium.spec(env_id)
        assert spec.vector_entry_point == f"vpi_marl.vector:{cls.__name__}"
        obs, infos = envs.reset(seed=0)
        assert obs.shape == (4, *single.observation_space.shape)
        assert set(infos) == set(STEP_INFO_KEYS) | {f"_{key}" for key in STEP_INFO_KEYS}
        assert all(infos[f"_{key}"].all() for key in STEP_INFO_KEYS)


def test_arguments_reach_the_batched_env():
    envs = PedestrianVectorEnv(2, preset="reference", vehicle="vkc", d_safe=2.5)
    assert envs.batched.params.d_safe == 2.5 and envs.batched.params.mpc_horizon == 30
    assert envs.batched.layers.names["vehicle"] == "vkc"
    both = VehicleVectorEnv(2, predictor="learned")
    assert isinstance(both.single_action_space, gymnasium.spaces.Dict)
    both.reset(seed=0)
    obs, *_ = both.step(both.action_space.sample())  # a dict of (B, ...) arrays per kind
    assert obs.shape == (2, 11)


def test_seeding_row_i_whatever_the_batch_size():
    small, large = VehicleVectorEnv(2), VehicleVectorEnv(5)
    first = small.reset(seed=4)[0]
    np.testing.assert_array_equal(first, large.reset(seed=4)[0][:2])
    np.testing.assert_array_equal(first, small.reset(seed=4)[0])
    assert not np.array_equal(first, small.reset(seed=5)[0])
    with pytest.raises(ValueError, match=r"seed = \[1, 2\]: expected None or an integer >= 0"):
        small.reset(seed=[1, 2])
    with pytest.raises(ValueError, match=r"seed = -1: expected None or an integer >= 0"):
        small.reset(seed=-1)


def test_options_fix_the_draws_of_every_row():
    envs = PedestrianVectorEnv(3)
    obs, infos = envs.reset(seed=0, options={"d_front": 21.5, "gap_threshold": 4.0})
    np.testing.assert_allclose(obs[:, 5], -21.5)  # front bumper minus own x
    assert (infos["gap_threshold"] == 4.0).all()
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['d_fornt'\]"):
        envs.reset(options={"d_fornt": 21.5})


def test_options_fix_the_episodes_of_that_reset_only():
    # As SyncVectorEnv's: the automatic resets after it draw freely (the same draws as
    # after a reset without options, since every draw is made and then fixed).
    def later_thresholds(options):
        envs = VehicleVectorEnv(3)
        _, infos = envs.reset(seed=0, options=options)
        first = infos["gap_threshold"].copy()
        starts = [[] for _ in range(3)]
        for _ in range(250):
            *_, infos = envs.step(np.full((3, 1), -1.0))
            for row in np.flatnonzero(infos["t"] == 0.0):
                starts[row].append(infos["gap_threshold"][row])
        return first, starts

    fixed_first, fixed_later = later_thresholds({"gap_threshold": 4.0})
    free_first, free_later = later_thresholds(None)
    assert (fixed_first == 4.0).all() and not (free_first == 4.0).any()
    assert all(len(row) >= 2 for row in fixed_later)
    for fixed, free in zip(fixed_later, free_later, strict=True):
        assert fixed == free[: len(fixed)] and 4.0 not in fixed


def test_record_episode_statistics_reads_the_autoreset_mode():
    envs = gymnasium.wrappers.vector.RecordEpisodeStatistics(VehicleVectorEnv(2))
    envs.reset(seed=1)
    episodes = []
    for _ in range(120):
        *_, infos = envs.step(np.zeros((2, 1), np.float32))
        if "episode" in infos:
            episodes.extend(infos["episode"]["l"][infos["_episode"]].tolist())
    assert episodes and all(0 < length <= 100 for length in episodes)


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (np.zeros((3, 2)), r"shape \(3, 2\); expected \(3, 1\)"),
        (np.zeros((2, 1)), r"shape \(2, 1\)"),
        (np.array([[0.0], [0.0], [np.nan]]), "'vehicle' is not finite in row 2"),
        ("brake", "dtype <U5; expected real numbers"),
    ],
)
def test_bad_actions_are_refused_naming_the_row(action, match):
    envs = VehicleVectorEnv(3)
    envs.reset(seed=0)
    before = envs.batched.sim.world.veh_s.copy()
    with pytest.raises(ValueError, match=match):
        envs.step(action)
    np.testing.assert_array_equal(envs.batched.sim.world.veh_s, before)
    with pytest.raises(RuntimeError, match="reset"):
        VehicleVectorEnv(1).step(np.zeros((1, 1)))


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: VehicleVectorEnv(0), "num_envs = 0: expected an integer >= 1"),
        (lambda: VehicleVectorEnv(2.0), r"num_envs = 2\.0"),
        (lambda: VehicleVectorEnv(2, pedestrian="learned"), "pedestrian = 'learned' takes actions"),
        (lambda: PedestrianVectorEnv(2, vehicle="learned"), "vehicle = 'learned' takes actions"),
        (
            lambda: PedestrianVectorEnv(2, pedestrian="social_force"),
            r"no layer of the pedestrian takes actions \(gap_estimator = 'time_gap', pedestrian "
            r"= 'social_force', pedestrian_dynamics = 'point_mass'\), but this env learns the "
            r"pedestrian: choose an action-driven layer such as pedestrian='learned'$",
        ),
        (lambda: VehicleVectorEnv(2, vehicle="mpc"), "no layer of the vehicle takes actions"),
        (lambda: SingleRoleVectorEnv("cyclist", 2), "role = 'cyclist'"),
        (lambda: VehicleVectorEnv(2, d_saf=2.0), "unknown keyword argument.*did you mean 'd_safe'"),
        (lambda: VehicleVectorEnv(2, preset="table1"), "preset = 'table1'"),
        (lambda: VehicleVectorEnv(2, render_mode="rgb_array"), "render_mode = 'rgb_array'"),
        (lambda: VehicleVectorEnv(2, autoreset_mode="Disabled"), "autoreset_mode = 'Disabled'"),
        (lambda: VehicleVectorEnv(2, autoreset="same_step"), "takes autoreset_mode"),
        (
            lambda: VehicleVectorEnv(2, bogus=1),
            r"valid keyword arguments: num_envs, render_mode, preset, autoreset_mode, rewards, "
            r"scenario_mix, the layer kinds",
        ),
        (lambda: VehicleVectorEnv(2, strict_options=True), "always refuses an unknown reset"),
        (lambda: VehicleVectorEnv(2, infos="episode"), "infos = 'episode': the vector env's"),
    ],
)
def test_bad_arguments_raise_the_single_role_envs_errors(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_make_vec_without_importing_vpi_marl_first():
    code = (
        "import sys, warnings, gymnasium\n"
        "warnings.simplefilter('ignore')\n"
        "assert 'vpi_marl' not in sys.modules\n"
        "envs = gymnasium.make_vec('vpi_marl:vpi_marl/Vehicle-v0', num_envs=3,\n"
        "                          vectorization_mode='vector_entry_point')\n"
        "obs, _ = envs.reset(seed=0)\n"
        "envs.step(envs.action_space.sample())\n"
        "print(type(envs).__name__, obs.shape)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "VPI_MARL_DISABLE_PLUGIN_AUTOLOAD": "1"},
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "VehicleVectorEnv (3, 11)"
