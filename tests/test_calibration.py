"""Calibration: known parameters recovered from simulated tracks in the VCI layout.

The round trips write simulated tracks with parameters unlike the presets' to a
clone-like directory, read it back with :func:`vpi_marl.vci.read_dataset` and check that
:func:`vpi_marl.calibration.calibrate` recovers them; each tolerance is stated where it
is used, from the sample size.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vpi_marl import simulated_tracks
from vpi_marl.calibration import (
    CART_LENGTH,
    CART_WIDTH,
    FITS,
    CannotEstimate,
    calibrate,
    censoring_bounds,
    encounters,
    fit_gap_threshold,
    replay,
    walk,
)
from vpi_marl.params import make_params, read_preset_file
from vpi_marl.vci import Track, read_dataset, write_clip

#: The fixtures' frame rate [1/s]: the simulator's own step, to keep the suite fast.
FPS = 10.0
#: The known parameters, all unlike the presets' (paper: 1.4, 0.2; 200 N, 2.6 1/m;
#: 2.5 s, 4.0 s).
SPEED_MEAN, SPEED_STD = 1.2, 0.15
STRENGTH, DECAY = 600.0, 1.5
GAP_MEAN, GAP_STD = 3.5, 1.0


def _free_walkers(root, rng, n=40):
    """``n`` pedestrians walking freely for 8 s with v0 ~ N(SPEED_MEAN, SPEED_STD)."""
    params = make_params("paper", dt=1.0 / FPS)
    frames = np.arange(80)
    no_vehicle = np.full((len(frames), 4), np.nan)
    speeds = rng.normal(SPEED_MEAN, SPEED_STD, size=n)
    tracks = []
    for i, v0 in enumerate(speeds):
        y = float(i)  # one lane each
        states = walk(params, (0.0, y, v0, 0.0), (40.0, y), v0, no_vehicle, 0.0, 1.0)
        tracks.append(Track(i + 1, frames, states))
    write_clip(root, "p2p_uni/free_walking_01", tracks[: n // 2])
    write_clip(root, "p2p_bi/free_walking_02", tracks[n // 2 :])
    return speeds


def _cart_clips(root, rng, clips=6, per_clip=4):
    """Clips of a cart driving along +x past pedestrians crossing its path (+y).

    Each pedestrian walks from y = -7 m toward y = +7 m, starting so that it reaches
    the cart's path a little before or after the cart (one that would come within
    0.3 m of the contour is drawn again), and its track ends within 5 cm of its
    destination; the repulsion is STRENGTH, DECAY. Returns each pedestrian's v0
    by (clip, id).
    """
    params = make_params("paper", dt=1.0 / FPS)
    frames = np.arange(300)
    t = frames / FPS
    zeros = np.zeros_like(t)
    speeds = {}
    for c in range(clips):
        cart_speed = rng.uniform(1.5, 3.5)
        x_cart = -12.0 + cart_speed * t
        rows = np.column_stack([x_cart, zeros, zeros + 1.0, zeros])  # x, y, cos psi, sin psi
        cart = Track(1, frames, np.column_stack([x_cart, zeros, zeros, zeros + cart_speed]))
        pedestrians = []
        name = f"lateral_{c + 1:02d}"
        while len(pedestrians) < per_clip:
            v0 = rng.normal(1.3, 0.1)
            x0 = rng.uniform(-3.0, 6.0)
            passes = (x0 + 12.0) / cart_speed  # the cart's centre on the pedestrian's line
            start = max(0.0, passes - 7.0 / v0 + rng.uniform(-1.5, 1.5))
            k0 = round(start * FPS)
            states = walk(params, (x0, -7.0, 0.0, v0), (x0, 7.0), v0, rows[k0:], STRENGTH, DECAY)
            if _closest(states, rows[k0:]) < 0.3:  # no collisions: CITR has none
                continue
            end = int(np.flatnonzero(np.hypot(states[:, 0] - x0, states[:, 1] - 7.0) < 0.05)[0])
            pedestrians.append(
                Track(len(pedestrians) + 1, frames[k0 : k0 + end + 1], states[: end + 1])
            )
            speeds[(name, len(pedestrians))] = v0
        write_clip(root, f"vci_lat_uni/{name}", pedestrians, [cart])
    return speeds


def _closest(states, rows):
    """The pedestrian's smallest distance [m] to the cart's contour (centre at rows' x)."""
    dx = np.maximum(np.abs(states[:, 0] - rows[:, 0]) - CART_LENGTH / 2, 0.0)
    dy = np.maximum(np.abs(states[:, 1] - rows[:, 1]) - CART_WIDTH / 2, 0.0)
    return float(np.hypot(dx, dy).min())


def test_walking_speed_and_repulsion_are_recovered_from_cart_clips(tmp_path):
    rng = np.random.default_rng(11)
    speeds = _free_walkers(tmp_path, rng)
    _cart_clips(tmp_path, rng)
    dataset = read_dataset("citr", tmp_path, fps=FPS)
    result = calibrate(dataset, "paper", seed=3, resamples=3)
    estimates = {e.name: e for e in result.estimates}
    n = len(speeds)
    # The sample's own mean and std are the target up to the model's start-up and the
    # median: their sampling errors, sigma/sqrt(n) and sigma/sqrt(2(n-1)), times 3.
    assert estimates["ped_speed_mean"].value == pytest.approx(
        SPEED_MEAN, abs=3 * SPEED_STD / math.sqrt(n)
    )
    assert estimates["ped_speed_std"].value == pytest.approx(
        SPEED_STD, abs=3 * SPEED_STD / math.sqrt(2 * (n - 1))
    )
    assert estimates["ped_speed_mean"].stderr == pytest.approx(SPEED_STD / math.sqrt(n), rel=0.3)
    # The tracks are the model's own, without noise: what separates the replay from the
    # generator is the free speed, estimated from each track (0.2 % off), and the
    # destination, the track's end (within 5 cm of the generator's); the fit stops at a
    # 1 % simplex (REPULSION_XATOL). Measured: 0.2 % and 0.8 % off; allowed: 3 %.
    assert estimates["repulsion_strength"].value == pytest.approx(STRENGTH, rel=0.03)
    assert estimates["repulsion_decay"].value == pytest.approx(DECAY, rel=0.03)
    assert "24 pedestrians in 6 clips" in estimates["repulsion_strength"].data
    # CITR has no gaps: the base's values are kept and the estimate says why
    assert estimates["gap_mean"].value is None
    assert "DUT" in estimates["gap_mean"].note
    assert set(result.parameters) == {*FITS["walking_speed"], *FITS["repulsion"]}


def test_the_replay_of_a_generated_track_reproduces_it(tmp_path):
    speeds = _cart_clips(tmp_path, np.random.default_rng(5), clips=2, per_clip=3)
    params = make_params("paper", dt=1.0 / FPS)
    found = encounters(read_dataset("citr", tmp_path, fps=FPS), params)
    assert len(found) == 6
    for encounter in found:
        # with the generator's own speed the replay is the track (its destination, the
        # track's end, lies within 5 cm of the generator's)
        exact = dataclasses.replace(
            encounter, free_speed=speeds[encounter.clip, encounter.pedestrian]
        )
        error = np.hypot(*(replay(exact, params, STRENGTH, DECAY) - encounter.positions).T)
        assert error.max() < 0.05
        # the cart mattered: without the repulsion the pedestrian walks elsewhere
        free = np.hypot(*(replay(exact, params, 0.0, DECAY) - encounter.positions).T)
        assert free.max() > max(0.1, 3 * error.max())


def test_the_gap_threshold_is_recovered_from_simulated_crossings(tmp_path):
    # The paper's start, 2 m from the road edge: the pedestrian walks up and decides in
    # its waiting area, and so does the measurement (crossings.DECISION_DISTANCE). When
    # the rejected gaps were taken as the pedestrian entered the kerb zone, these
    # episodes gave mu 3.87 +- 0.13 s and sigma 1.44 +- 0.16 s (2.8 and 2.7 errors off).
    episodes = 400
    tracks = simulated_tracks.simulate(
        episodes=episodes, seed=1, fps=FPS, gap_mean=GAP_MEAN, gap_std=GAP_STD
    )
    simulated_tracks.write(tmp_path, tracks)
    dataset = read_dataset("dut", tmp_path, fps=FPS)
    result = calibrate(dataset, "paper", fits=["gap_threshold"])
    mean, std = result.estimates
    # Within 2 of the fit's own standard errors, and those errors no more than 5 times
    # an uncensored sample's (sigma/sqrt(n), sigma/sqrt(2n)): each pedestrian gives one
    # bound only (it crossed at once or waited for the vehicle to pass), which costs
    # information, but the fit must still be informative.
    assert mean.value == pytest.approx(GAP_MEAN, abs=2 * mean.stderr)
    assert std.value == pytest.approx(GAP_STD, abs=2 * std.stderr)
    assert mean.stderr < 5 * GAP_STD / math.sqrt(episodes)
    assert std.stderr < 5 * GAP_STD / math.sqrt(2 * episodes)
    assert set(result.parameters) == {"gap_mean", "gap_std"}


def _offered_gaps(rng, mu, sigma, n):
    """Each of ``n`` pedestrians (tau ~ N(mu, sigma)) is offered gaps U(mu - 3 sigma,
    mu + 3 sigma) until one exceeds tau, or gives up after three (right-censored)."""
    decisions = []
    for i, tau in enumerate(rng.normal(mu, sigma, size=n)):
        for gap in rng.uniform(mu - 3 * sigma, mu + 3 * sigma, size=3):
            decisions.append((i, float(gap), bool(gap > tau)))
            if gap > tau:
                break
    return decisions


@pytest.mark.parametrize(("mu", "sigma", "seed"), [(3.0, 1.2, 1), (-1.0, 3.0, 2)])
def test_the_censored_likelihood_recovers_normal_thresholds(mu, sigma, seed):
    n = 400
    lower, upper = censoring_bounds(_offered_gaps(np.random.default_rng(seed), mu, sigma, n))
    assert len(lower) == n
    est_mu, est_sigma, se_mu, se_sigma = fit_gap_threshold(lower, upper)
    # within 3 standard errors; the errors within 3 times an uncensored sample's
    assert est_mu == pytest.approx(mu, abs=3 * se_mu)
    assert est_sigma == pytest.approx(sigma, abs=3 * se_sigma)
    assert se_mu < 3 * sigma / math.sqrt(n)
    assert se_sigma < 3 * sigma / math.sqrt(2 * n)
    # the censored fit is not the naive one: the intervals' midpoints mislead
    middles = [(lo + hi) / 2 for lo, hi in zip(lower, upper, strict=True) if math.isfinite(lo + hi)]
    assert abs(np.mean(middles) - mu) > abs(est_mu - mu)


def test_the_censored_likelihoods_standard_errors_are_honest():
    """Over 40 seeded samples of 200, the estimates lie within 2 standard errors of the
    truth in about 95 % of them (200 samples of 400 gave z-scores of mean 0.05 and std
    1.05 for mu, -0.18 and 1.01 for sigma); at least 80 % must."""
    z_mu, z_sigma = [], []
    for seed in range(40):
        decisions = _offered_gaps(np.random.default_rng(100 + seed), 3.0, 1.2, 200)
        est_mu, est_sigma, se_mu, se_sigma = fit_gap_threshold(*censoring_bounds(decisions))
        z_mu.append((est_mu - 3.0) / se_mu)
        z_sigma.append((est_sigma - 1.2) / se_sigma)
    assert np.mean(np.abs(z_mu) < 2) >= 0.8
    assert np.mean(np.abs(z_sigma) < 2) >= 0.8


def test_censoring_bounds_take_the_largest_rejection_and_the_accepted_gap():
    decisions = [
        ("a", 1.0, False),
        ("a", 2.5, False),
        ("a", 4.0, True),
        ("b", 3.0, True),
        ("c", 2.0, False),
        ("d", 5.0, False),  # rejected more than it accepted: no threshold explains it
        ("d", 4.0, True),
    ]
    lower, upper = censoring_bounds(decisions)
    assert list(zip(lower, upper, strict=True)) == [(2.5, 4.0), (-math.inf, 3.0), (2.0, math.inf)]


def test_the_censored_likelihood_needs_both_kinds_of_bound():
    with pytest.raises(CannotEstimate, match="both rejected and accepted gaps"):
        fit_gap_threshold([1.0, 2.0], [math.inf, math.inf])
    with pytest.raises(CannotEstimate, match="below their accepted gap"):
        fit_gap_threshold([3.0], [2.0])


def test_the_preset_file_written_is_read_back_with_its_comments(tmp_path):
    rng = np.random.default_rng(2)
    _free_walkers(tmp_path / "clone", rng)
    dataset = read_dataset("citr", tmp_path / "clone", fps=FPS)
    base = tmp_path / "base.toml"
    base.write_text('base = "reference"\n[parameters]\nd_safe = 2.5\nped_speed_mean = 1.9\n')
    result = calibrate(dataset, base, seed=0)
    out = tmp_path / "mine.toml"
    result.write(out, header=["made by the test"])
    name, _ = read_preset_file(out)
    assert name == "reference"
    params = make_params(out)
    speed = next(e for e in result.estimates if e.name == "ped_speed_mean")
    assert params.ped_speed_mean == pytest.approx(speed.value, rel=1e-3)  # 4 digits kept
    assert params.d_safe == 2.5  # the base file's
    assert params.repulsion_strength == make_params("reference").repulsion_strength
    text = out.read_text()
    assert text.startswith("# made by the test\n")
    assert "# repulsion_strength: not estimated (the base's 200.0 is kept)" in text
    assert "# gap_mean: not estimated (the base's 4.0 is kept)" in text
    assert f"+- {speed.stderr:.3g} (40 tracks >= 2 s of p2p_bi, p2p_uni)" in text


def test_a_fit_asked_for_that_the_data_cannot_make_is_an_error(tmp_path):
    _free_walkers(tmp_path, np.random.default_rng(0), n=6)
    dataset = read_dataset("citr", tmp_path, fps=FPS)
    with pytest.raises(
        ValueError, match=r"--fit repulsion \(repulsion_strength, repulsion_decay\): 0 pedestrian"
    ):
        calibrate(dataset, fits=["repulsion"])
    with pytest.raises(ValueError, match=r"--fit gap_threshold .*DUT's crosswalk"):
        calibrate(dataset, fits=["gap_threshold"])
    with pytest.raises(ValueError, match=r"fit.*'speed'"):
        calibrate(dataset, fits=["speed"])
    with pytest.raises(
        ValueError, match=r"base = 'table1': expected one of \['paper', 'reference'\]"
    ):
        calibrate(dataset, base="table1")
    for resamples in (-1, 1, 2.5):
        with pytest.raises(ValueError, match=rf"resamples = {resamples}: expected 0 .* or an"):
            calibrate(dataset, resamples=resamples)
    with pytest.raises(ValueError, match=r"fits = \[\]: expected None \(every fit\) or some"):
        calibrate(dataset, fits=[])


def test_data_from_which_nothing_can_be_estimated_is_an_error(tmp_path):
    cart = Track(1, np.arange(30), np.zeros((30, 4)))
    walker = Track(1, np.arange(10), np.zeros((10, 4)))  # 1 s: too short
    write_clip(tmp_path, "vci_front/front_01", [walker], [cart])
    dataset = read_dataset("citr", tmp_path, fps=FPS)
    with pytest.raises(
        ValueError, match="no parameter can be estimated: ped_speed_mean: 0 pedestrian tracks"
    ):
        calibrate(dataset)
