"""Crowds: every vehicle's predictor, one filter per vehicle and pedestrian (``predictor=``).

The one-on-one equivalence with ``kalman`` is in tests/test_crowd.py (one pedestrian,
one vehicle, one lane: the single engine's episode to the bit with either predictor).
"""

from __future__ import annotations

import re
import warnings

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import vpi_marl
from tests.broken_plugins import registered
from tests.helpers import HIDDEN_PEDESTRIAN
from vpi_marl import crowd_crossing_v0
from vpi_marl.crowd.engine import CrowdSimulation
from vpi_marl.crowd.scenario import CrowdCrossing, CrowdSettings, Road
from vpi_marl.crowd.vehicles import LaneFrames, Watcher, crowd_filters
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.layers.kalman import KalmanPredictor, KalmanSettings
from vpi_marl.params import make_params
from vpi_marl.specs import LayerSpec

PAPER = make_params("paper")
HORIZON, DT = PAPER.prediction_steps, PAPER.dt


def one_on_one_kalman(track: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The one-on-one Kalman predictor on ``track`` (``(k, 4)``): its mean and prediction."""
    predictor = KalmanPredictor()
    prediction = predictor.predict(track, HORIZON, DT)
    return predictor.bank.mean.copy(), prediction


def turning_walks(rng: np.random.Generator, steps: int, b: int, n: int) -> np.ndarray:
    """``(steps, 4, b, n)`` world states of pedestrians crossing from the near kerb while
    they turn along the road (0.8 rad over the walk), measured with a tracker's noise."""
    heading = np.linspace(0.5 * np.pi, 0.5 * np.pi - 0.8, steps)[:, None, None]
    v = 1.3 * np.stack([np.cos(heading), np.sin(heading)], axis=1) * np.ones((1, 1, b, n))
    start = np.stack([rng.uniform(-1.0, 1.0, (b, n)), np.full((b, n), -2.0)])
    position = start + np.cumsum(v, axis=0) * DT
    noise = (
        rng.normal(0.0, 1.0, (steps, 4, b, n)) * np.array([0.05, 0.05, 0.15, 0.15])[:, None, None]
    )
    return np.concatenate([position, v], axis=1) + noise  # type: ignore[no-any-return]


def test_each_vehicle_filters_each_pedestrian_from_its_first_sight():
    """Two-way traffic, pedestrians walking a noisy turn, each pair seen first at its own
    step (as behind a parked car): each pair's filter is the one-on-one predictor's on the
    pair's own track, and the watched prediction is that filter's, not the observed
    state's extrapolated."""
    b, n_veh, n_ped, steps = 2, 2, 2, 25
    frames = LaneFrames(PAPER, Road(3.2, (1, -1)), np.array([0, 1]))
    filters = crowd_filters(LayerSpec.of("predictor", "kalman"), PAPER, (b, n_veh, n_ped))
    kalman = Watcher(PAPER, frames, b * n_veh, filters)
    plain = Watcher(PAPER, frames, b * n_veh)
    states = turning_walks(np.random.default_rng(3), steps, b, n_ped)
    first = np.array([[[0, 3], [5, 0]], [[2, 2], [0, 7]]])  # (B, n_veh, n_ped) first sight
    running = np.ones(b, dtype=bool)
    lane = []  # each step's states in each vehicle's frame, (B, n_veh, n_ped, 4)
    for k in range(steps):
        perceived = first <= k
        kalman.observe(tuple(states[k]), perceived, running)
        plain.observe(tuple(states[k]), perceived, running)
        lane.append(np.stack(frames.to_lane(*states[k]), axis=-1))
        started = first == k  # a filter starts at its first sight, at the state seen
        np.testing.assert_array_equal(filters.mean[started], lane[k][started])
    lane_track = np.stack(lane, axis=3)  # (B, n_veh, n_ped, steps, 4)
    s = np.full((b, n_veh), -20.0)  # both vehicles 20 m before the pedestrians
    view = kalman.update(s, tuple(states[-1]), perceived)
    views_x = view.x.reshape(b, n_veh).copy()
    predicted, current = view.predicted(), view.current()
    constant = plain.update(s, tuple(states[-1]), perceived)
    compared = 0
    for i, j in np.ndindex(b, n_veh):
        means = [one_on_one_kalman(lane_track[i, j, n, first[i, j, n] :]) for n in range(n_ped)]
        for n in range(n_ped):
            np.testing.assert_array_equal(filters.mean[i, j, n], means[n][0])
        watched = int(np.flatnonzero(lane[-1][i, j, :, 0] == views_x[i, j])[0])
        row = i * n_veh + j
        np.testing.assert_array_equal(predicted[row, 0], means[watched][1])
        np.testing.assert_array_equal(current[row, 0], lane[-1][i, j, watched])  # observed
        if constant.x[row, 0] == views_x[i, j]:  # the same pedestrian, another prediction
            gap = np.abs(constant.predicted()[row, 0] - predicted[row, 0]).max()
            assert gap > 0.01, (i, j, gap)  # [m]
            compared += 1
    assert compared >= 2
    # an episode that no longer runs keeps its filters as they were
    before = filters.mean.copy()
    kalman.observe(tuple(states[-1]), perceived, np.array([True, False]))
    np.testing.assert_array_equal(filters.mean[1], before[1])
    assert not np.array_equal(filters.mean[0], before[0])


def test_the_vehicle_watches_whom_its_filter_predicts_in_its_lane():
    """A walks toward the lane and stops at the kerb's edge, B stands nearer: the constant-
    velocity prediction of A's last state stays out of the lane (B, the nearest, is
    watched), the filter still sees A walking on into it (A is watched)."""
    frames = LaneFrames(PAPER, Road(3.2, (1,)), np.array([0]))
    filters = crowd_filters(LayerSpec.of("predictor", "kalman"), PAPER, (1, 1, 2))
    kalman, plain = Watcher(PAPER, frames, 1, filters), Watcher(PAPER, frames, 1)
    perceived, running = np.ones((1, 1, 2), dtype=bool), np.ones(1, dtype=bool)
    for k in range(21):
        walking = k < 20
        y_a = -3.6 + 0.14 * min(k, 20)
        ped = (
            np.array([[5.0, 2.0]]),
            np.array([[y_a, -2.0]]),
            np.zeros((1, 2)),
            np.array([[1.4 if walking else 0.0, 0.0]]),
        )
        kalman.observe(ped, perceived, running)
    s = np.full((1, 1), -20.0)
    assert kalman.update(s, ped, perceived).x[0, 0] == 5.0  # A
    assert plain.update(s, ped, perceived).x[0, 0] == 2.0  # B


def crowd(num_envs: int, **kwargs) -> tuple[CrowdSimulation, list]:
    """The default crowd's engine of ``num_envs`` rows with the Kalman predictor, and
    four of its scenarios."""
    sampler = CrowdCrossing(PAPER, CrowdSettings())
    scenarios = [sampler.sample(np.random.default_rng(n), {}) for n in range(4)]
    sim = CrowdSimulation(
        PAPER, sampler.road, sampler.veh_lane, sampler.n_ped, num_envs, predictor="kalman", **kwargs
    )
    return sim, scenarios


def test_a_reset_row_restarts_its_filters_and_the_others_keep_theirs():
    reset, scenarios = crowd(3)
    twin, _ = crowd(3)
    alone, _ = crowd(1)
    for sim in (reset, twin):
        sim.reset(np.arange(3), scenarios[:3])
        for _ in range(35):
            sim.step()
    assert reset.watcher.tracked.all(axis=(1, 2)).any()
    reset.reset([1], [scenarios[3]])
    alone.reset([0], [scenarios[3]])
    assert not reset.watcher.tracked[1].any() and reset.watcher.tracked[[0, 2]].any()
    for _ in range(20):
        for sim in (reset, twin, alone):
            sim.step()
    f, g, h = reset.watcher.filters, twin.watcher.filters, alone.watcher.filters
    kept, again = reset.watcher.tracked[[0, 2]], reset.watcher.tracked[1]
    np.testing.assert_array_equal(kept, twin.watcher.tracked[[0, 2]])
    np.testing.assert_array_equal(again, alone.watcher.tracked[0])
    for name in ("mean", "cov", "age"):  # of the pairs with a filter
        np.testing.assert_array_equal(
            getattr(f, name)[[0, 2]][kept], getattr(g, name)[[0, 2]][kept]
        )
        np.testing.assert_array_equal(getattr(f, name)[1][again], getattr(h, name)[0][again])
    assert f.age[1][again].max() < 20 < g.age[1].max()  # row 1's filters started again
    np.testing.assert_array_equal(reset.world.veh_v[1], alone.world.veh_v[0])
    assert reset.metrics(1) == alone.metrics(0)


def test_an_episodes_filters_do_not_depend_on_the_batch():
    batch, scenarios = crowd(4)
    alone, _ = crowd(1)
    batch.reset(np.arange(4), scenarios)
    alone.reset([0], [scenarios[2]])
    while alone.running[0]:
        batch.step()
        alone.step()
    np.testing.assert_array_equal(batch.watcher.filters.mean[2], alone.watcher.filters.mean[0])
    assert batch.metrics(2) == alone.metrics(0)


def test_a_pedestrian_behind_parked_cars_is_filtered_from_its_first_sight():
    sampler = CrowdCrossing(PAPER, HIDDEN_PEDESTRIAN)
    sim = CrowdSimulation(PAPER, sampler.road, sampler.veh_lane, 1, 1, predictor="kalman")
    sim.reset([0], [sampler.sample(np.random.default_rng(0), {})])
    track, hidden_steps = [], 0
    while sim.running[0] and len(track) < 8:
        w = sim.world  # the near lane's frame is the world's
        state = [w.ped_x[0, 0], w.ped_y[0, 0], w.ped_vx[0, 0], w.ped_vy[0, 0]]
        sim.step()
        if sim.watcher.tracked[0, 0, 0]:
            track.append(state)
        else:
            hidden_steps += 1
    assert hidden_steps > 0 and len(track) == 8
    mean = one_on_one_kalman(np.array(track))[0]
    np.testing.assert_array_equal(sim.watcher.filters.mean[0, 0, 0], mean)
    from_the_start = one_on_one_kalman(np.array([track[0]] * hidden_steps + track))[0]
    assert not np.array_equal(mean, from_the_start)


def test_kalman_changes_the_crowds_vehicles_and_constant_velocity_keeps_them():
    sampler = CrowdCrossing(PAPER, CrowdSettings(pedestrians_near=6, pedestrians_far=6))
    scenarios = [sampler.sample(np.random.default_rng(n), {}) for n in range(8)]
    speeds = {}
    for predictor in (None, "constant_velocity", "kalman", {"type": "kalman", "sigma_a": 0.3}):
        extra = {} if predictor is None else {"predictor": predictor}
        sim = CrowdSimulation(PAPER, sampler.road, sampler.veh_lane, sampler.n_ped, 8, **extra)
        sim.reset(np.arange(8), scenarios)
        while sim.running.any():
            sim.step()
        key = sim.predictor_spec.label if predictor is not None else "default"
        speeds[key] = [sim.metrics(n)["vehicles"] for n in range(8)]
        assert sim.metrics(0)["predictor_layer"] == (
            "constant_velocity" if predictor is None else key
        )
    assert speeds["default"] == speeds["constant_velocity"]
    assert speeds["kalman"] != speeds["constant_velocity"]
    assert speeds["kalman(sigma_a=0.3)"] != speeds["kalman"]


# -- the envs -------------------------------------------------------------------------------
def test_the_crowd_env_with_kalman_passes_the_pettingzoo_tests():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(crowd_crossing_v0.parallel_env(predictor="kalman"), num_cycles=120)
    parallel_seed_test(lambda: crowd_crossing_v0.parallel_env(predictor="kalman"))


def test_an_automatic_reset_restarts_only_the_reset_rows_filters():
    env = crowd_crossing_v0.batched_env(4, learned=["pedestrian_0"], predictor="kalman")
    env.reset(seed=1)
    walk = {"pedestrian_0": np.tile([0.0, 1.4], (4, 1))}  # across; the rows end apart
    watcher = env.sim.watcher
    for _ in range(400):
        ended = np.flatnonzero(env._ended)  # restarted by this step
        going = np.flatnonzero(env.sim.running & watcher.tracked.any(axis=(1, 2)))
        others = np.setdiff1d(going, ended)
        ages, tracked = watcher.filters.age.copy(), watcher.tracked.copy()
        env.step(walk)
        if ended.size and others.size:
            break
    else:
        pytest.fail("no row restarted while another ran")
    assert not watcher.tracked[ended].any()  # started again with their next episode
    running = others[env.sim.running[others]]
    assert running.size
    older = watcher.filters.age[running][tracked[running]]
    assert (older == ages[running][tracked[running]] + 1).all()  # the others kept theirs


def test_torchrl_and_gymnasium_crowds_take_the_predictor():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(vpi_marl.CROWD_VEHICLE_ENV_ID, predictor="kalman")
    assert env.unwrapped.base.sim.predictor_spec.label == "kalman"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped)
    vector = gymnasium.make_vec(vpi_marl.CROWD_VEHICLE_ENV_ID, num_envs=2, predictor="kalman")
    assert vector.unwrapped.base.sim.predictor_spec.label == "kalman"
    pytest.importorskip("torchrl")
    from vpi_marl.torchrl import CrowdCrossingEnv

    crowd_env = CrowdCrossingEnv(num_envs=2, predictor={"type": "kalman", "sigma_a": 0.5})
    assert crowd_env.base.sim.predictor_spec.label == "kalman(sigma_a=0.5)"
    crowd_env.rollout(3)


# -- bad input ------------------------------------------------------------------------------
class HistoryOnly(ConstantVelocityPredictor):
    """A predictor of the per-episode and batched protocols only (no crowd form)."""


class SmoothedKalman(KalmanPredictor):
    """Changes the prediction, inherits the crowd form: it would not be its own."""

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        return super().predict(history, horizon, dt) * 0.5


@pytest.mark.parametrize(
    ("predictor", "message"),
    [
        (
            "learned",
            "predictor = 'learned' takes RL actions, which no agent of a crowd gives "
            "(a prediction per vehicle and pedestrian); expected one of "
            "['constant_velocity', 'kalman']",
        ),
        ("nonesuch", "predictor = 'nonesuch' is not registered"),
        ({"type": "kalman", "sigma_a": 0}, "sigma_a = 0: must be > 0"),
        ({"type": "kalman", "sigma": 1}, "predictor 'kalman': unknown setting"),
        ({"type": "constant_velocity", "horizon": 3}, "'constant_velocity' takes no settings"),
        (3, "predictor = 3: expected a registered name"),
    ],
)
def test_a_predictor_that_cannot_run_in_crowds_is_refused(predictor, message):
    for make in (
        lambda: crowd_crossing_v0.parallel_env(predictor=predictor),
        lambda: crowd(1, **{})[0].__class__(
            PAPER, Road(3.2, (1,)), np.array([0]), 1, 1, predictor=predictor
        ),
    ):
        with pytest.raises(ValueError, match=re.escape(message)):
            make()


def test_a_plugin_predictor_without_a_crowd_form_is_refused_naming_those_with_one():
    with registered(
        "crowd_predictors",
        ("predictor", "history_only", HistoryOnly),
        ("predictor", "smoothed", SmoothedKalman, KalmanSettings),
    ):
        with pytest.raises(
            ValueError,
            match=re.escape(
                "predictor = 'history_only' has no crowd form (a filters(shape) method: one "
                "filter per vehicle and pedestrian, see the plugin guide); expected one of "
                "['constant_velocity', 'kalman']"
            ),
        ):
            crowd_crossing_v0.parallel_env(predictor="history_only")
        with pytest.raises(
            ValueError, match="predictor = 'smoothed' overrides predict but inherits its crowd form"
        ):
            crowd_crossing_v0.batched_env(2, predictor="smoothed")
        # the one-on-one engines run them as ever
        assert vpi_marl.run_episode(predictor="smoothed", vehicle="oac", seed=0).metrics
