"""Fitting the pedestrian model's parameters to the VCI datasets (``vpi-marl calibrate``).

Three fits, each with its uncertainty and the data it used (docs/calibration.md):

- the desired walking speed N(mu_v0, sigma_v0) (``ped_speed_mean``, ``ped_speed_std``):
  DUT's crosswalk by simulating the preset's crossings until the median and IQR of
  their tracks' median speeds (:func:`vpi_marl.vci.walking_speeds`) match the data's,
  CITR's pedestrian-only clips by each track's speed over eq. 4's factor
  (:func:`free_speed`), with seeded bootstrap standard errors;
- the vehicle repulsion A_veh, b_veh of eq. 5 (``repulsion_strength``,
  ``repulsion_decay``), from CITR's clips with the golf cart: each pedestrian replayed
  with the project's social force and point-mass motion (:func:`replay`) past the
  recorded cart, the mean displacement error minimised with SciPy's bounded
  Nelder-Mead, standard errors from a bootstrap over tracks;
- the accepted-gap threshold tau_gap ~ N(mu_gap, sigma_gap) (``gap_mean``,
  ``gap_std``), from each pedestrian's rejected and accepted gaps by maximum likelihood
  with censoring (:func:`fit_gap_threshold`), standard errors from the observed
  information.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize
from scipy.special import log_ndtr

from vpi_marl.crossings import gap_decisions, infer_road
from vpi_marl.experiments.report.intervals import generator
from vpi_marl.geometry import distance_to_rectangle
from vpi_marl.layers.pedestrian_motion import PointMassPedestrian
from vpi_marl.layers.social_force import (
    SocialForcePedestrian,
    destination_force,
    vehicle_repulsion,
)
from vpi_marl.params import (
    PRESETS,
    Params,
    is_preset_file,
    make_params,
    read_preset_file,
    write_preset_file,
)
from vpi_marl.scenario import checked_seed
from vpi_marl.settings import unknown_names
from vpi_marl.validation import measure, simulate_crossings
from vpi_marl.vci import MIN_TRACK_DURATION, Clip, Dataset, Track, walking_speeds
from vpi_marl.world import World

#: The fits by name, with the parameters each estimates.
FITS: dict[str, tuple[str, ...]] = {
    "walking_speed": ("ped_speed_mean", "ped_speed_std"),
    "repulsion": ("repulsion_strength", "repulsion_decay"),
    "gap_threshold": ("gap_mean", "gap_std"),
}
#: The scenes whose pedestrians walk freely, by dataset: CITR's clips without a
#: vehicle; DUT's crosswalk (the paper's setting; its pedestrians meet few cars).
FREE_WALKING_SCENES: dict[str, tuple[str, ...]] = {
    "citr": ("p2p_bi", "p2p_uni"),
    "dut": ("crosswalk",),
}
#: The scenes whose accepted and rejected gaps give tau_gap, by dataset: DUT's
#: crosswalk, everyday crossings (CITR's crossings of the cart's path are staged: its
#: participants walk between marked areas while one of them drives the cart).
GAP_SCENES: dict[str, tuple[str, ...]] = {"dut": ("crosswalk",)}
#: CITR's scenes with the golf cart (front, back, lateral in one or both directions).
INTERACTION_SCENES: tuple[str, ...] = ("vci_back", "vci_front", "vci_lat_bi", "vci_lat_uni")
#: The CITR golf cart's contour [m] (an EZ-GO cart, about 2.4 m by 1.2 m), centred on its
#: tracked position (the dataset tracks the cart's centre) and aligned with psi.
CART_LENGTH = 2.4
CART_WIDTH = 1.2
#: The cart's contour in its own frame, ``(x_min, x_max, y_min, y_max)`` [m].
CART_BOX = (-0.5 * CART_LENGTH, 0.5 * CART_LENGTH, -0.5 * CART_WIDTH, 0.5 * CART_WIDTH)
#: A pedestrian walks freely at samples farther than this from the cart's contour [m]
#: (:class:`Encounter`'s free speed).
FREE_DISTANCE = 4.0
#: Samples this close to the track's end [m] do not give the free speed (the
#: pedestrian slows down toward its goal, eq. 4).
END_DISTANCE = 2.0
#: The bounds of the repulsion fit: A_veh [N] and b_veh [1/m].
REPULSION_BOUNDS: tuple[tuple[float, float], tuple[float, float]] = ((1.0, 5000.0), (0.05, 10.0))
#: The repulsion fit stops when its simplex is this small in log A and log b (1 %).
REPULSION_XATOL = 0.01
#: The starting grid of the repulsion fit (its best point starts the minimiser).
REPULSION_GRID: tuple[tuple[float, ...], tuple[float, ...]] = (
    (25.0, 50.0, 100.0, 200.0, 400.0, 800.0, 1600.0, 3200.0),
    (0.25, 0.5, 1.0, 2.0, 4.0, 8.0),
)
#: Bootstrap refits for the repulsion's standard errors (each a few seconds on CITR).
REPULSION_RESAMPLES = 20
#: Bootstrap resamples for the walking-speed standard errors.
SPEED_RESAMPLES = 1000
#: The interquartile range of a normal distribution in standard deviations.
IQR_PER_SIGMA = 1.349
#: Simulated crossings per update of the walking-speed fit (about 7 s at DUT's rate).
SPEED_EPISODES = 1000
#: At most this many updates of the simulated walking-speed fit; it stops when mu and
#: sigma change by less than SPEED_TOLERANCE [m/s].
SPEED_UPDATES = 8
SPEED_TOLERANCE = 0.001
#: The step in mu and sigma [m/s] by which the fit measures how the simulated
#: statistics move (its standard errors).
SPEED_STEP = 0.05


@dataclass(frozen=True)
class Estimate:
    """One parameter's estimate: its value and standard error (None when not estimated).

    ``data`` says what the fit used (counts, scenes); ``note`` how it was estimated or
    why it was not.
    """

    name: str
    value: float | None
    stderr: float | None
    data: str
    note: str


class CannotEstimate(ValueError):
    """A fit that the given data cannot make (the message says what it needs)."""


# -- walking speed -------------------------------------------------------------------


def location_scale(speeds: np.ndarray) -> tuple[float, float]:
    """The median and the interquartile range / 1.349 of ``speeds``: mu and sigma of a normal.

    Robust: a few tracks of pedestrians who stood most of the time (median speeds near
    0, in the data and the simulation alike) do not move them.
    """
    q25, q50, q75 = np.quantile(speeds, (0.25, 0.5, 0.75))
    return float(q50), float((q75 - q25) / IQR_PER_SIGMA)


def free_speeds(dataset: Dataset, params: Params) -> np.ndarray:
    """Each free-walking track's v0: :func:`free_speed` of the tracks of at least 2 s."""
    softening = SocialForcePedestrian(params).softening
    scenes = FREE_WALKING_SCENES.get(dataset.name, ())
    return np.array(
        [
            free_speed(track.states, softening)
            for clip in dataset.clips
            if clip.scene in scenes
            for track in clip.pedestrians
            if (track.frames[-1] - track.frames[0]) / dataset.fps >= MIN_TRACK_DURATION
        ]
    )


def free_speed(states: np.ndarray, softening: float, away: np.ndarray | None = None) -> float:
    """A track's v0 [m/s]: the median of its speeds over eq. 4's factor d / sqrt(d^2 + c).

    d is each sample's distance to the track's end (the goal); samples within
    :data:`END_DISTANCE` of it, or not ``away`` (a mask: from a vehicle) are left out;
    with none left, the median of every sample's speed.
    """
    to_end = np.hypot(*(states[-1, :2] - states[:, :2]).T)
    speed = np.hypot(states[:, 2], states[:, 3])
    free = to_end > END_DISTANCE
    if away is not None:
        free &= away
    if not free.any():
        return float(np.median(speed))
    d = to_end[free]
    return float(np.median(speed[free] * np.sqrt(d**2 + softening) / d))


def fit_walking_speed(
    dataset: Dataset, params: Params, rng: np.random.Generator, episodes: int = SPEED_EPISODES
) -> tuple[Estimate, Estimate]:
    """mu_v0 and sigma_v0 of the free-walking scenes (:data:`FREE_WALKING_SCENES`).

    DUT (its pedestrians cross a road): by simulation. The data's tracks' median speeds
    (:func:`vpi_marl.vci.walking_speeds`) give a target :func:`location_scale`; the
    preset's crossings are simulated on the data's vehicle speeds
    (:func:`vpi_marl.validation.simulate_crossings`, ``episodes`` episodes, one seed
    from ``rng`` for every update), measured by the same code, and mu <- mu + (target
    - simulated median), sigma <- sigma * target / simulated scale, until the change
    is below 0.001 m/s (at most :data:`SPEED_UPDATES` updates). CITR (pedestrians
    walking between marks, no vehicle, which the simulator does not model): each
    track's :func:`free_speed`, its location and scale.

    Standard errors: :data:`SPEED_RESAMPLES` bootstrap resamples of the data's tracks
    (from ``rng``), combined with those of the simulated tracks (the simulation's own
    noise), over the rate at which the simulated median moves with mu and the scale
    with sigma (one more simulation each, :data:`SPEED_STEP` further).

    Raises:
        CannotEstimate: with fewer than 3 tracks of at least 2 s in the free-walking
            scenes, or DUT data without a vehicle through a crossing.
    """
    scenes = FREE_WALKING_SCENES.get(dataset.name, ())
    simulated = dataset.name == "dut"
    if simulated:
        by_scene = walking_speeds(dataset)
        speeds = np.concatenate([by_scene.get(scene, np.zeros(0)) for scene in scenes])
    else:
        speeds = free_speeds(dataset, params)
    if len(speeds) < 3:
        raise CannotEstimate(
            f"{len(speeds)} pedestrian tracks of at least 2 s in the {dataset.name} scenes "
            f"{list(scenes)}; at least 3 are needed"
        )
    target = location_scale(speeds)
    data = f"{len(speeds)} tracks >= 2 s of {', '.join(scenes)}"
    se_data = _bootstrap_se(speeds, rng)
    if not simulated:
        note = (
            "each track's median speed over eq. 4's factor, samples > "
            f"{END_DISTANCE:g} m from its end; median and IQR / 1.349 of the tracks; "
            f"bootstrap SE ({SPEED_RESAMPLES} resamples)"
        )
        return (
            Estimate("ped_speed_mean", target[0], se_data[0], data, note),
            Estimate("ped_speed_std", target[1], se_data[1], data, note),
        )
    vehicles = measure(dataset, scenes).values["vehicle_speed"]
    if not len(vehicles):
        raise CannotEstimate(
            f"no vehicle drives through a crossing of {list(scenes)}; the simulation of "
            "the walking speed needs the data's vehicle speeds"
        )
    seed = int(rng.integers(2**63))

    def simulate_at(mu: float, sigma: float) -> tuple[np.ndarray, tuple[float, float]]:
        """The simulated tracks' median speeds at (mu, sigma), and their location, scale."""
        tried = make_params(params, ped_speed_mean=mu, ped_speed_std=sigma)
        tracks, _ = simulate_crossings(tried, vehicles, dataset.fps, episodes, seed)
        sim = np.concatenate(list(walking_speeds(tracks.dataset).values()))
        return sim, location_scale(sim)

    mu, sigma = target
    sim, (location, scale) = simulate_at(mu, sigma)
    updates = 0
    while updates < SPEED_UPDATES:
        if scale <= 0.0:
            raise CannotEstimate(
                f"the simulated walking speeds at ped_speed_std = {sigma:.3g} have no spread"
            )
        step = (target[0] - location, sigma * (target[1] / scale - 1.0))
        if max(abs(step[0]), abs(step[1])) < SPEED_TOLERANCE:
            break
        mu, sigma = mu + step[0], sigma + step[1]
        sim, (location, scale) = simulate_at(mu, sigma)
        updates += 1
    # how the simulated statistics move with mu and sigma (same seed), from the point
    # (mu, sigma) simulated last: the errors' scale from the statistics' to the
    # parameters'
    slope = []
    for index, shifted in ((0, (mu + SPEED_STEP, sigma)), (1, (mu, sigma + SPEED_STEP))):
        moved = simulate_at(*shifted)[1]
        slope.append((moved[index] - (location, scale)[index]) / SPEED_STEP)
    if min(slope) <= 0.0:
        raise CannotEstimate(
            "the simulated walking speeds do not grow with ped_speed_mean and "
            f"ped_speed_std (slopes {slope[0]:.3g}, {slope[1]:.3g})"
        )
    se_sim = _bootstrap_se(sim, rng)
    se_mu = math.hypot(se_data[0], se_sim[0]) / slope[0]
    se_sigma = math.hypot(se_data[1], se_sim[1]) / slope[1]
    note = (
        f"simulated by {updates} updates of mu and sigma until {episodes} simulated "
        f"crossings on the data's vehicle speeds gave the data's median {target[0]:.3f} "
        f"and IQR / 1.349 {target[1]:.3f} of the tracks' median speeds (last simulated: "
        f"{location:.3f}, {scale:.3f}); SE: bootstrap ({SPEED_RESAMPLES} resamples) of "
        f"the data's tracks ({se_data[0]:.3f}, {se_data[1]:.3f}) and the simulation's "
        f"({se_sim[0]:.3f}, {se_sim[1]:.3f}) over the simulated statistics' rates "
        f"{slope[0]:.2f} and {slope[1]:.2f}"
    )
    return (
        Estimate("ped_speed_mean", mu, se_mu, data, note),
        Estimate("ped_speed_std", sigma, se_sigma, data, note),
    )


def _bootstrap_se(speeds: np.ndarray, rng: np.random.Generator) -> tuple[float, float]:
    """The bootstrap standard errors of :func:`location_scale` of ``speeds``."""
    draws = rng.choice(speeds, size=(SPEED_RESAMPLES, len(speeds)), replace=True)
    stats = np.array([location_scale(row) for row in draws])
    return float(stats[:, 0].std(ddof=1)), float(stats[:, 1].std(ddof=1))


# -- vehicle repulsion ---------------------------------------------------------------


@dataclass(frozen=True)
class Encounter:
    """One recorded pedestrian and the vehicle it met, frame by frame.

    ``vehicle`` rows are ``x, y, cos psi, sin psi`` per pedestrian frame, NaN where the
    vehicle is not recorded; ``free_speed`` [m/s] is the pedestrian's v0: its
    :func:`free_speed` over the samples away from the vehicle (:data:`FREE_DISTANCE`).
    """

    clip: str
    pedestrian: int
    positions: np.ndarray
    velocity: tuple[float, float]
    vehicle: np.ndarray
    free_speed: float
    #: The smallest distance between the pedestrian's centre and the cart's contour [m].
    closest: float


def _to_cart(px: float, py: float, row: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """A point in the cart's frame (x forward along psi, y to its left)."""
    dx, dy = px - row[0], py - row[1]
    return row[2] * dx + row[3] * dy, -row[3] * dx + row[2] * dy


def encounters(
    dataset: Dataset, params: Params, min_duration: float = MIN_TRACK_DURATION
) -> list[Encounter]:
    """The pedestrians of :data:`INTERACTION_SCENES` with their clip's vehicle.

    A clip's first vehicle track is the cart; tracks shorter than ``min_duration`` [s]
    are left out, as for the walking speeds. ``params`` gives the destination force's
    softening, by which each free speed is read (:class:`Encounter`).
    """
    softening = SocialForcePedestrian(params).softening
    out = []
    for clip in dataset.clips:
        if clip.scene not in INTERACTION_SCENES or not clip.vehicles:
            continue
        for track in clip.pedestrians:
            if (track.frames[-1] - track.frames[0]) / dataset.fps >= min_duration:
                out.append(_encounter(clip, track, clip.vehicles[0], softening))
    return out


def _encounter(clip: Clip, track: Track, vehicle: Track, softening: float) -> Encounter:
    rows = np.full((len(track.frames), 4), np.nan)
    index = {int(frame): i for i, frame in enumerate(vehicle.frames)}
    for i, frame in enumerate(track.frames):
        j = index.get(int(frame))
        if j is not None:
            x, y, psi = vehicle.states[j, :3]
            rows[i] = (x, y, math.cos(psi), math.sin(psi))
    distance = np.array(
        [
            math.inf if math.isnan(row[0]) else cart_distance(px, py, row)
            for (px, py), row in zip(track.states[:, :2], rows, strict=True)
        ]
    )
    free = free_speed(track.states, softening, away=distance > FREE_DISTANCE)
    return Encounter(
        clip.name,
        track.id,
        track.states[:, :2].copy(),
        (float(track.states[0, 2]), float(track.states[0, 3])),
        rows,
        free,
        float(distance.min()),
    )


def cart_distance(px: float, py: float, row: Sequence[float] | np.ndarray) -> float:
    """The distance [m] from a point to the cart's contour at ``row``."""
    distance: float = distance_to_rectangle(*_to_cart(px, py, row), *CART_BOX)
    return distance


def walk(
    params: Params,
    start: Sequence[float],
    destination: Sequence[float],
    speed: float,
    vehicle: np.ndarray,
    strength: float,
    decay: float,
) -> np.ndarray:
    """The model pedestrian's states ``x, y, vx, vy`` per frame, shape (len(vehicle), 4).

    From ``start`` (x, y, vx, vy), each step of ``params.dt`` applies the destination
    force toward ``destination`` at the desired speed ``speed`` (eq. 4) plus the vehicle
    repulsion (eq. 5, A = ``strength``, b = ``decay``) from the cart's contour in
    ``vehicle``'s row of the step (``x, y, cos psi, sin psi``; NaN: no vehicle), through
    the point-mass motion (eq. 2). The layers' own functions do the work, without their
    phases: the pedestrian is in open space for the whole track.
    """
    model = SocialForcePedestrian(params)
    motion = PointMassPedestrian(params)
    world = World(params)
    world.ped_x, world.ped_y, world.ped_vx, world.ped_vy = (float(v) for v in start)
    dest_x, dest_y = float(destination[0]), float(destination[1])
    rows = vehicle.tolist()
    out = np.empty((len(rows), 4))
    out[0] = start
    for k in range(1, len(rows)):
        px, py = world.ped_x, world.ped_y
        fx, fy = destination_force(
            px, py, world.ped_vx, world.ped_vy, dest_x, dest_y, speed, model.softening, params.k_des
        )
        row = rows[k - 1]
        if strength > 0.0 and not math.isnan(row[0]):
            lx, ly = _to_cart(px, py, row)
            rx, ry = vehicle_repulsion(lx, ly, CART_BOX, strength, decay, model.buffer)
            fx += row[2] * rx - row[3] * ry
            fy += row[3] * rx + row[2] * ry
        motion.advance(world, fx, fy)
        out[k] = world.ped_x, world.ped_y, world.ped_vx, world.ped_vy
    return out


def replay(encounter: Encounter, params: Params, strength: float, decay: float) -> np.ndarray:
    """The model's positions for a recorded pedestrian, shape (n, 2): :func:`walk`.

    It starts from the recorded first position and velocity and walks to the track's
    last position at its free speed past the recorded vehicle, ``params.dt`` being the
    clip's frame interval.
    """
    positions = encounter.positions
    start = (*positions[0], *encounter.velocity)
    states = walk(
        params, start, positions[-1], encounter.free_speed, encounter.vehicle, strength, decay
    )
    return states[:, :2]


def displacement_error(
    encounter: Encounter, params: Params, strength: float, decay: float
) -> float:
    """The mean displacement [m] between :func:`replay` and the recorded positions."""
    simulated = replay(encounter, params, strength, decay)
    return float(np.hypot(*(simulated - encounter.positions).T).mean())


def fit_repulsion(
    dataset: Dataset,
    params: Params,
    rng: np.random.Generator,
    resamples: int = REPULSION_RESAMPLES,
) -> tuple[Estimate, Estimate]:
    """A_veh and b_veh minimising the mean displacement error over the encounters.

    The cost is the mean over the tracks of their mean displacement errors (ADE,
    :func:`displacement_error` with ``params`` at the clip's frame interval). It is
    flat and, at small scales, rough (a pedestrian passing a little earlier or later
    behind the cart), so finite-difference gradients mislead: from the best point of
    :data:`REPULSION_GRID`, SciPy's bounded Nelder-Mead (:data:`REPULSION_BOUNDS`)
    minimises it over log A and log b. Standard errors: the spread of ``resamples``
    refits on tracks resampled from ``rng``, each started from its resample's own best
    grid point (every track's error on the grid is computed once).

    Raises:
        CannotEstimate: with fewer than 3 encounters (CITR's :data:`INTERACTION_SCENES`).
    """
    if dataset.name != "citr":
        raise CannotEstimate(
            f"the repulsion is fitted to CITR's clips with the cart {list(INTERACTION_SCENES)}; "
            f"the {dataset.name} dataset has none (--dataset citr)"
        )
    found = encounters(dataset, params)
    if len(found) < 3:
        raise CannotEstimate(
            f"{len(found)} pedestrian tracks of at least 2 s with a vehicle in the scenes "
            f"{list(INTERACTION_SCENES)}; at least 3 are needed"
        )
    replayed = make_params(params, dt=1.0 / dataset.fps)
    low, high = (np.array(bound) for bound in zip(*REPULSION_BOUNDS, strict=True))

    def mean_error(theta: Sequence[float] | np.ndarray, weights: np.ndarray) -> float:
        used = np.flatnonzero(weights)
        errors = [displacement_error(found[i], replayed, theta[0], theta[1]) for i in used]
        return float(np.dot(weights[used], errors) / weights.sum())

    def refit(weights: np.ndarray, start: Sequence[float] | np.ndarray) -> np.ndarray:
        # in logarithms: A and b are positive and matter in ratios
        result = minimize(
            lambda log_theta: mean_error(np.exp(log_theta), weights),
            np.log(start),
            method="Nelder-Mead",
            bounds=list(zip(np.log(low), np.log(high), strict=True)),
            options={
                "xatol": REPULSION_XATOL,
                "fatol": 1e-5,
                "initial_simplex": np.log(start) + np.array([[0.0, 0.0], [0.3, 0.0], [0.0, 0.3]]),
            },
        )
        return np.asarray(np.exp(result.x))

    every = np.ones(len(found))
    grid = [(a, b) for a in REPULSION_GRID[0] for b in REPULSION_GRID[1]]
    # every track's error at every grid point, once: each resample's own best start
    on_grid = np.array([[displacement_error(e, replayed, a, b) for e in found] for a, b in grid])

    def fit(weights: np.ndarray) -> np.ndarray:
        return refit(weights, grid[int(np.argmin(on_grid @ weights))])

    best = fit(every)
    draws = np.array(
        [fit(rng.multinomial(len(found), every / len(found))) for _ in range(resamples)]
    ).reshape(-1, 2)
    stderr: list[float | None] = (
        [float(v) for v in draws.std(axis=0, ddof=1)] if resamples > 1 else [None, None]
    )
    base = (params.repulsion_strength, params.repulsion_decay)
    clips = len({e.clip for e in found})
    data = f"{len(found)} pedestrians in {clips} clips of {', '.join(INTERACTION_SCENES)}"
    errors = (mean_error(best, every), mean_error(base, every), mean_error((0.0, 1.0), every))
    note = _repulsion_note(found, params, best, draws, errors)
    return (
        Estimate("repulsion_strength", float(best[0]), stderr[0], data, note),
        Estimate("repulsion_decay", float(best[1]), stderr[1], data, note),
    )


def _repulsion_note(
    found: Sequence[Encounter],
    params: Params,
    best: np.ndarray,
    draws: np.ndarray,
    errors: tuple[float, float, float],
) -> str:
    """The repulsion fit's note: its errors, bootstrap and eq. 5's force where it acts.

    ``errors`` are the mean displacements at the fit, the base and with no repulsion;
    the force at the median closest approach is what the data pins down best.
    """
    resamples = len(draws)
    correlation = float(np.corrcoef(draws.T)[0, 1]) if resamples > 2 else math.nan
    buffer = SocialForcePedestrian(params).buffer
    closest = float(np.median([e.closest for e in found])) - buffer
    forces = draws[:, 0] * np.exp(-draws[:, 1] * closest)
    force_se = f" +- {forces.std(ddof=1):.0f}" if resamples > 1 else ""
    return (
        f"mean displacement {errors[0]:.3f} m (base {errors[1]:.3f} m, no repulsion "
        f"{errors[2]:.3f} m); SE of {resamples} bootstrap refits over tracks, each from "
        f"its resample's best grid point, correlation {correlation:.2f}; eq. 5's force at "
        f"the median closest approach (d = {closest:.2f} m beyond R_p + l_e): "
        f"{best[0] * math.exp(-best[1] * closest):.0f}{force_se} N"
    )


# -- gap threshold -------------------------------------------------------------------


def fit_gap_threshold(
    lower: Sequence[float], upper: Sequence[float]
) -> tuple[float, float, float, float]:
    """mu_gap, sigma_gap and their standard errors from censored thresholds.

    Pedestrian i's threshold tau_i ~ N(mu, sigma) lies in (``lower[i]``, ``upper[i]``):
    above the largest gap they rejected (-inf: none) and below the gap they accepted
    (+inf: none). The log-likelihood sum log(Phi((u - mu)/sigma) - Phi((l - mu)/sigma))
    is maximised over (mu, log sigma); the standard errors come from the inverse of its
    numerical Hessian.

    Raises:
        CannotEstimate: without at least one finite lower and one finite upper bound,
            with a lower bound not below its upper one, or when the likelihood has no
            maximum (the search fails or its Hessian is not positive definite: the
            bounds do not pin sigma, e.g. every rejected gap below every accepted one).
    """
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    if lo.shape != hi.shape or not np.all(lo < hi):
        raise CannotEstimate(
            "every pedestrian's largest rejected gap must be below their accepted gap"
        )
    if not (np.isfinite(lo).any() and np.isfinite(hi).any()):
        raise CannotEstimate(
            "both rejected and accepted gaps are needed "
            f"({int(np.isfinite(lo).sum())} pedestrians rejected a gap, "
            f"{int(np.isfinite(hi).sum())} accepted one)"
        )

    def negative_log_likelihood(theta: np.ndarray) -> float:
        mu, sigma = theta[0], math.exp(theta[1])
        a, b = (lo - mu) / sigma, (hi - mu) / sigma
        # log(Phi(b) - Phi(a)), stable in either tail
        upper_tail = a > 0
        mass = np.where(
            upper_tail,
            log_ndtr(-a) + np.log1p(-np.exp(np.minimum(log_ndtr(-b) - log_ndtr(-a), 0.0))),
            log_ndtr(b) + np.log1p(-np.exp(np.minimum(log_ndtr(a) - log_ndtr(b), 0.0))),
        )
        return float(-np.sum(mass))

    finite = np.concatenate([lo[np.isfinite(lo)], hi[np.isfinite(hi)]])
    spread = float(finite.std()) if len(finite) > 1 and finite.std() > 0 else 1.0
    start = np.array([float(finite.mean()), math.log(spread)])
    result = minimize(
        negative_log_likelihood,
        start,
        method="Nelder-Mead",
        options={"xatol": 1e-6, "fatol": 1e-9, "maxiter": 4000},
    )
    mu, log_sigma = result.x
    sigma = math.exp(log_sigma)
    hessian = _hessian(negative_log_likelihood, result.x)
    if not (
        result.success and np.all(np.isfinite(hessian)) and np.all(np.linalg.eigvalsh(hessian) > 0)
    ):
        raise CannotEstimate(
            f"gap_std: the gaps do not bound the threshold: the likelihood has no maximum "
            f"(the search stopped at mu = {mu:.3g} s, sigma = {sigma:.3g} s"
            + ("" if result.success else f": {result.message}")
            + "); every rejected gap below every accepted one lets sigma shrink to 0, "
            "the other way round grow without bound"
        )
    covariance = np.linalg.inv(hessian)
    se_mu = float(math.sqrt(covariance[0, 0]))
    se_sigma = float(sigma * math.sqrt(covariance[1, 1]))  # delta method
    return float(mu), sigma, se_mu, se_sigma


def _hessian(f: Callable[[np.ndarray], float], x: np.ndarray, step: float = 1e-4) -> np.ndarray:
    """The central-difference Hessian of ``f`` at ``x``."""
    n = len(x)
    out = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            ei, ej = np.eye(n)[i] * step, np.eye(n)[j] * step
            out[i, j] = (f(x + ei + ej) - f(x + ei - ej) - f(x - ei + ej) + f(x - ei - ej)) / (
                4 * step * step
            )
    return out


def censoring_bounds(
    decisions: Sequence[tuple[object, float, bool]],
) -> tuple[list[float], list[float]]:
    """Each pedestrian's (largest rejected gap, smallest accepted gap) [s], -inf/+inf if none.

    ``decisions`` are ``(pedestrian, gap, accepted)``; a pedestrian whose largest
    rejected gap is not below their accepted one is left out (no threshold explains
    them).
    """
    by_pedestrian: dict[object, tuple[float, float]] = {}
    for pedestrian, gap, accepted in decisions:
        lo, hi = by_pedestrian.get(pedestrian, (-math.inf, math.inf))
        by_pedestrian[pedestrian] = (lo, min(hi, gap)) if accepted else (max(lo, gap), hi)
    kept = [(lo, hi) for lo, hi in by_pedestrian.values() if lo < hi]
    return [lo for lo, _ in kept], [hi for _, hi in kept]


def dataset_gaps(dataset: Dataset) -> tuple[list[tuple[object, float, bool]], int, int]:
    """The gap decisions of :data:`GAP_SCENES` (:func:`vpi_marl.crossings.gap_decisions`).

    Each clip's road is inferred from its vehicles (:func:`vpi_marl.crossings.infer_road`);
    a clip whose road cannot be inferred is skipped. Returns the decisions as
    ``((clip, pedestrian), gap, accepted)``, the clips used and the clips skipped.
    """
    decisions: list[tuple[object, float, bool]] = []
    used = skipped = 0
    for clip in dataset.clips:
        if clip.scene not in GAP_SCENES.get(dataset.name, ()) or not clip.vehicles:
            continue
        try:
            road = infer_road(clip)
        except ValueError:
            skipped += 1
            continue
        used += 1
        decisions += [
            ((clip.name, d.pedestrian), d.gap, d.accepted)
            for d in gap_decisions(clip, road, dataset.fps)
        ]
    return decisions, used, skipped


def fit_dataset_gaps(dataset: Dataset) -> tuple[Estimate, Estimate]:
    """mu_gap and sigma_gap from the dataset's gaps (:func:`fit_gap_threshold`).

    Raises:
        CannotEstimate: for a dataset without :data:`GAP_SCENES` or gaps that do not
            bound the threshold from both sides.
    """
    scenes = GAP_SCENES.get(dataset.name, ())
    if not scenes:
        raise CannotEstimate(
            f"the {dataset.name} dataset has no everyday crosswalk; accepted and "
            "rejected gaps come from DUT's crosswalk clips (--dataset dut)"
        )
    decisions, used, skipped = dataset_gaps(dataset)
    lower, upper = censoring_bounds(decisions)
    dropped = len({pedestrian for pedestrian, _, _ in decisions}) - len(lower)
    mu, sigma, se_mu, se_sigma = fit_gap_threshold(lower, upper)
    rejected = sum(1 for lo in lower if math.isfinite(lo))
    accepted = sum(1 for hi in upper if math.isfinite(hi))
    both = sum(1 for lo, hi in zip(lower, upper, strict=True) if math.isfinite(lo + hi))
    data = (
        f"{len(lower)} pedestrians in {used} clips of {', '.join(scenes)}: {rejected} "
        f"rejected a gap, {accepted} accepted one, {both} with both bounds; {dropped} "
        f"dropped (a rejected gap not below the accepted one), {skipped} clips without "
        "a road"
    )
    note = (
        "maximum likelihood with censoring (interval for pedestrians with both bounds, "
        "one-sided for the others); SE from the observed information"
    )
    return Estimate("gap_mean", mu, se_mu, data, note), Estimate(
        "gap_std", sigma, se_sigma, data, note
    )


# -- the whole calibration -----------------------------------------------------------


@dataclass(frozen=True)
class Calibration:
    """A calibration's result: the built-in base, the preset's parameters and every estimate.

    ``parameters`` are the base file's (for a preset file as the base) updated with the
    estimated values; ``estimates`` hold one entry per parameter of the fits run, with
    ``value`` None where the data could not estimate it (its ``note`` says why).
    """

    dataset: str
    base: str
    parameters: dict[str, Any]
    estimates: tuple[Estimate, ...]
    base_values: dict[str, float]

    def write(self, path: str | Path, header: Sequence[str] = ()) -> None:
        """Write the preset file (:func:`vpi_marl.params.write_preset_file`), with comments.

        Each estimated parameter's line says its standard error and data; each one not
        estimated is a comment saying why and that the base's value is kept.
        """
        comments = {}
        for estimate in self.estimates:
            if estimate.value is None:
                comments[estimate.name] = (
                    f"not estimated (the base's {self.base_values[estimate.name]!r} is kept): "
                    f"{estimate.note}"
                )
            else:
                comments[estimate.name] = f"+- {_format(estimate.stderr)} ({estimate.data})"
        write_preset_file(path, self.base, self.parameters, comments, header)


def _rounded(value: float) -> float:
    """``value`` to 4 significant digits (the estimates' errors are larger)."""
    return float(f"{value:.4g}")


def _format(value: float | None) -> str:
    return "unknown" if value is None else f"{value:.3g}"


def resolve_base(base: str | Path) -> tuple[str, dict[str, Any]]:
    """A base preset (a built-in name or a preset file) as ``(built-in name, overrides)``.

    Raises:
        ValueError: for an unknown name or a bad preset file.
    """
    if isinstance(base, str) and base in PRESETS:
        return base, {}
    if is_preset_file(base):
        return read_preset_file(base)
    raise ValueError(
        f"base = {str(base)!r}: expected one of {sorted(PRESETS)} or a preset file (.toml)"
    )


def calibrate(
    dataset: Dataset,
    base: str | Path | tuple[str, dict[str, Any]] = "paper",
    fits: Sequence[str] | None = None,
    seed: int = 0,
    resamples: int = REPULSION_RESAMPLES,
) -> Calibration:
    """Run ``fits`` (names of :data:`FITS`; None: every one) on ``dataset`` from ``base``.

    ``base`` is a built-in preset's name, a preset file, or :func:`resolve_base`'s
    result for one (a caller that checked it, without reading the file again).

    Each fit draws everything random (its bootstraps, the walking speed's simulation
    seed) from its own generator, seeded with ``seed`` and the fit's name
    (:func:`vpi_marl.experiments.report.intervals.generator`): a fit's result does not
    depend on which other fits run.
    A fit that the data cannot make keeps the base's values (its estimates say why)
    when ``fits`` is None, and is an error when it was asked for by name.

    Raises:
        ValueError: for an unknown fit, a seed that is not an integer >= 0, a bad base,
            a fit asked for by name that the data cannot make, or data from which no
            parameter can be estimated.
    """
    unknown = sorted(set(fits or ()) - set(FITS))
    if unknown:
        raise ValueError(unknown_names("fit", unknown, tuple(FITS)))
    if fits is not None and not fits:
        raise ValueError(
            f"fits = {list(fits)!r}: expected None (every fit) or some of {list(FITS)}"
        )
    if (
        isinstance(resamples, bool)
        or not isinstance(resamples, int)
        or not (resamples == 0 or resamples >= 2)
    ):
        raise ValueError(
            f"resamples = {resamples!r}: expected 0 (no standard errors for the repulsion) "
            "or an integer >= 2"
        )
    checked_seed(seed, optional=False)
    name, overrides = base if isinstance(base, tuple) else resolve_base(base)
    params = make_params(name, **overrides)
    chosen = list(FITS) if fits is None else [fit for fit in FITS if fit in fits]
    runs: dict[str, Callable[[], tuple[Estimate, Estimate]]] = {
        "walking_speed": lambda: fit_walking_speed(
            dataset, params, generator(seed, "walking_speed")
        ),
        "repulsion": lambda: fit_repulsion(
            dataset, params, generator(seed, "repulsion"), resamples
        ),
        "gap_threshold": lambda: fit_dataset_gaps(dataset),
    }
    estimates: list[Estimate] = []
    for fit in chosen:
        try:
            estimates += runs[fit]()
        except CannotEstimate as error:
            if fits is not None:
                raise ValueError(f"--fit {fit} ({', '.join(FITS[fit])}): {error}") from None
            estimates += [Estimate(p, None, None, "", str(error)) for p in FITS[fit]]
    found = {e.name: _rounded(e.value) for e in estimates if e.value is not None}
    if not found:
        raise ValueError(
            f"dataset {dataset.name!r}: no parameter can be estimated: "
            + "; ".join(f"{e.name}: {e.note}" for e in estimates[::2])
        )
    return Calibration(
        dataset.name,
        name,
        {**overrides, **found},
        tuple(estimates),
        {e.name: getattr(params, e.name) for e in estimates},
    )
