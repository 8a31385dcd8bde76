"""Training data: pedestrian tracks simulated with vpi_marl, cut into (input, target) pairs.

The social force pedestrian meets each of the VKC, OAC and MPC vehicles (with the
constant-velocity predictor, as in the paper) under both presets, ``paper`` and
``reference``, which differ in the accepted-gap distribution and the finish rule. The
scenarios cycle through the paper's grid of d_front,0 x speed in a seeded order, with
tau_gap and v0 drawn per episode (:func:`vpi_marl.predictor_eval.scenarios`). Every step
of a track with :data:`~vpi_marl_learned_predictor.features.HORIZON` states after it
gives one pair: the features of the window ending there, and the residual of the
following states over the constant-velocity prediction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vpi_marl.params import make_params
from vpi_marl.predictor_eval import scenarios
from vpi_marl.simulation import Simulation, build_layers
from vpi_marl_learned_predictor import features as feat

PRESETS = ("paper", "reference")
VEHICLES = ("vkc", "oac", "mpc")


@dataclass(frozen=True)
class Dataset:
    """Model inputs and targets, and the track each pair came from."""

    inputs: np.ndarray  #: ``(n, N_FEATURES)``
    targets: np.ndarray  #: ``(n, N_OUTPUTS)`` residuals over constant velocity
    track: np.ndarray  #: ``(n,)`` index of the source track
    windows: np.ndarray  #: ``(n, HISTORY, 4)`` the input windows
    futures: np.ndarray  #: ``(n, HORIZON, 4)`` the states that followed


def simulate_tracks(episodes: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``(k, 4)`` pedestrian tracks: ``episodes`` for every preset and vehicle controller.

    Args:
        episodes: episodes per (preset, vehicle) pair, >= 1 (30 cover the grid once).
        rng: draws the seed of each pair's scenarios.
    """
    tracks = []
    for preset in PRESETS:
        params = make_params(preset)
        for vehicle in VEHICLES:
            seed = int(rng.integers(2**63))
            for scenario in scenarios(params, episodes, seed):
                sim = Simulation(params, build_layers(params, vehicle=vehicle))
                sim.reset(scenario)
                sim.run()
                tracks.append(sim.track.history[: sim.track.length].copy())
    return tracks


def pairs(tracks: list[np.ndarray]) -> Dataset:
    """Cut ``tracks`` (spaced MODEL_DT apart) into model inputs and targets."""
    windows, futures, source = [], [], []
    for index, track in enumerate(tracks):
        for k in range(len(track) - feat.HORIZON):
            windows.append(
                feat.window(feat.recent_rows(track[: k + 1], feat.MODEL_DT), feat.MODEL_DT)
            )
            futures.append(track[k + 1 : k + 1 + feat.HORIZON])
            source.append(index)
    w = np.array(windows).reshape(-1, feat.HISTORY, 4)
    f = np.array(futures).reshape(-1, feat.HORIZON, 4)
    residual = f - feat.constant_velocity(w[:, -1])
    return Dataset(
        inputs=feat.features(w),
        targets=residual.reshape(len(w), feat.N_OUTPUTS),
        track=np.array(source, dtype=int),
        windows=w,
        futures=f,
    )
