"""The batched forms of the built-in predictors equal the per-episode ones, row by row.

The tracks are the pedestrian's observed states of simulated episodes
(``run_episode(..., record=True)``) and seeded noisy random walks, fed to B episodes of
different lengths the way an engine does: one new row per step, a row reset when its
episode ends (or, for some rows, just overwritten by the next episode), rows not yet
observed. The Kalman filter bank is checked against filterpy's ``KalmanFilter``.
"""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

import vpi_marl
from vpi_marl.layers.constant_velocity import (
    ConstantVelocityPredictor,
    extrapolate,
    steps_ahead,
)
from vpi_marl.layers.kalman import KalmanPredictor, KalmanSettings

DT = 0.1
HORIZON = 15
T = 101  # rows of the preallocated history, n_steps + 1


def _walk(rng: np.random.Generator, n: int) -> np.ndarray:
    """A noisy ``(n, 4)`` random walk: velocity changes of ~0.3 m/s^2, measured with noise."""
    v = np.array([0.2, 1.3]) + np.cumsum(rng.normal(0.0, 0.03, (n, 2)), axis=0)
    p = np.array([rng.uniform(-1, 1), -4.0]) + np.cumsum(v, axis=0) * DT
    noise = rng.normal(0.0, [0.05, 0.05, 0.15, 0.15], (n, 4))
    return np.column_stack([p, v]) + noise  # type: ignore[no-any-return]


def _episode(seed: int) -> np.ndarray:
    """The pedestrian's ``(n, 4)`` states of a simulated episode."""
    vehicle = ("oac", "vkc", "mpc")[seed % 3]
    result = vpi_marl.run_episode(seed=seed, vehicle=vehicle, record=True)
    assert result.trajectory is not None
    return np.array([row["ped"] for row in result.trajectory])


@pytest.fixture(scope="module")
def tracks() -> list[np.ndarray]:
    """Simulated episodes and random walks of 1..T rows, shuffled."""
    rng = np.random.default_rng(12)
    out = [_episode(seed) for seed in range(6)]
    out += [_walk(rng, int(n)) for n in rng.integers(1, T + 1, 30)]
    out += [_walk(rng, 1), _walk(rng, T)]
    order = rng.permutation(len(out))
    return [out[i] for i in order]


def _drive(make, batched, tracks, num_envs, n_ped, steps=260, seed=0):
    """Step ``batched`` like an engine; yield its output and the per-episode predictors'.

    Each row plays episodes drawn from ``tracks`` (one per pedestrian), one new row per
    step; a finished episode makes room for the next: even rows are reset, odd rows
    simply start the next history (the predictor must notice); some rows then stay
    unobserved (length 0) for a step. Rows start at different steps.
    """
    rng = np.random.default_rng(seed)
    history = np.zeros((num_envs, n_ped, T, 4))
    length = np.zeros(num_envs, dtype=np.int64)
    single = [[make() for _ in range(n_ped)] for _ in range(num_envs)]
    current = [None] * num_envs
    wait = rng.integers(0, 5, num_envs)  # steps before the first observation
    for _ in range(steps):
        for i in range(num_envs):
            episode = current[i]
            if episode is not None and length[i] == min(len(t) for t in episode):
                current[i] = episode = None
                length[i] = 0
                if i % 2 == 0:
                    batched.reset(np.array([i]))
                    for predictor in single[i]:
                        predictor.reset()
                wait[i] = rng.integers(0, 2)
            if wait[i] > 0:
                wait[i] -= 1
                continue
            if episode is None:
                episode = current[i] = [tracks[k] for k in rng.integers(0, len(tracks), n_ped)]
            history[i, :, length[i]] = [t[length[i]] for t in episode]
            length[i] += 1
        history.setflags(write=False)  # the predictors must not write to it
        out = batched.predict(history, length, HORIZON, DT)
        expected = np.full_like(out, np.nan)
        for i in np.flatnonzero(length):
            for j in range(n_ped):
                expected[i, j] = single[i][j].predict(history[i, j, : length[i]], HORIZON, DT)
        history.setflags(write=True)
        yield out, expected, length.copy()


def _check_against_single(make, batched, tracks, num_envs, n_ped, atol):
    resets = unobserved = 0
    for out, expected, length in _drive(make, batched, tracks, num_envs, n_ped):
        assert out.shape == (num_envs, n_ped, HORIZON, 4)
        assert out.dtype == np.float64
        assert np.isfinite(out).all()  # also the rows not observed yet
        observed = length > 0
        if atol == 0:
            np.testing.assert_array_equal(out[observed], expected[observed])
        else:
            np.testing.assert_allclose(out[observed], expected[observed], rtol=0, atol=atol)
        resets += int((length == 1).sum())
        unobserved += int((~observed).sum())
    assert resets > 2 * num_envs  # several episodes per row, at different steps
    assert unobserved > 0


SETTINGS = [KalmanSettings(), KalmanSettings(sigma_a=0.4, sigma_p=0.1, sigma_v=0.3)]


@pytest.mark.parametrize("num_envs, n_ped", [(1, 1), (7, 1), (5, 2)])
def test_constant_velocity_batched_equals_per_episode_exactly(tracks, num_envs, n_ped):
    batched = ConstantVelocityPredictor().batched(num_envs, n_ped)
    _check_against_single(ConstantVelocityPredictor, batched, tracks, num_envs, n_ped, 0)


@pytest.mark.parametrize("settings", SETTINGS, ids=["default", "tuned"])
@pytest.mark.parametrize("num_envs, n_ped", [(1, 1), (7, 1), (5, 2)])
def test_kalman_batched_equals_per_episode_to_the_bit(tracks, settings, num_envs, n_ped):
    batched = KalmanPredictor(None, settings).batched(num_envs, n_ped)
    _check_against_single(
        lambda: KalmanPredictor(None, settings), batched, tracks, num_envs, n_ped, 0
    )


def test_extrapolate_is_the_same_on_one_track_and_on_a_batch():
    states = np.random.default_rng(1).normal(0.0, 3.0, (6, 3, 4))
    scale = steps_ahead(HORIZON, DT)
    out = extrapolate(states, scale)
    assert out.shape == (6, 3, HORIZON, 4)
    for i, j in np.ndindex(6, 3):
        np.testing.assert_array_equal(out[i, j], extrapolate(states[i, j], scale))
    n = np.arange(1, HORIZON + 1)[:, None] * DT
    s = states[2, 1]
    expected = np.column_stack(
        [s[0] + n * s[2], s[1] + n * s[3], *(np.full_like(n, v) for v in s[2:])]
    )
    np.testing.assert_array_equal(out[2, 1], expected)


# -- the Kalman bank against filterpy ---------------------------------------------------
def _filterpy(settings: KalmanSettings, dt: float) -> KalmanFilter:
    """filterpy's filter of the module's model, as the predictor built it before the bank."""
    from filterpy.common import Q_discrete_white_noise

    from vpi_marl.layers.kalman import transition

    kf = KalmanFilter(dim_x=4, dim_z=4)
    r = np.diag([settings.sigma_p**2] * 2 + [settings.sigma_v**2] * 2)
    kf.F, kf.H, kf.R, kf.P = transition(dt), np.eye(4), r, r.copy()
    kf.Q = Q_discrete_white_noise(2, dt, settings.sigma_a**2, block_size=2, order_by_dim=False)
    return kf


@pytest.mark.parametrize("settings", SETTINGS, ids=["default", "tuned"])
@pytest.mark.parametrize("num_envs", [1, 64])
def test_kalman_bank_equals_filterpy(settings, num_envs):
    rng = np.random.default_rng(num_envs)
    steps = 100
    history = np.stack([_walk(rng, steps) for _ in range(num_envs)])[:, None]
    start = np.zeros(num_envs, dtype=np.int64) if num_envs == 1 else rng.integers(0, 40, num_envs)
    stop = np.full(num_envs, steps) if num_envs == 1 else rng.integers(60, steps + 1, num_envs)
    batched = KalmanPredictor(None, settings).batched(num_envs)
    reference = [_filterpy(settings, DT) for _ in range(num_envs)]
    for step in range(steps + 40):
        length = np.clip(step + 1 - start, 0, stop)  # rows of different lengths
        batched.predict(history, length, HORIZON, DT)
        for i in np.flatnonzero(length):
            kf = reference[i]
            if length[i] == 1:
                kf.x = history[i, 0, 0].reshape(4, 1).copy()
            elif step + 1 - start[i] <= stop[i]:
                kf.predict()
                kf.update(history[i, 0, length[i] - 1])
            np.testing.assert_allclose(batched.bank.mean[i, 0], kf.x.ravel(), rtol=0, atol=1e-9)
            np.testing.assert_allclose(batched.bank.cov[i, 0], kf.P, rtol=0, atol=1e-9)
    assert (batched.seen == stop).all()


def test_a_bank_of_many_filters_each_as_a_bank_of_one_to_the_bit():
    """Whichever rows a step takes, and however many, each filter is the lone filter's."""
    from vpi_marl.layers.kalman import KalmanBank

    rng = np.random.default_rng(7)
    walks = np.stack([_walk(rng, 60) for _ in range(24)]).reshape(2, 3, 4, 60, 4)
    many = KalmanBank((2, 3, 4), KalmanSettings())
    many.set_dt(DT)
    many.start(..., walks[..., 0, :])
    taken = np.zeros((2, 3, 4), dtype=np.int64)  # rows each filter has taken
    for _ in range(1, 60):
        rows = rng.random((2, 3, 4)) < 0.7  # a different subset each step
        many.step(rows, walks[rows, taken[rows] + 1])
        taken[rows] += 1
    for index in np.ndindex(2, 3, 4):
        one = KalmanBank((), KalmanSettings())
        one.set_dt(DT)
        one.start(..., walks[index][0])
        for n in range(1, taken[index] + 1):
            one.step(..., walks[index][n])
        np.testing.assert_array_equal(many.mean[index], one.mean)
        np.testing.assert_array_equal(many.cov[index], one.cov)


def test_a_bank_works_the_covariance_out_once_per_age(monkeypatch):
    from vpi_marl.layers.kalman import KalmanBank

    bank = KalmanBank((3, 4), KalmanSettings())
    bank.set_dt(DT)
    sizes = []
    real = bank._covariance_step
    monkeypatch.setattr(
        bank, "_covariance_step", lambda cov: (sizes.append(len(cov)), real(cov))[1]
    )
    rng = np.random.default_rng(5)
    bank.start(..., rng.normal(size=(3, 4, 4)))
    bank.step(..., rng.normal(size=(3, 4, 4)))
    bank.start((slice(None), 0), rng.normal(size=(3, 4)))  # column 0 starts again
    bank.step(..., rng.normal(size=(3, 4, 4)))
    later = np.zeros((3, 4), dtype=bool)
    later[1:, 1:] = True
    bank.step(later, rng.normal(size=(6, 4)))
    assert sizes == [1, 2, 1] and bank.age.tolist() == [[1, 2, 2, 2], [1, 3, 3, 3], [1, 3, 3, 3]]
    # filters of one age hold the same P, those of another do not
    np.testing.assert_array_equal(bank.cov[0, 1], bank.cov[0, 3])
    assert not np.array_equal(bank.cov[0, 0], bank.cov[0, 1])


def test_kalman_filters_one_step_per_new_row_for_all_rows_at_once(monkeypatch):
    rng = np.random.default_rng(2)
    history = np.stack([_walk(rng, 30) for _ in range(8)])[:, None]
    batched = KalmanPredictor().batched(8)
    calls = []
    real = batched.bank.step
    monkeypatch.setattr(
        batched.bank, "step", lambda rows, z: (calls.append(len(rows)), real(rows, z))
    )
    length = np.ones(8, dtype=np.int64)
    batched.predict(history, length, HORIZON, DT)
    assert calls == []  # the first rows only start the filters
    for k in range(2, 31):
        length[:] = k
        batched.predict(history, length, HORIZON, DT)
    assert calls == [8] * 29
    batched.predict(history, length, HORIZON, DT)  # nothing new
    assert calls == [8] * 29


def test_kalman_batched_uses_its_predictors_settings():
    tuned = KalmanPredictor(None, KalmanSettings(sigma_a=0.3)).batched(3, 2)
    assert (tuned.num_envs, tuned.n_ped) == (3, 2)
    assert tuned.bank.accel_std == 0.3
    assert tuned.bank.mean.shape == (3, 2, 4) and tuned.bank.cov.shape == (3, 2, 4, 4)


# -- bad input --------------------------------------------------------------------------
BUILDERS = [ConstantVelocityPredictor(), KalmanPredictor()]


@pytest.mark.parametrize("predictor", BUILDERS, ids=["constant_velocity", "kalman"])
@pytest.mark.parametrize(
    "shape",
    [(3, 1, 10), (3, 1, 10, 2), (2, 1, 10, 4), (3, 2, 10, 4), (3, 1, 0, 4), (3, 10, 4)],
)
def test_rejects_a_history_of_the_wrong_shape(predictor, shape):
    batched = predictor.batched(3)
    with pytest.raises(ValueError, match=r"history of shape .*expected \(num_envs, n_ped, T, 4\)"):
        batched.predict(np.zeros(shape), np.ones(3, dtype=int), HORIZON, DT)


@pytest.mark.parametrize("predictor", BUILDERS, ids=["constant_velocity", "kalman"])
def test_rejects_bad_lengths(predictor):
    batched = predictor.batched(3)
    history = np.zeros((3, 1, 10, 4))
    with pytest.raises(ValueError, match=r"length of shape \(2,\).*expected \(3,\) integers"):
        batched.predict(history, np.ones(2, dtype=int), HORIZON, DT)
    with pytest.raises(ValueError, match="dtype float64: expected"):
        batched.predict(history, np.ones(3), HORIZON, DT)
    with pytest.raises(ValueError, match=r"length\[1\] = 11: expected 0 <= length <= 10"):
        batched.predict(history, np.array([1, 11, 2]), HORIZON, DT)
    with pytest.raises(ValueError, match=r"length\[0\] = -1: expected"):
        batched.predict(history, np.array([-1, 1, 2]), HORIZON, DT)


def test_kalman_reset_rows_start_again_and_others_continue(monkeypatch):
    rng = np.random.default_rng(3)
    history = np.stack([_walk(rng, 40) for _ in range(6)])[:, None]
    batched = KalmanPredictor().batched(6)
    length = np.full(6, 20)
    batched.predict(history, length, HORIZON, DT)
    batched.reset(np.array([1, 4]))
    assert batched.seen.tolist() == [20, 0, 20, 20, 0, 20]
    calls = []
    real = batched.bank.step
    monkeypatch.setattr(
        batched.bank, "step", lambda rows, z: (calls.append(rows.tolist()), real(rows, z))
    )
    length[:] = 21
    out = batched.predict(history, length, HORIZON, DT)
    # Rows 1 and 4 are filtered again from their first row; the others take one step.
    assert calls == [[0, 1, 2, 3, 4, 5]] + [[1, 4]] * 19
    fresh = KalmanPredictor().batched(6).predict(history, length, HORIZON, DT)
    np.testing.assert_array_equal(out, fresh)


def test_kalman_a_history_that_does_not_continue_re_initialises_its_row():
    rng = np.random.default_rng(4)
    first = np.stack([_walk(rng, 50) for _ in range(4)])[:, None]
    batched = KalmanPredictor().batched(4)
    batched.predict(first, np.full(4, 30), HORIZON, DT)
    # Row 2 gets another episode, as long and longer, without a reset.
    second = first.copy()
    second[2] = _walk(rng, 50)[None]
    length = np.array([31, 31, 35, 30])
    out = batched.predict(second, length, HORIZON, DT)
    assert batched.seen.tolist() == [31, 31, 35, 30]
    np.testing.assert_array_equal(
        out, KalmanPredictor().batched(4).predict(second, length, HORIZON, DT)
    )
    single = KalmanPredictor().predict(second[2, 0, :35], HORIZON, DT)
    np.testing.assert_array_equal(out[2, 0], single)
    # A different dt starts every row again.
    again = batched.predict(second, length, HORIZON, 0.05)
    fresh = KalmanPredictor().batched(4).predict(second, length, HORIZON, 0.05)
    np.testing.assert_array_equal(again, fresh)


@pytest.mark.parametrize("predictor", BUILDERS, ids=["constant_velocity", "kalman"])
@pytest.mark.parametrize("name", ["num_envs", "n_ped"])
@pytest.mark.parametrize("value", [0, -1, 1.0, True])
def test_rejects_a_bad_batch_size(predictor, name, value):
    sizes = {"num_envs": 2, "n_ped": 1, name: value}
    with pytest.raises(ValueError, match=f"^{name} = {value!r}: expected an integer >= 1"):
        predictor.batched(**sizes)
