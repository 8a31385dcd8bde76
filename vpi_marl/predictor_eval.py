"""Compare trajectory predictors: open-loop accuracy and closed-loop effect on the MPC.

This is the table a predictor author compares a new plugin against
(``vpi-marl predictors``). Episodes cover the paper's grid (d_front,0 x speed) in a
seeded random order of its 30 cells, with tau_gap and v0 drawn from the same generator
seeded by ``seed``, so results are deterministic for a given seed. Layers that draw
random numbers are seeded per episode from ``(seed, episode)``, the same for every
predictor.

* Open loop: pedestrian tracks are simulated once, with the closed loop's layers (by
  default the social force pedestrian and the MPC) and the constant-velocity predictor
  (the paper's set-up). Every predictor then replays each track step by step (reset at
  the start of the track, fed the growing history as in a simulation) and predicts
  ``mpc_horizon`` steps ahead wherever the track goes on that long: ADE is the mean
  position error over the horizon, FDE the mean error at its end [m].
* Closed loop: the same scenarios are simulated with the vehicle using each predictor:
  collision rate, mean vehicle speed [m/s], mean of the episodes' max |u| [m/s^2] and
  MPC fallback steps per episode (0 for other controllers).

A predictor whose factory raises, or that raises (or returns a malformed prediction)
in the open-loop replay or a closed-loop episode, gets a failed score naming the error
and its distribution; the others are still scored.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vpi_marl import registry
from vpi_marl.params import Params, make_params
from vpi_marl.plugins import BUILTIN_DISTRIBUTION
from vpi_marl.protocols import ActionDriven, Stochastic, implements
from vpi_marl.scenario import Scenario, sample_scenario
from vpi_marl.simulation import Simulation, build_layers
from vpi_marl.specs import LayerSpec, SpecLike, layer_specs
from vpi_marl.track import check_prediction

TRACK_PREDICTOR = "constant_velocity"
#: The closed loop's layers unless given: the paper's MPC (the other kinds' defaults).
CLOSED_LOOP_LAYERS: dict[str, str] = {"vehicle": "mpc"}


@dataclass(frozen=True)
class PredictorScore:
    """One row of the comparison; a failed predictor's numbers are NaN (0 predictions)."""

    predictor: str  #: the predictor's label (:attr:`LayerSpec.label`)
    ade: float  #: average displacement error over the MPC horizon [m]
    fde: float  #: final displacement error at the MPC horizon [m]
    predictions: int  #: number of predictions scored
    collision_rate: float  #: fraction of closed-loop episodes with a collision
    mean_speed: float  #: mean vehicle speed over the closed-loop episodes [m/s]
    max_abs_accel: float  #: mean over episodes of the maximum |u| [m/s^2]
    mpc_infeasible_steps: float  #: MPC fallback steps per episode
    distribution: str = BUILTIN_DISTRIBUTION  #: who provides the predictor
    #: Why it failed (``"closed loop, episode 3: RuntimeError: boom"``); None if scored.
    error: str | None = None

    @property
    def status(self) -> str:
        """``"ok"``, or ``"failed"`` when :attr:`error` is set."""
        return "ok" if self.error is None else "failed"


def scenarios(params: Params, episodes: int, seed: int) -> list[Scenario]:
    """``episodes`` scenarios cycling through the paper's grid in a seeded order.

    Any ``episodes`` consecutive ones spread over the grid (the order is a permutation
    of the cells); tau_gap and v0 are drawn from the same seeded generator.
    """
    if episodes < 1:
        raise ValueError(f"episodes = {episodes!r}: must be >= 1")
    rng = np.random.default_rng(seed)
    cells = list(itertools.product(params.d_front_grid, params.speed_grid))
    order = rng.permutation(len(cells))
    out = []
    for i in range(episodes):
        d_front, speed = cells[order[i % len(cells)]]
        out.append(sample_scenario(params, rng, {"d_front": d_front, "vehicle_speed": speed}))
    return out


def comparable_predictors() -> tuple[list[str], dict[str, str]]:
    """The registered predictors compared by default, and the others with the reason.

    Left out: predictors with required settings (they cannot be built by name) and
    predictors that take RL actions (their output is an agent's action: compare them
    in an env). A predictor whose factory raises is kept: its score reports the error.
    """
    names: list[str] = []
    left_out: dict[str, str] = {}
    for name, entry in sorted(registry.layers()["predictor"].items()):
        if entry.required_settings:
            settings = ", ".join(entry.required_settings)
            left_out[name] = f"needs its setting(s) {settings}"
            continue
        try:
            learned = registry.takes_actions("predictor", name)
        except Exception:  # a broken factory: reported in its row when scored
            learned = False
        if learned:
            left_out[name] = "takes RL actions (compare it in an env)"
        else:
            names.append(name)
    return names, left_out


def closed_loop_specs(**layers: SpecLike) -> dict[str, LayerSpec]:
    """The closed loop's checked layers but the predictor: ``layers``, then the defaults.

    Raises:
        ValueError: for a ``predictor`` among ``layers`` (the predictors are what is
            compared), an unknown kind or a bad spec.
    """
    if "predictor" in layers:
        raise ValueError(
            "predictor: the predictors compared are given as predictors=[...], not among "
            "the closed loop's layers"
        )
    specs = layer_specs(**{**CLOSED_LOOP_LAYERS, **layers})
    return {kind: spec for kind, spec in specs.items() if kind != "predictor"}


def _simulate(
    params: Params, scenario: Scenario, rng: np.random.Generator, specs: dict[str, Any]
) -> Simulation:
    layers = build_layers(params, **specs)
    layers.refuse_learned("", "the comparison needs layers that do not")
    sim = Simulation(params, layers)
    sim.reset(scenario, rng)
    sim.run()
    return sim


def displacement_errors(
    params: Params,
    name: str,
    predictor: Any,
    track: np.ndarray,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """``(n, horizon)`` position errors [m] of ``predictor`` replaying ``track`` step by step.

    ``rng`` is the track's episode generator: a predictor that draws random numbers
    (:class:`~vpi_marl.protocols.Stochastic`) is reseeded from it before its reset, as
    :meth:`Simulation.reset <vpi_marl.simulation.Simulation.reset>` does.

    Raises:
        ValueError: for a malformed prediction, or a predictor that draws random
            numbers without ``rng``.
    """
    horizon, dt, steps = params.mpc_horizon, params.dt, params.prediction_steps
    if implements(predictor, Stochastic):
        if rng is None:
            raise ValueError(f"predictor {name!r} draws random numbers: pass the track's rng")
        predictor.reseed(np.random.default_rng(int(rng.integers(2**63))))
    predictor.reset()
    errors = []
    for k in range(len(track) - horizon):
        predicted = predictor.predict(track[: k + 1], steps, dt)
        check_prediction(name, predicted, (steps, 4))
        predicted = predicted[:horizon]
        actual = track[k + 1 : k + 1 + horizon]
        errors.append(np.hypot(*(predicted[:, :2] - actual[:, :2]).T))
    return np.array(errors).reshape(-1, horizon)


def evaluate_predictors(
    preset: str | Params = "paper",
    episodes: int = 30,
    seed: int = 0,
    predictors: list[SpecLike] | None = None,
    **layers: SpecLike,
) -> list[PredictorScore]:
    """Score predictors on the same scenarios, in the order given.

    Args:
        preset: "paper", "reference", a preset file (``.toml``) or a
            :class:`~vpi_marl.params.Params`.
        episodes: scenarios (:func:`scenarios`).
        seed: seeds the scenarios and the layers that draw random numbers.
        predictors: the predictors' specs (names or ``{"type": name, **settings}``);
            None: :func:`comparable_predictors`.
        **layers: the closed loop's other layers by kind (default: the MPC and the other
            kinds' defaults), as specs.

    A predictor that fails (its factory raises, or it raises or returns a malformed
    prediction in the open loop or the closed loop) gets a score with :attr:`error`
    set; the others are still scored.

    Raises:
        ValueError: for a bad spec, two predictors with one label, ``episodes < 1``, a
            predictor that takes RL actions, or a closed-loop layer that does.
        Exception: whatever the closed loop's other layers raise while the tracks are
            simulated.
    """
    params = make_params(preset)
    names = comparable_predictors()[0] if predictors is None else predictors
    compared = [LayerSpec.of("predictor", spec) for spec in names]
    labels = [spec.label for spec in compared]
    twice = sorted({label for label in labels if labels.count(label) > 1})
    if twice:
        raise ValueError(f"predictors: {twice} given twice; give each once")
    others = {kind: spec.as_config() for kind, spec in closed_loop_specs(**layers).items()}
    built: dict[str, Any] = {}
    failures: dict[str, str] = {}
    for spec in compared:
        try:
            built[spec.label] = spec.build(params)
        except Exception as error:  # one broken predictor must not stop the comparison
            failures[spec.label] = f"factory: {type(error).__name__}: {error}"
    learned = [label for label, layer in built.items() if implements(layer, ActionDriven)]
    if learned:
        raise ValueError(
            f"predictor(s) {learned} take RL actions: their prediction is an agent's action, "
            "which this comparison has not; compare them in an env "
            "(crossing_v0.parallel_env(predictor=...))"
        )
    cases = scenarios(params, episodes, seed)

    def episode_rng(index: int) -> np.random.Generator:
        return np.random.default_rng([seed, index])

    tracks = []
    for index, scenario in enumerate(cases):
        sim = _simulate(
            params, scenario, episode_rng(index), {**others, "predictor": TRACK_PREDICTOR}
        )
        tracks.append(sim.track.history[: sim.track.length].copy())
    scores = []
    for spec in compared:
        if spec.label in failures:
            scores.append(_failed(spec, failures[spec.label]))
            continue
        predictor = built[spec.label]
        try:
            stage = "open loop"
            errors = [
                displacement_errors(params, spec.label, predictor, track, episode_rng(index))
                for index, track in enumerate(tracks)
            ]
            runs = []
            for index, scenario in enumerate(cases):
                stage = f"closed loop, episode {index + 1}"
                specs = {**others, "predictor": spec}
                runs.append(_simulate(params, scenario, episode_rng(index), specs).metrics())
        except Exception as error:  # one broken predictor must not stop the comparison
            scores.append(_failed(spec, f"{stage}: {type(error).__name__}: {error}"))
            continue
        stacked = np.concatenate(errors) if errors else np.zeros((0, params.mpc_horizon))
        scores.append(
            PredictorScore(
                predictor=spec.label,
                ade=float(stacked.mean()) if stacked.size else math.nan,
                fde=float(stacked[:, -1].mean()) if stacked.size else math.nan,
                predictions=len(stacked),
                collision_rate=float(np.mean([m["collided"] for m in runs])),
                mean_speed=float(np.mean([m["mean_speed"] for m in runs])),
                max_abs_accel=float(np.mean([m["max_abs_accel"] for m in runs])),
                mpc_infeasible_steps=float(
                    np.mean([m.get("mpc_infeasible_steps", 0) for m in runs])
                ),
                distribution=spec.entry.distribution,
            )
        )
    return scores


def _failed(spec: LayerSpec, error: str) -> PredictorScore:
    nan = math.nan
    return PredictorScore(
        spec.label, nan, nan, 0, nan, nan, nan, nan, spec.entry.distribution, error
    )
