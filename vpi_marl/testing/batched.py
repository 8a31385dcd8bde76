"""Does a layer's batched form agree with its per-episode form?

:func:`check_batched_form` runs the same seeded episodes through the single-episode
engine (:class:`~vpi_marl.simulation.Simulation`) and through the batched engine
(:class:`~vpi_marl.batched.engine.BatchedSimulation`, with the layer's ``batched``
form, or the per-episode adapter when it has none), with the layer in place of its
kind's default, and compares every state after every step and every metric. A layer
that takes RL actions gets the same random actions in both. ::

    from vpi_marl.testing import check_batched_form

    def test_my_predictor_batched_form_agrees():
        check_batched_form("predictor", MyPredictor)
"""

from __future__ import annotations

import copy
import math
import warnings
from typing import Any

import numpy as np

from vpi_marl.batched.adapter import PerEpisodeAdapterWarning
from vpi_marl.batched.engine import BatchedSimulation
from vpi_marl.kinds import KIND, KIND_NAMES
from vpi_marl.params import Params
from vpi_marl.protocols import ActionDriven, implements
from vpi_marl.simulation import Simulation, build_layers
from vpi_marl.testing.harness import LayerLike, SettingsLike, resolve_params, subject

#: The states compared after every step.
STATES = ("ped_x", "ped_y", "ped_vx", "ped_vy", "veh_s", "veh_v", "veh_u")


def check_batched_form(
    kind: str,
    layer: LayerLike,
    params: Params | str = "paper",
    *,
    num_envs: int = 4,
    seed: int = 0,
    atol: float = 1e-9,
    settings: SettingsLike = None,
) -> None:
    """Run ``num_envs`` episodes with ``layer`` in both engines and compare them.

    Every state of :data:`STATES` after every step must agree within ``atol``, and every
    metric: numbers within ``atol`` (relative to their size above 1), the rest exactly.

    Raises:
        AssertionError: naming the layer, the episode, the step and the difference.
        ValueError: for an unknown kind or ``num_envs`` < 1.
    """
    if kind not in KIND:
        raise ValueError(f"kind = {kind!r}: expected one of {list(KIND_NAMES)}")
    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs = {num_envs!r}: expected an integer >= 1")
    resolved = resolve_params(params)
    tested = subject(kind, layer, resolved, settings)

    def fresh() -> Any:
        return tested.make() if tested.make is not None else copy.deepcopy(tested.layer)

    def layers_with(built: Any) -> Any:
        return build_layers(resolved).replaced({kind: tested.name}, **{kind: built})

    singles = [_single(resolved, layers_with(fresh()), kind, seed, n) for n in range(num_envs)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PerEpisodeAdapterWarning)
        batched = BatchedSimulation(resolved, layers_with(fresh()), num_envs, {kind: fresh})
    states, metrics = _batched(batched, resolved, kind, seed)
    for n, (expected_states, expected_metrics) in enumerate(singles):
        where = f"{tested.label}, episode {n}"
        got = states[n]
        if got.shape != expected_states.shape:
            raise AssertionError(
                f"{where}: the batched engine ran {len(got)} steps, the single one "
                f"{len(expected_states)}"
            )
        bad = np.argwhere(np.abs(got - expected_states) > atol)
        if bad.size:
            step, column = bad[0]
            raise AssertionError(
                f"{where}, step {step + 1}: {STATES[column]} = {got[step, column]!r} batched, "
                f"{expected_states[step, column]!r} single"
            )
        for name, value in expected_metrics.items():
            other = metrics[n].get(name)
            if not _agree(value, other, atol):
                raise AssertionError(
                    f"{where}: metric {name} = {other!r} batched, {value!r} single"
                )


def _agree(a: Any, b: Any, atol: float) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or math.isclose(a, b, rel_tol=atol, abs_tol=atol)
    return bool(a == b)


def _actions(layer: Any, rng: np.random.Generator) -> np.ndarray:
    space = layer.action_space
    action: np.ndarray = rng.uniform(space.low, space.high)
    return action


def _single(
    params: Params, layers: Any, kind: str, seed: int, n: int
) -> tuple[np.ndarray, dict[str, Any]]:
    sim = Simulation(params, layers)
    rng = np.random.default_rng([seed, n])
    sim.reset(layers.scenario.sample(rng, {}), rng)
    layer = layers.built[kind]
    acting = implements(layer, ActionDriven)
    actions = np.random.default_rng([seed, n, 1])
    rows = []
    while sim.world.k < params.n_steps:
        if acting:
            layer.set_action(_actions(layer, actions).tolist())
        collided = sim.step()
        rows.append([getattr(sim.world, name) for name in STATES])
        if collided:
            break
    return np.array(rows), sim.metrics()


def _batched(
    sim: BatchedSimulation, params: Params, kind: str, seed: int
) -> tuple[list[np.ndarray], list[dict[str, Any]]]:
    num_envs = sim.num_envs
    rngs = [np.random.default_rng([seed, n]) for n in range(num_envs)]
    sim.reset(np.arange(num_envs), [sim.layers.scenario.sample(rng, {}) for rng in rngs], rngs)
    layer = sim.batched[kind]
    acting = implements(sim.layers.built[kind], ActionDriven)
    action_rngs = [np.random.default_rng([seed, n, 1]) for n in range(num_envs)]
    rows: list[list[list[float]]] = [[] for _ in range(num_envs)]
    while sim.running.any():
        running = np.flatnonzero(sim.running)
        if acting:
            actions = np.stack([_actions(sim.layers.built[kind], rng) for rng in action_rngs])
            layer.set_action(actions[:, None])
        sim.step()
        for i in running.tolist():
            rows[i].append([float(getattr(sim.world, name)[i, 0]) for name in STATES])
    return [np.array(r) for r in rows], [sim.metrics(i) for i in range(num_envs)]
