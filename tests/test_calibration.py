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

from vpi_marl import calibration, simulated_tracks
from vpi_marl.calibration import (
    FITS,
    CannotEstimate,
    calibrate,
    cart_distance,
    censoring_bounds,
    encounters,
    fit_gap_threshold,
    fit_walking_speed,
    replay,
    walk,
)
from vpi_marl.params import make_params, read_preset_file
from vpi_marl.vci import Dataset, Track, read_dataset, write_clip

#: The fixtures' frame rate [1/s]: the simulator's own step, to keep the suite fast.
FPS = 10.0
#: The known parameters, all unlike the presets' (paper: 1.4, 0.2; 200 N, 2.6 1/m;
#: 2.5 s, 4.0 s).
SPEED_MEAN, SPEED_STD = 1.2, 0.15
STRENGTH, DECAY = 600.0, 1.5
GAP_MEAN, GAP_STD = 3.5, 1.0


def _free_walkers(root, rng, n=40):
    """``n`` pedestrians walking freely to a goal 20 m away, v0 ~ N(SPEED_MEAN, SPEED_STD).

    The tracks last 45 s, so that each ends at its goal (as a recorded track ends
    where the pedestrian was going, which the free speed is read against).
    """
    params = make_params("paper", dt=1.0 / FPS)
    frames = np.arange(450)
    no_vehicle = np.full((len(frames), 4), np.nan)
    speeds = rng.normal(SPEED_MEAN, SPEED_STD, size=n)
    tracks = []
    for i, v0 in enumerate(speeds):
        y = float(i)  # one lane each
        states = walk(params, (0.0, y, v0, 0.0), (20.0, y), v0, no_vehicle, 0.0, 1.0)
        tracks.append(Track(i + 1, frames, states))
    write_clip(root, "p2p_uni/free_walking_01", tracks[: n // 2])
    write_clip(root, "p2p_bi/free_walking_02", tracks[n // 2 :])
    return speeds


def _cart_clips(root, rng, clips=6, per_clip=4, fps=FPS, angle=0.0):
    """Clips of a cart driving along +x past pedestrians crossing its path (+y).

    Each pedestrian walks from y = -7 m toward y = +7 m, starting so that it reaches
    the cart's path a little before or after the cart (one that would come within
    0.3 m of the contour is drawn again), and its track ends within 5 cm of its
    destination; the repulsion is STRENGTH, DECAY. The scene is then rotated by
    ``angle`` [rad] (positions, velocities and the cart's psi) and written at ``fps``.
    Returns each pedestrian's v0 by (clip, id).
    """
    params = make_params("paper", dt=1.0 / fps)
    frames = np.arange(round(30 * fps))
    t = frames / fps
    zeros = np.zeros_like(t)
    c, s = math.cos(angle), math.sin(angle)

    def rotated(states):
        x, y, vx, vy = states.T
        return np.column_stack([c * x - s * y, s * x + c * y, c * vx - s * vy, s * vx + c * vy])

    speeds = {}
    for k in range(clips):
        cart_speed = rng.uniform(1.5, 3.5)
        x_cart = -12.0 + cart_speed * t
        rows = np.column_stack([x_cart, zeros, zeros + 1.0, zeros])  # x, y, cos psi, sin psi
        cart_xy = rotated(np.column_stack([x_cart, zeros, zeros, zeros]))[:, :2]
        cart = Track(1, frames, np.column_stack([cart_xy, zeros + angle, zeros + cart_speed]))
        pedestrians = []
        name = f"lateral_{k + 1:02d}"
        while len(pedestrians) < per_clip:
            v0 = rng.normal(1.3, 0.1)
            x0 = rng.uniform(-3.0, 6.0)
            passes = (x0 + 12.0) / cart_speed  # the cart's centre on the pedestrian's line
            start = max(0.0, passes - 7.0 / v0 + rng.uniform(-1.5, 1.5))
            k0 = round(start * fps)
            states = walk(params, (x0, -7.0, 0.0, v0), (x0, 7.0), v0, rows[k0:], STRENGTH, DECAY)
            closest = min(
                cart_distance(px, py, row)
                for (px, py), row in zip(states[:, :2], rows[k0:], strict=True)
            )
            if closest < 0.3:  # no collisions: CITR has none
                continue
            end = int(np.flatnonzero(np.hypot(states[:, 0] - x0, states[:, 1] - 7.0) < 0.05)[0])
            pedestrians.append(
                Track(len(pedestrians) + 1, frames[k0 : k0 + end + 1], rotated(states[: end + 1]))
            )
            speeds[(name, len(pedestrians))] = v0
        write_clip(root, f"vci_lat_uni/{name}", pedestrians, [cart])
    return speeds


def test_walking_speed_and_repulsion_are_recovered_from_cart_clips(tmp_path):
    rng = np.random.default_rng(11)
    speeds = _free_walkers(tmp_path, rng)
    _cart_clips(tmp_path, rng)
    dataset = read_dataset("citr", tmp_path, fps=FPS)
    result = calibrate(dataset, "paper", seed=3, resamples=3)
    estimates = {e.name: e for e in result.estimates}
    n = len(speeds)
    # v0 read from each track through eq. 4's factor: the median and IQR / 1.349 of the
    # drawn v0 themselves (measured: 0.03 % and 0.05 % off; allowed 0.5 %), and so the
    # population's within 3 sampling errors (1.25 and 1.17 sigma / sqrt(n))
    q75, q25 = np.percentile(speeds, [75, 25])
    assert estimates["ped_speed_mean"].value == pytest.approx(np.median(speeds), rel=0.005)
    assert estimates["ped_speed_std"].value == pytest.approx((q75 - q25) / 1.349, rel=0.005)
    assert estimates["ped_speed_mean"].value == pytest.approx(
        SPEED_MEAN, abs=3 * 1.25 * SPEED_STD / math.sqrt(n)
    )
    assert estimates["ped_speed_std"].value == pytest.approx(
        SPEED_STD, abs=3 * 1.17 * SPEED_STD / math.sqrt(n)
    )
    assert estimates["ped_speed_mean"].stderr == pytest.approx(
        1.25 * SPEED_STD / math.sqrt(n), rel=0.35
    )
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


def test_the_walking_speed_is_recovered_from_simulated_crossings():
    # DUT-like data: the simulator's crossings with v0 ~ N(1.2, 0.15). Its pedestrians
    # slow down and wait at the kerb, so the tracks' median speeds average about 1.08
    # m/s with std 0.29 (the mean and std of them miss v0 by 0.12 and 0.14 m/s); the fit
    # simulates and matches them. Its standard errors are about 0.02 m/s (800 tracks);
    # allowed: 0.04 m/s for mu, 0.05 for sigma (measured on 4 seeds: within 0.01 and
    # 0.047, sigma a little high).
    data = simulated_tracks.simulate(
        "paper", episodes=800, seed=21, fps=FPS, ped_speed_mean=SPEED_MEAN, ped_speed_std=SPEED_STD
    ).dataset
    mean, std = fit_walking_speed(data, make_params("paper"), np.random.default_rng(4), 400)
    assert mean.value == pytest.approx(SPEED_MEAN, abs=0.04)
    assert std.value == pytest.approx(SPEED_STD, abs=0.05)
    assert 0.005 < mean.stderr < 0.04 and 0.005 < std.stderr < 0.04
    assert "800 tracks" in mean.data and "updates" in mean.note


def test_the_repulsion_is_recovered_at_30_fps_in_a_rotated_scene(tmp_path):
    # the replay must step at the clip's frame interval (not the preset's dt = 0.1 s)
    # and turn the cart's contour by its psi; the same 3 % as at 10 fps, heading 0
    fps = 30.0
    _cart_clips(tmp_path, np.random.default_rng(11), clips=3, per_clip=4, fps=fps, angle=2.2)
    dataset = read_dataset("citr", tmp_path, fps=fps)
    result = calibrate(dataset, "paper", fits=["repulsion"], resamples=0)
    estimates = {e.name: e.value for e in result.estimates}
    assert estimates["repulsion_strength"] == pytest.approx(STRENGTH, rel=0.03)
    assert estimates["repulsion_decay"] == pytest.approx(DECAY, rel=0.03)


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
    """Over 200 seeded samples of 200, the z-scores (estimate - truth) / SE have a
    standard deviation near 1 (measured: 1.05 for mu, 1.01 for sigma over 200 samples
    of 400); SEs 1.25 times too small or too large fail."""
    z_mu, z_sigma = [], []
    for seed in range(200):
        decisions = _offered_gaps(np.random.default_rng(100 + seed), 3.0, 1.2, 200)
        est_mu, est_sigma, se_mu, se_sigma = fit_gap_threshold(*censoring_bounds(decisions))
        z_mu.append((est_mu - 3.0) / se_mu)
        z_sigma.append((est_sigma - 1.2) / se_sigma)
    assert 0.8 <= np.std(z_mu) <= 1.25
    assert 0.8 <= np.std(z_sigma) <= 1.25


@pytest.mark.parametrize(
    ("lower", "upper"),
    [
        ([5.0, 6.0, -math.inf, -math.inf], [math.inf, math.inf, 1.0, 2.0]),  # sigma -> inf
        ([1.0, 2.0, -math.inf, -math.inf], [math.inf, math.inf, 5.0, 6.0]),  # sigma -> 0
        ([1.0, -math.inf], [math.inf, 5.0]),
    ],
)
def test_gaps_that_do_not_bound_the_threshold_are_not_estimated(lower, upper):
    with pytest.raises(CannotEstimate, match="gap_std: the gaps do not bound the threshold"):
        fit_gap_threshold(lower, upper)


def test_the_gap_fits_data_counts_both_bounds_and_the_pedestrians_dropped(monkeypatch):
    decisions = [(("c1", 1), 2.0, False), (("c1", 1), 4.0, True)]  # both bounds
    decisions += [(("c1", 2), 5.0, False), (("c1", 2), 4.5, True)]  # dropped
    rng = np.random.default_rng(0)
    for i, tau in enumerate(rng.normal(3.0, 1.0, size=30)):
        gap = float(rng.uniform(1.0, 5.0))
        decisions.append((("c2", i), gap, gap > tau))
    monkeypatch.setattr(calibration, "dataset_gaps", lambda dataset: (decisions, 2, 1))
    mean, _ = calibration.fit_dataset_gaps(Dataset("dut", 25.0, ()))
    assert mean.data.startswith("31 pedestrians in 2 clips of crosswalk: ")
    assert "1 with both bounds; 1 dropped (a rejected gap not below the accepted one), " in (
        mean.data
    )
    assert mean.data.endswith("1 clips without a road")


def test_each_fit_draws_from_its_own_generator(tmp_path):
    rng = np.random.default_rng(7)
    _free_walkers(tmp_path, rng, n=10)
    _cart_clips(tmp_path, rng, clips=2, per_clip=3)
    dataset = read_dataset("citr", tmp_path, fps=FPS)
    alone = calibrate(dataset, fits=["repulsion"], seed=5, resamples=2).estimates
    both = calibrate(dataset, fits=["walking_speed", "repulsion"], seed=5, resamples=2)
    assert both.estimates[2:] == alone
    other = calibrate(dataset, fits=["repulsion"], seed=6, resamples=2).estimates
    assert other[0].stderr != alone[0].stderr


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
