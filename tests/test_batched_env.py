"""crossing_v0.batched_env: B episodes as dicts of arrays, equal to B single envs."""

from __future__ import annotations

import types

import numpy as np
import pytest

from vpi_marl import crossing_v0, crowd_crossing_v0, plugins
from vpi_marl.batched.adapter import PerEpisodeAdapterWarning
from vpi_marl.hookspecs import hookimpl
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor

ROLES = [
    {"pedestrian": "learned", "vehicle": "learned"},
    {"pedestrian": "social_force", "vehicle": "learned"},
    {"pedestrian": "learned", "vehicle": "oac"},
    {"pedestrian": "social_force", "vehicle": "learned", "predictor": "learned"},
]


def random_actions(env, steps, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        step = {}
        for agent in env.possible_agents:
            space = env.action_space(agent)
            spaces = space.spaces if hasattr(space, "spaces") else {None: space}
            parts = {
                kind: rng.uniform(box.low, box.high, (env.num_envs, *box.shape)) * 1.2
                for kind, box in spaces.items()
            }
            step[agent] = parts[None] if None in parts else parts
        out.append(step)
    return out


@pytest.mark.parametrize("layers", ROLES)
def test_every_row_equals_the_single_env_with_the_rows_generator(layers):
    num_envs, steps = 6, 60
    batched = crossing_v0.batched_env(num_envs, autoreset=None, **layers)
    observations, _ = batched.reset(seed=3)
    actions = random_actions(batched, steps, 0)
    rows = [observations]
    for step in actions:
        rows.append(batched.step(step))
    for i in range(num_envs):
        env = crossing_v0.parallel_env(**layers)
        env.np_random = np.random.default_rng(np.random.SeedSequence(3, spawn_key=(i,)))
        obs, _ = env.reset()
        for agent in obs:
            np.testing.assert_array_equal(obs[agent], rows[0][agent][i])
        for t, step in enumerate(actions):

            def row_of(action, i=i):
                return (
                    {k: v[i] for k, v in action.items()} if isinstance(action, dict) else action[i]
                )

            obs, rewards, terminated, truncated, _ = env.step(
                {agent: row_of(step[agent]) for agent in env.agents}
            )
            b_obs, b_rewards, b_terminated, b_truncated, _ = rows[t + 1]
            for agent in obs:
                np.testing.assert_array_equal(obs[agent], b_obs[agent][i])
                assert rewards[agent] == b_rewards[agent][i]
                assert terminated[agent] == b_terminated[i]
                assert truncated[agent] == b_truncated[i]
            if not env.agents:
                break


def test_row_i_does_not_depend_on_the_batch_size():
    small = crossing_v0.batched_env(2, vehicle="learned", pedestrian="social_force")
    large = crossing_v0.batched_env(5, vehicle="learned", pedestrian="social_force")
    a, _ = small.reset(seed=9)
    b, _ = large.reset(seed=9)
    np.testing.assert_array_equal(a["vehicle"], b["vehicle"][:2])
    for _ in range(150):  # past the first automatic resets
        a, *_ = small.step({"vehicle": np.full(2, -0.5)})
        b, *_ = large.step({"vehicle": np.full(5, -0.5)})
        np.testing.assert_array_equal(a["vehicle"], b["vehicle"][:2])


@pytest.mark.parametrize(
    "layers",
    [
        {"gap_estimator": "learned", "vehicle": "oac"},
        {"predictor": "learned", "pedestrian": "social_force"},
    ],
)
def test_an_ended_row_stays_as_it_ended_under_action_driven_perception(layers):
    # A learned gap or prediction is this step's action: the rows that have ended keep
    # the observation and infos they ended with, whatever actions follow.
    env = crossing_v0.batched_env(3, autoreset=None, **layers)
    env.reset(seed=2)
    ended_row = final = None
    for step in random_actions(env, 200, 0):
        observations, _, terminated, truncated, infos = env.step(step)
        if final is not None:
            for agent, obs in final[0].items():
                np.testing.assert_array_equal(observations[agent][ended_row], obs)
            np.testing.assert_array_equal(infos["gap"][ended_row], final[1])
        elif (terminated | truncated).any():
            ended_row = int(np.flatnonzero(terminated | truncated)[0])
            final = (
                {a: o[ended_row].copy() for a, o in observations.items()},
                infos["gap"][ended_row],
            )
    assert final is not None


def test_next_step_autoreset_starts_the_next_episode_after_the_end():
    env = crossing_v0.batched_env(3, vehicle="learned", pedestrian="social_force")
    env.reset(seed=1)
    ended = np.zeros(3, dtype=bool)
    for _ in range(env.params.n_steps):
        _, rewards, terminated, truncated, infos = env.step({"vehicle": np.zeros(3)})
        ended = terminated | truncated
        if ended.any():
            break
    assert ended.any()
    _, rewards, terminated, truncated, infos = env.step({"vehicle": np.zeros(3)})
    assert (infos["t"][ended] == 0.0).all()
    assert (rewards["vehicle"][ended] == 0.0).all()
    assert not (terminated[ended] | truncated[ended]).any()


def test_same_step_autoreset_reports_the_final_observation():
    env = crossing_v0.batched_env(
        2, vehicle="learned", pedestrian="social_force", autoreset="same_step"
    )
    env.reset(seed=1)
    for _ in range(env.params.n_steps):
        obs, _, terminated, truncated, infos = env.step({"vehicle": np.zeros(2)})
        if (terminated | truncated).any():
            break
    ended = terminated | truncated
    assert "final_observation" in infos
    assert (infos["t"][ended] == 0.0).all()  # the new episodes' infos
    assert (infos["final_info"]["t"][ended] > 0).all()  # those of the step that ended them
    assert not np.array_equal(obs["vehicle"][ended], infos["final_observation"]["vehicle"][ended])


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (np.zeros((4, 2)), r"shape \(4, 2\); expected \(4, 1\)"),
        (np.zeros(3), r"shape \(3,\)"),
        (np.array([0.0, np.nan, 0.0, np.inf]), "not finite in row 1"),
        ("fast", r"dtype <U4; expected real numbers"),
        (np.zeros(4, dtype=complex), r"dtype complex128; expected real numbers"),
        (np.zeros(4, dtype=bool), r"dtype bool; expected real numbers"),
        ([0.0, None, 0.0, 0.0], r"dtype object; expected real numbers"),
        ([[0.0], [0.0, 1.0], [0.0], [0.0]], "not numeric"),
    ],
)
def test_bad_actions_are_refused_naming_the_row_and_nothing_moves(action, match):
    env = crossing_v0.batched_env(4, vehicle="learned", pedestrian="social_force")
    env.reset(seed=0)
    before = env.sim.world.veh_s.copy()
    with pytest.raises(ValueError, match=match):
        env.step({"vehicle": action})
    np.testing.assert_array_equal(env.sim.world.veh_s, before)
    assert (env.sim.world.k == 0).all()


def test_missing_agents_and_bad_arguments_are_refused():
    env = crossing_v0.batched_env(2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="one entry per agent"):
        env.step({"vehicle": np.zeros(2)})
    with pytest.raises(ValueError, match="num_envs = 0"):
        crossing_v0.batched_env(0)
    with pytest.raises(ValueError, match="autoreset = 'always'"):
        crossing_v0.batched_env(2, autoreset="always")
    with pytest.raises(ValueError, match="no layer takes actions"):
        crossing_v0.batched_env(2, pedestrian="social_force", vehicle="oac")


@pytest.mark.parametrize(
    "make",
    [
        lambda: crossing_v0.parallel_env(),
        lambda: crossing_v0.batched_env(2),
        lambda: crowd_crossing_v0.parallel_env(),
        lambda: crowd_crossing_v0.batched_env(2),
    ],
    ids=["crossing", "crossing-batched", "crowd", "crowd-batched"],
)
@pytest.mark.parametrize(
    ("arguments", "match"),
    [
        ({"seed": -1}, r"seed = -1: expected None or an integer >= 0"),
        ({"seed": 1.5}, r"seed = 1.5: expected None or an integer >= 0"),
        ({"seed": True}, r"seed = True: expected None or an integer >= 0"),
        ({"options": "d_front"}, r"options = 'd_front': expected a dict"),
    ],
)
def test_bad_seeds_and_options_are_refused_naming_them(make, arguments, match):
    env = make()
    with pytest.raises(ValueError, match=match):
        env.reset(**arguments)
    env.reset(seed=np.int64(3))  # numpy's integers are ints


def test_the_global_state_matches_the_single_env():
    env = crossing_v0.batched_env(3, vehicle="learned", pedestrian="social_force")
    env.reset(seed=4)
    single = crossing_v0.parallel_env(vehicle="learned", pedestrian="social_force")
    single.np_random = np.random.default_rng(np.random.SeedSequence(4, spawn_key=(2,)))
    single.reset()
    np.testing.assert_array_equal(env.state()[2], single.state())
    assert env.state().shape == (3, *env.state_space.shape)


class UnbatchedConstantVelocity(ConstantVelocityPredictor):
    """The constant-velocity predictor with the per-episode protocol only."""

    batched = None


@pytest.fixture
def unbatched_predictor():
    @hookimpl
    def register_predictors(register):
        register("test_unbatched_cv", UnbatchedConstantVelocity)

    name = plugins.register_plugin(
        types.SimpleNamespace(register_predictors=register_predictors), name="test_unbatched"
    )
    try:
        yield "test_unbatched_cv"
    finally:
        plugins.unregister_plugin(name)


def test_a_predictor_through_the_adapter_sees_every_rows_track_as_it_is_now(unbatched_predictor):
    layers = {"pedestrian": "social_force", "vehicle": "learned"}
    native = crossing_v0.batched_env(4, **layers)
    with pytest.warns(PerEpisodeAdapterWarning):
        adapted = crossing_v0.batched_env(4, predictor=unbatched_predictor, **layers)
    a, _ = native.reset(seed=2)
    b, _ = adapted.reset(seed=2)
    np.testing.assert_array_equal(a["vehicle"], b["vehicle"])
    action = {"vehicle": np.array([[3.0], [3.0], [-7.0], [-7.0]])}  # pass, or stop
    end_steps = set()
    for step in range(2 * native.params.n_steps):  # through the automatic resets
        a, _, terminated, truncated, _ = native.step(action)
        b, *_ = adapted.step(action)
        np.testing.assert_array_equal(a["vehicle"], b["vehicle"])
        end_steps |= {(row, step) for row in np.flatnonzero(terminated | truncated)}
    assert len({step for _, step in end_steps}) > 1, "rows must end at different steps"


def test_a_bad_reset_changes_nothing():
    env = crossing_v0.batched_env(2, pedestrian="social_force", vehicle="learned")
    env.reset(seed=5)
    with pytest.raises(ValueError, match="d_front"):
        env.reset(seed=6, options={"d_front": "far"})
    for rows, match in (
        ([-1], r"rows \[-1\]: outside 0..1"),
        ([0, 0], "repeat a row"),
        ([True], r"a boolean mask of shape \(1,\); expected \(2,\)"),
        ([0.5], r"rows = \[0.5\]: expected row numbers \(integers in 0..1\) or a \(2,\)"),
        (None, "rows = None: expected row numbers"),
        ([[0], [1]], "expected row numbers"),
    ):
        with pytest.raises(ValueError, match=match):
            env.reset_rows(rows)
    for row in (2, -1, True, 0.0):
        with pytest.raises(ValueError, match=f"row = {row!r}: expected an integer in 0..1"):
            env.metrics(row)
    again = crossing_v0.batched_env(2, pedestrian="social_force", vehicle="learned")
    again.reset(seed=5)
    for _ in range(2 * env.params.n_steps):  # the same episodes, through automatic resets
        a, *_ = env.step({"vehicle": np.zeros(2)})
        b, *_ = again.step({"vehicle": np.zeros(2)})
        np.testing.assert_array_equal(a["vehicle"], b["vehicle"])


def test_reset_rows_takes_a_boolean_mask():
    env = crossing_v0.batched_env(3, pedestrian="social_force", vehicle="learned")
    env.reset(seed=5)
    for _ in range(4):
        env.step({"vehicle": np.zeros(3)})
    env.reset_rows(np.array([True, False, True]))
    np.testing.assert_array_equal(env.sim.world.k, [0, 4, 0])


def test_the_crowd_envs_reset_rows_checks_its_rows_before_anything_changes():
    env = crowd_crossing_v0.batched_env(2)
    env.reset(seed=1)
    before = env.state().copy()
    for rows in ([-1], [2], [0, 0]):
        with pytest.raises(ValueError, match="rows"):
            env.reset_rows(rows, options={"bogus": 1} if rows == [2] else None)
    np.testing.assert_array_equal(env.state(), before)


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: crossing_v0.batched_env(2), "crossing_v0_batched"),
        (lambda: crowd_crossing_v0.batched_env(2), "crowd_crossing_v0_batched"),
    ],
)
def test_the_batched_envs_have_pettingzoos_attributes(make, name):
    env = make()
    assert env.metadata["name"] == name
    assert env.num_agents == env.max_num_agents == len(env.possible_agents)
    assert env.unwrapped is env
    env.reset(seed=0)
    env.close()


def test_a_rewards_subclass_that_the_batched_env_would_not_call_is_refused():
    from vpi_marl.rewards import CrossingRewards

    class Bonus(CrossingRewards):
        def __call__(self, sim):
            r_ped, r_veh = super().__call__(sim)
            return r_ped + 1.0, r_veh

    with pytest.raises(ValueError, match="not __call__ or reset"):
        crossing_v0.batched_env(2, rewards=Bonus())
    crossing_v0.batched_env(2, rewards=CrossingRewards(collision=50.0))
