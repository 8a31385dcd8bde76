"""vpi_marl.torchrl.CrossingEnv: B episodes as one TorchRL env, equal to B single envs."""

import importlib
import sys

import numpy as np
import pytest

pytest.importorskip("torch", reason="needs the rl extra: pip install 'vpi-marl[rl]'")
pytest.importorskip("torchrl", reason="needs the rl extra: pip install 'vpi-marl[rl]'")

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs.utils import RandomPolicy, check_env_specs

from vpi_marl import crossing_v0
from vpi_marl.torchrl import CrossingEnv, CrowdCrossingEnv

LAYERS = {
    "both learned": {},
    "vehicle vs social force": {"pedestrian": "social_force"},
    "pedestrian vs oac": {"vehicle": "oac"},
}

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")  # the per-episode adapter


@pytest.mark.parametrize("num_envs", [1, 16])
@pytest.mark.parametrize("layers", LAYERS.values(), ids=LAYERS.keys())
def test_the_specs_pass_torchrls_check(layers, num_envs):
    env = CrossingEnv(num_envs, **layers)
    check_env_specs(env, seed=0)
    groups = [
        role for role in ("pedestrian", "vehicle") if layers.get(role, "learned") == "learned"
    ]
    assert env.groups == groups
    sizes = {"pedestrian": (10, 2), "vehicle": (11, 1)}
    for role in groups:
        observations, actions = sizes[role]
        assert env.full_observation_spec[role, "observation"].shape == (num_envs, 1, observations)
        assert env.full_action_spec[role, "action"].shape == (num_envs, 1, actions)
        assert env.full_reward_spec[role, "reward"].shape == (num_envs, 1, 1)
        for key in ("done", "terminated", "truncated"):
            assert env.full_done_spec[role, key].shape == (num_envs, 1, 1)
            assert env.full_done_spec[key].shape == (num_envs, 1)
    assert env.full_observation_spec["state"].shape == (num_envs, 11)
    assert env.full_observation_spec["state"].dtype == torch.float32


def test_a_role_with_several_learned_layers_has_an_action_per_kind():
    env = CrossingEnv(3, pedestrian="social_force", predictor="learned")
    check_env_specs(env, seed=0)
    spec = env.full_action_spec["vehicle", "action"]
    assert set(spec.keys()) == {"vehicle", "predictor"}
    assert spec["predictor"].shape == (3, 1, env.base.params.prediction_steps, 4)


def _replay_row(layers, seed, row, data, infos):
    """Row ``row`` of a rollout played again by the single env, step by step."""
    env = crossing_v0.parallel_env(infos=infos, **layers)
    env.np_random = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(row,)))
    obs, _ = env.reset()
    steps, ends = data.shape[1], 0
    for t in range(steps):
        step = data[row, t]
        for agent in env.possible_agents:
            np.testing.assert_array_equal(step[agent, "observation"][0].numpy(), obs[agent])
        actions = {agent: step[agent, "action"][0].numpy() for agent in env.possible_agents}
        obs, rewards, terminated, truncated, info = env.step(actions)
        after = step["next"]
        for agent in env.possible_agents:
            np.testing.assert_array_equal(after[agent, "observation"][0].numpy(), obs[agent])
            assert float(after[agent, "reward"]) == pytest.approx(rewards[agent], abs=1e-5)
            assert bool(after[agent, "terminated"]) == terminated[agent]
            assert bool(after[agent, "truncated"]) == truncated[agent]
            for key, got in after[agent, "info"].items():
                expected = float(info[agent][key])
                assert float(got) == pytest.approx(expected, rel=1e-6, abs=1e-6, nan_ok=True), key
        if not env.agents:
            ends += 1
            obs, _ = env.reset()  # the row's next episode, from the same generator
    return ends


@pytest.mark.parametrize("infos", ["step", "episode"])
@pytest.mark.parametrize("layers", LAYERS.values(), ids=LAYERS.keys())
def test_each_rows_rollout_is_the_single_envs_episodes_for_its_seed(layers, infos):
    env = CrossingEnv(3, infos=infos, **layers)
    env.set_seed(11)
    torch.manual_seed(0)
    data = env.rollout(120, break_when_any_done=False)  # past each row's first episode
    assert data.shape == (3, 120)
    ends = [_replay_row(layers, 11, row, data, infos) for row in range(3)]
    assert min(ends) >= 1  # every row was reset, in the middle of the others' episodes


def test_a_partial_reset_restarts_exactly_the_masked_rows():
    env = CrossingEnv(4, pedestrian="social_force")
    env.set_seed(2)
    td = env.reset()
    for _ in range(5):
        td.set(("vehicle", "action"), torch.zeros(4, 1, 1))
        td = env.step(td)["next"]
    state = td["state"].clone()
    scenarios = list(env.base.sim.scenarios)
    mask = torch.tensor([[False], [True], [False], [True]])
    td.set("_reset", mask)
    out = env.reset(td)
    world = env.base.sim.world
    np.testing.assert_array_equal(world.k, [5, 0, 5, 0])
    kept = ~mask[:, 0]
    torch.testing.assert_close(out["state"][kept], state[kept], rtol=0, atol=0)
    assert not torch.equal(out["state"][~kept], state[~kept])
    assert not out["done"].any()
    drawn = [new is not old for new, old in zip(env.base.sim.scenarios, scenarios, strict=True)]
    assert drawn == [False, True, False, True]  # only the reset rows drew a new episode


def test_rows_do_not_depend_on_the_batch_size():
    small, large = (
        CrossingEnv(2, pedestrian="social_force"),
        CrossingEnv(5, pedestrian="social_force"),
    )
    small.set_seed(7)
    large.set_seed(7)
    a, b = small.reset(), large.reset()
    for _ in range(30):
        a.set(("vehicle", "action"), torch.full((2, 1, 1), -0.5))
        b.set(("vehicle", "action"), torch.full((5, 1, 1), -0.5))
        a, b = small.step(a)["next"], large.step(b)["next"]
        torch.testing.assert_close(a["state"], b["state"][:2], rtol=0, atol=0)


def test_a_collector_collects_batches_and_resets_ended_rows():
    env = CrossingEnv(8, infos="episode", pedestrian="social_force")
    env.set_seed(0)
    collector = Collector(
        env, RandomPolicy(env.full_action_spec), frames_per_batch=8 * 60, total_frames=8 * 120
    )
    batches = list(collector)
    collector.shutdown()
    assert [batch.shape for batch in batches] == [torch.Size([8, 60])] * 2
    data = torch.cat(batches, dim=1)
    done = data["next", "done"][..., 0]
    assert done.any()
    rows, steps = torch.nonzero(done[:, :-1], as_tuple=True)
    restarted = data["vehicle", "info", "t"][rows, steps + 1, 0]
    assert (restarted == 0.0).all()  # the step after an end starts the row's next episode
    assert torch.isfinite(data["next", "vehicle", "observation"]).all()


def test_bad_actions_are_refused_naming_the_row_and_the_agent_and_nothing_moves():
    env = CrossingEnv(4, pedestrian="social_force")
    env.set_seed(0)
    td = env.reset()
    action = torch.zeros(4, 1, 1)
    action[2, 0, 0] = float("nan")
    td.set(("vehicle", "action"), action)
    with pytest.raises(ValueError, match=r"'vehicle' is not finite in row 2"):
        env.step(td)
    np.testing.assert_array_equal(env.base.sim.world.k, 0)
    both = CrossingEnv(2)
    both.reset()
    actions = {
        "pedestrian": {"action": torch.zeros(2, 1, 2)},
        "vehicle": {"action": torch.zeros(2, 3)},
    }
    td = TensorDict(actions, batch_size=[2])
    with pytest.raises(ValueError, match=r"action for 'vehicle' has shape \(2, 3\)"):
        both.step(td)
    np.testing.assert_array_equal(both.base.sim.world.k, 0)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="infos = 'all'"):
        CrossingEnv(2, infos="all")
    with pytest.raises(ValueError, match="num_envs = 0"):
        CrossingEnv(0)
    with pytest.raises(ValueError, match="no layer takes actions"):
        CrossingEnv(2, pedestrian="social_force", vehicle="oac")
    with pytest.raises(ValueError, match="autoreset = 'next_step': the TorchRL env resets"):
        CrossingEnv(2, autoreset="next_step")
    with pytest.raises(ValueError, match="autoreset = None: the TorchRL env resets"):
        CrowdCrossingEnv(2, autoreset=None)
    # the message lists the TorchRL env's own arguments, not the batched env's autoreset
    with pytest.raises(
        ValueError,
        match=r"\['bogus'\].*num_envs, preset, device, infos, rewards, "
        r"scenario_mix, the layer kinds",
    ) as error:
        CrossingEnv(2, bogus=1)
    assert "autoreset" not in str(error.value)


def test_reset_takes_a_seed_and_options_for_every_row():
    env = CrossingEnv(3, pedestrian="social_force")
    first = env.reset(seed=3)["state"]
    torch.testing.assert_close(env.reset(seed=3)["state"], first, rtol=0, atol=0)
    assert not torch.equal(env.reset(seed=4)["state"], first)
    env.set_seed(3)
    torch.testing.assert_close(env.reset()["state"], first, rtol=0, atol=0)
    fixed = env.reset(options={"d_front": 21.5})
    assert (fixed["vehicle", "observation"][:, 0, 0] == 21.5).all()
    with pytest.raises(ValueError, match=r"reset\(\) got \['bogus'\]"):
        env.reset(bogus=1)
    partial = TensorDict({"_reset": torch.tensor([[True], [False], [False]])}, batch_size=[3])
    with pytest.raises(
        ValueError, match=r"restarts every row, but the \"_reset\" mask asks for rows \[0\]"
    ):
        env.reset(partial, seed=1)


def test_without_the_rl_extra_the_import_names_it(monkeypatch):
    for name in ("torchrl", "torchrl.data", "torchrl.envs"):
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.delitem(sys.modules, "vpi_marl.torchrl")
    with pytest.raises(ImportError, match=r"install the rl extra, pip install 'vpi-marl\[rl\]'"):
        importlib.import_module("vpi_marl.torchrl")


# -- weighted scenarios (scenario_mix) --------------------------------------------------------
def test_a_scenario_mix_draws_its_share_of_episodes_from_the_chosen_cells():
    cell = {"d_front": 11.5, "vehicle_speed": 10.0}
    env = CrossingEnv(400, pedestrian="social_force", scenario_mix=[(0.25, {}), (0.75, cell)])
    env.set_seed(3)
    env.reset()
    chosen = [(s.d_front, s.vehicle_speed) == (11.5, 10.0) for s in env.base.sim.scenarios]
    # 0.75 of the rows, plus the plain draws that land there (1 in 30): about 0.76
    assert 0.68 < np.mean(chosen) < 0.84
    only = CrossingEnv(5, pedestrian="social_force", scenario_mix=[(1.0, cell)])
    only.set_seed(3)
    only.reset()
    assert {(s.d_front, s.vehicle_speed) for s in only.base.sim.scenarios} == {(11.5, 10.0)}
    # the pedestrians' draws of a row are still its own (the rows do not depend on B)
    other = CrossingEnv(9, pedestrian="social_force", scenario_mix=[(1.0, cell)])
    other.set_seed(3)
    other.reset()
    assert other.base.sim.scenarios[:5] == only.base.sim.scenarios


def test_a_zero_weight_entry_is_never_drawn():
    env = CrossingEnv(
        200, pedestrian="social_force", scenario_mix=[(0.0, {"d_front": 11.5}), (1.0, {})]
    )
    env.set_seed(0)
    env.reset()
    env.base.reset_rows(np.arange(200))
    grid = env.base.params.d_front_grid
    draws = [s.d_front for s in env.base.sim.scenarios]
    assert set(draws) <= set(grid) and len(set(draws)) > 1
    assert draws.count(11.5) < 0.4 * len(draws)


@pytest.mark.parametrize(
    ("mix", "message"),
    [
        ([(-1.0, {})], r"scenario_mix\[0\] weight = -1.0"),
        ([(1.0, {}), (float("nan"), {})], r"scenario_mix\[1\] weight = nan"),
        ([(0.0, {})], "weights sum to > 0"),
        ([], "weights sum to > 0"),
        ([(1.0, {"d_front": 11.5, "colour": 1})], r"scenario_mix\[0\]: unknown option"),
        ([(1.0, {"vehicle_speed": 99.0})], r"scenario_mix\[0\]: options\['vehicle_speed'\]"),
        ([{"d_front": 11.5}], r"scenario_mix\[0\] = .*\(weight, options\) pair"),
    ],
)
def test_a_bad_scenario_mix_is_refused_naming_the_entry(mix, message):
    with pytest.raises(ValueError, match=message):
        CrossingEnv(2, pedestrian="social_force", scenario_mix=mix)


# -- crowds --------------------------------------------------------------------------------
def test_the_crowd_env_passes_torchrl_checks_and_resets_rows_on_its_own():
    env = CrowdCrossingEnv(4)
    check_env_specs(env)
    assert env.observation_spec["pedestrian", "observation"].shape == (4, 6, 48)
    assert env.action_spec["vehicle", "action"].shape == (4, 2, 1)
    subset = CrowdCrossingEnv(3, learned=["vehicle_0"], scenario={"type": "crowd_crossing"})
    check_env_specs(subset)
    assert list(subset.groups) == ["vehicle"]
    rollout = subset.rollout(250, break_when_any_done=False)
    done = rollout["next", "done"]
    assert done.any()  # some crowds ended and were reset in their rows
    # an agent that has ended stays done with reward 0 until its row is reset
    agent_done = rollout["next", "vehicle", "done"][..., 0, 0]
    reward = rollout["next", "vehicle", "reward"][..., 0, 0]
    after = agent_done[:, :-1] & ~done[:, :-1, 0]
    assert (reward[:, 1:][after] == 0).all()


def test_the_crowd_env_rows_are_the_batched_envs_rows():
    from vpi_marl import crowd_crossing_v0

    env = CrowdCrossingEnv(2, learned="vehicles")
    env.set_seed(5)
    first = env.reset()
    batched = crowd_crossing_v0.batched_env(2, learned="vehicles")
    observations, _ = batched.reset(seed=5)
    np.testing.assert_array_equal(
        first["vehicle", "observation"][:, 0].numpy(), observations["vehicle_0"]
    )


def test_a_crowd_whose_road_users_are_all_done_is_terminated_not_truncated():
    env = CrowdCrossingEnv(2, learned="pedestrians")
    env.set_seed(0)
    td = env.reset()
    walk = torch.tensor([0.0, 1.5]).expand(2, 6, 2).clone()
    for _ in range(199):
        td["pedestrian", "action"] = walk
        td = env.step(td)["next"]
        if td["done"].all():
            break
    assert td["done"].all() and td["terminated"].all() and not td["truncated"].any()
    assert env.base.sim.world.k.max() < env.base.params.n_steps
