"""The Kalman-filter predictor: registration, the contract, filtering, and the env."""

import itertools
import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import vpi_marl
from vpi_marl import crossing_v0, plugins, registry
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.layers.kalman import KalmanPredictor, KalmanSettings
from vpi_marl.params import make_params
from vpi_marl.specs import LayerSpec

DT = 0.1
HORIZON = 30
NOISE = np.array([0.05, 0.05, 0.15, 0.15])  # the predictor's own R: sigma_p, sigma_v


def _cv_track(n, start=(0.3, -2.0, 0.2, 1.4), dt=DT):
    """Exact constant-velocity states [x, y, vx, vy] at t = 0, dt, ..., (n - 1) dt."""
    x, y, vx, vy = start
    t = np.arange(n) * dt
    return np.column_stack([x + vx * t, y + vy * t, np.full(n, vx), np.full(n, vy)])


def _noisy(track, seed):
    return track + np.random.default_rng(seed).normal(0.0, NOISE, track.shape)


def _every_step(predictor, history, horizon=HORIZON, dt=DT):
    """Call the predictor as the simulation does: once per step on the growing history."""
    out = None
    for k in range(1, len(history) + 1):
        out = predictor.predict(history[:k], horizon, dt)
    return out


# -- registration ---------------------------------------------------------------------
def test_registered_as_a_builtin_plugin():
    entry = registry.resolve("predictor", "kalman")
    assert entry.factory is KalmanPredictor
    assert entry.plugin == "vpi_marl.layers.kalman"
    assert entry.distribution == plugins.BUILTIN_DISTRIBUTION
    order = plugins.DEFAULT_PLUGINS
    assert (
        order.index("vpi_marl.layers.kalman")
        == order.index("vpi_marl.layers.constant_velocity") + 1
    )
    assert "kalman" in registry.names("predictor")


def test_the_noise_model_is_its_settings():
    entry = registry.resolve("predictor", "kalman")
    assert entry.settings is KalmanSettings
    predictor = entry.build(make_params("paper"))
    assert (predictor.accel_std, predictor.position_std, predictor.velocity_std) == (
        1.0,
        0.05,
        0.15,
    )
    spec = LayerSpec.of("predictor", {"type": "kalman", "sigma_a": 0.5, "sigma_v": 0.3})
    tuned = spec.build(make_params("paper"))
    assert (tuned.accel_std, tuned.position_std, tuned.velocity_std) == (0.5, 0.05, 0.3)
    assert spec.label == "kalman(sigma_a=0.5, sigma_v=0.3)"


@pytest.mark.parametrize("name", ["sigma_a", "sigma_p", "sigma_v"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf"), True, "1"])
def test_rejects_invalid_noise(name, value):
    with pytest.raises(ValueError, match=f"predictor 'kalman': {name} = "):
        LayerSpec.of("predictor", {"type": "kalman", name: value})
    with pytest.raises(ValueError, match=f"^{name} = "):
        KalmanSettings(**{name: value})


def test_a_smaller_sigma_a_smooths_more():
    # a measured velocity jump moves the estimate less when sigma_a is small
    history = np.tile([0.0, -2.0, 0.0, 1.4], (20, 1))
    history[:, 1] += np.arange(20) * 0.14
    history[-1, 3] = 0.0  # the pedestrian stops
    smooth = KalmanPredictor(None, KalmanSettings(sigma_a=0.3)).predict(history, 1, DT)
    nimble = KalmanPredictor(None, KalmanSettings(sigma_a=2.0)).predict(history, 1, DT)
    assert 0.0 < nimble[0, 3] < smooth[0, 3] < 1.4


# -- the contract ---------------------------------------------------------------------
@pytest.mark.parametrize("k", [1, 2, 101])
@pytest.mark.parametrize("horizon", [1, HORIZON])
def test_shapes(k, horizon):
    history = _noisy(_cv_track(k), seed=k)
    out = KalmanPredictor(None).predict(history, horizon, DT)
    cv = ConstantVelocityPredictor().predict(history, horizon, DT)
    assert type(out) is np.ndarray
    assert out.shape == cv.shape == (horizon, 4)
    assert out.dtype == cv.dtype == np.float64
    assert np.isfinite(out).all()


def test_first_step_is_the_constant_velocity_prediction():
    state = np.array([[0.3, -2.0, 0.25, 1.37]])
    out = KalmanPredictor(None).predict(state, HORIZON, DT)
    np.testing.assert_allclose(
        out, ConstantVelocityPredictor().predict(state, HORIZON, DT), rtol=0, atol=1e-12
    )


def test_rejects_malformed_history():
    predictor = KalmanPredictor(None)
    for bad in (np.zeros((0, 4)), np.zeros(4), np.zeros((3, 2)), np.zeros((2, 4, 1))):
        with pytest.raises(ValueError, match="expected \\(k, 4\\)"):
            predictor.predict(bad, HORIZON, DT)


def test_does_not_mutate_the_history_and_returns_a_new_array():
    history = _noisy(_cv_track(40), seed=1)
    before = history.copy()
    history.setflags(write=False)  # would raise if the predictor wrote to it
    predictor = KalmanPredictor(None)
    first = _every_step(predictor, history)
    np.testing.assert_array_equal(history, before)
    first[:] = 0.0  # the caller owns its copy
    again = predictor.predict(history, HORIZON, DT)
    assert not np.shares_memory(again, history)
    np.testing.assert_array_equal(again, KalmanPredictor(None).predict(history, HORIZON, DT))


def test_predicting_does_not_change_the_filter():
    history = _noisy(_cv_track(20), seed=2)
    predictor = KalmanPredictor(None)
    out = predictor.predict(history, HORIZON, DT)
    assert predictor.seen == len(history)
    mean, cov = predictor.bank.mean.copy(), predictor.bank.cov.copy()
    np.testing.assert_array_equal(predictor.predict(history, HORIZON, DT), out)
    predictor.predict(history, 5, DT)  # another horizon: only the propagation changes
    np.testing.assert_array_equal(predictor.bank.mean, mean)
    np.testing.assert_array_equal(predictor.bank.cov, cov)
    # The prediction is the mean propagated with F, n = 1..horizon.
    m = mean
    n = np.arange(1, HORIZON + 1)[:, None] * DT
    expected = np.column_stack(
        [m[0] + n * m[2], m[1] + n * m[3], *(np.full_like(n, v) for v in m[2:])]
    )
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)


# -- filtering ------------------------------------------------------------------------
def test_constant_velocity_track_gives_the_exact_extrapolation():
    history = _cv_track(60)
    out = _every_step(KalmanPredictor(None), history)
    exact = ConstantVelocityPredictor().predict(history, HORIZON, DT)
    np.testing.assert_allclose(out, exact, rtol=0, atol=1e-9)


def test_converges_to_the_constant_velocity_extrapolation_from_a_wrong_start():
    truth = _cv_track(60)
    history = truth.copy()
    history[0, 2:] += [0.6, -0.8]  # the first observed velocity is off by 1 m/s
    predictor = KalmanPredictor(None)
    errors = []
    for k in range(1, len(history) + 1):
        out = predictor.predict(history[:k], HORIZON, DT)
        exact = ConstantVelocityPredictor().predict(truth[:k], HORIZON, DT)
        errors.append(np.abs(out - exact).max())
    assert errors[0] > 2.0  # 1 m/s for 3 s
    assert errors[10] < 0.02  # within 1 s
    assert all(later < 0.5 * earlier for earlier, later in itertools.pairwise(errors[10::10]))
    assert errors[-1] < 1e-8


def test_beats_constant_velocity_on_a_noisy_constant_velocity_track():
    truth = _cv_track(120)
    kalman_errors, cv_errors = [], []
    for seed in range(20):
        observed = _noisy(truth, seed)
        predictor = KalmanPredictor(None)
        for k in range(1, len(truth) - HORIZON + 1):
            out = predictor.predict(observed[:k], HORIZON, DT)
            if k <= 20:  # let the filter settle
                continue
            target = truth[k - 1 + HORIZON, :2]
            cv = ConstantVelocityPredictor().predict(observed[:k], HORIZON, DT)
            kalman_errors.append(np.linalg.norm(out[-1, :2] - target))
            cv_errors.append(np.linalg.norm(cv[-1, :2] - target))
    kalman_rms = np.sqrt(np.mean(np.square(kalman_errors)))
    cv_rms = np.sqrt(np.mean(np.square(cv_errors)))
    assert cv_rms > 0.55  # about 0.15 m/s * sqrt(2) * 3 s
    assert kalman_rms < 0.65 * cv_rms


def test_follows_a_pedestrian_who_stops():
    speed = np.concatenate([np.full(10, 1.4), np.linspace(1.4, 0.0, 11)[1:], np.zeros(10)])
    history = np.zeros((len(speed), 4))
    history[:, 1] = -4.0 + np.cumsum(speed) * DT
    history[:, 3] = speed
    predictor = KalmanPredictor(None)
    for k in range(1, 22):  # up to one step after the stop
        out = predictor.predict(history[:k], HORIZON, DT)
    assert abs(out[0, 3]) < 0.05
    assert abs(out[-1, 1] - history[20, 1]) < 0.2


# -- incremental processing -----------------------------------------------------------
def test_incremental_equals_batch():
    history = _noisy(_cv_track(101), seed=3)
    incremental = KalmanPredictor(None)
    for k in (1, 2, 7, 50, 101):
        batch = KalmanPredictor(None).predict(history[:k], HORIZON, DT)
        incremental.reset()
        np.testing.assert_array_equal(_every_step(incremental, history[:k]), batch)
    # Skipping steps (several new rows at once) is the same too.
    skipping = KalmanPredictor(None)
    for k in (1, 4, 5, 30, 101):
        out = skipping.predict(history[:k], HORIZON, DT)
    np.testing.assert_array_equal(out, KalmanPredictor(None).predict(history, HORIZON, DT))


def test_incremental_costs_one_filter_step_per_new_row(monkeypatch):
    history = _noisy(_cv_track(100), seed=4)
    predictor = KalmanPredictor(None)
    predictor.predict(history[:1], HORIZON, DT)
    calls = []
    bank = predictor.bank
    real = bank.step
    monkeypatch.setattr(bank, "step", lambda rows, z: (calls.append(1), real(rows, z)))
    for k in range(2, 101):
        predictor.predict(history[:k], HORIZON, DT)
    assert predictor.bank is bank
    assert len(calls) == 99
    predictor.predict(history, HORIZON, DT)  # nothing new
    assert len(calls) == 99


def _fresh(history, dt=DT):
    return KalmanPredictor(None).predict(history, HORIZON, dt)


def test_reset_starts_a_new_track():
    first = _noisy(_cv_track(50), seed=5)
    second = _noisy(_cv_track(50, start=(-1.0, -2.0, 0.0, 1.1)), seed=6)
    predictor = KalmanPredictor(None)
    _every_step(predictor, first)
    predictor.reset()
    assert predictor.seen == 0
    # Even a history as long as the one seen, or longer, is a new track after reset.
    np.testing.assert_array_equal(predictor.predict(second, HORIZON, DT), _fresh(second))
    predictor.reset()
    np.testing.assert_array_equal(_every_step(predictor, second[:10]), _fresh(second[:10]))


def test_a_history_that_does_not_continue_re_initialises():
    first = _noisy(_cv_track(50), seed=7)
    second = _noisy(_cv_track(60, start=(-1.0, -2.0, 0.0, 1.1)), seed=8)
    predictor = KalmanPredictor(None)
    _every_step(predictor, first)
    # A new episode without reset: shorter than what was processed.
    np.testing.assert_array_equal(predictor.predict(second[:1], HORIZON, DT), _fresh(second[:1]))
    np.testing.assert_array_equal(predictor.predict(second[:20], HORIZON, DT), _fresh(second[:20]))
    # As long or longer, but a different row where the last seen one was.
    np.testing.assert_array_equal(predictor.predict(first[:20], HORIZON, DT), _fresh(first[:20]))
    np.testing.assert_array_equal(predictor.predict(second[:40], HORIZON, DT), _fresh(second[:40]))
    # A different dt.
    np.testing.assert_array_equal(
        predictor.predict(second[:41], HORIZON, 0.05), _fresh(second[:41], 0.05)
    )
    np.testing.assert_array_equal(predictor.predict(second, HORIZON, 0.05), _fresh(second, 0.05))


# -- in the simulation ----------------------------------------------------------------
def test_run_episode():
    result = vpi_marl.run_episode(predictor="kalman", vehicle="oac", seed=0)
    again = vpi_marl.run_episode(predictor="kalman", vehicle="oac", seed=0)
    assert result.metrics["predictor_layer"] == "kalman"
    assert result.metrics["steps"] > 0
    assert result.metrics == again.metrics


def test_episodes_in_a_row_do_not_leak_state():
    env = crossing_v0.parallel_env(predictor="kalman", vehicle="oac")
    observations = []
    for _ in range(2):
        obs, _ = env.reset(seed=3)
        trace = [obs["pedestrian"]]
        while env.agents:
            obs, *_ = env.step({"pedestrian": np.array([0.0, 1.4], dtype=np.float32)})
            if env.agents:
                trace.append(obs["pedestrian"])
        observations.append(np.array(trace))
    np.testing.assert_array_equal(observations[0], observations[1])


@pytest.mark.parametrize("vehicle", ["learned", "oac"])
def test_parallel_api(vehicle):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the API test's dummy reset option
        parallel_api_test(
            crossing_v0.parallel_env(predictor="kalman", vehicle=vehicle, strict_options=False),
            300,
        )


@pytest.mark.parametrize("vehicle", ["learned", "oac"])
def test_same_seed_same_episode(vehicle):
    parallel_seed_test(lambda: crossing_v0.parallel_env(predictor="kalman", vehicle=vehicle))
