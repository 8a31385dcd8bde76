"""The ScenarioSampler check: the world's set-up, each episode's initial conditions.

``option_keys`` must be a tuple of strings. Every ``sample(rng, options)`` must return a
:class:`~vpi_marl.scenario.Scenario` whose numbers are finite: ``d_front`` >= 0, the
vehicle's speed within the preset's ``[v_min, v_max]``, the pedestrian's desired speed
in ``(0, ped_max_speed]``, its start position and velocity (if given) pairs of finite
numbers, within the speed limit, its start clear of the vehicle and of the occluders,
which must be well-formed (:meth:`~vpi_marl.scenario.Scenario.check_layout`). It must
draw from ``rng`` alone (the global random states untouched; the same seed gives the
same scenario, on the same object and on a freshly built one) and leave ``options`` as
it was given. Fixing an option key that is a field of the scenario (``vehicle_speed``,
say) to the value an unfixed draw gave must give that value; an unknown key must raise
``ValueError``. Then each drawn scenario is run to its end with the default layers, on
the single engine and the batched engine, which must agree on every episode's metrics.

A crowd scenario (one with a road, :func:`vpi_marl.crowd.scenario.is_crowd`) must
return a :class:`~vpi_marl.crowd.scenario.CrowdScenario` of its ``n_ped`` pedestrians
and ``n_veh`` vehicles whose values are valid and whose road users start clear of each
other and of the occluders (:meth:`~vpi_marl.crowd.scenario.CrowdScenario.check_layout`),
drawn from ``rng`` alone, refusing unknown option keys; its draws run to their end on
the crowd engine must end alike in one batch and one by one.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from vpi_marl.batched.engine import BatchedSimulation
from vpi_marl.crowd.engine import CrowdSimulation
from vpi_marl.crowd.scenario import CrowdScenario, is_crowd
from vpi_marl.params import Params
from vpi_marl.scenario import Scenario
from vpi_marl.settings import check_episodes
from vpi_marl.simulation import Simulation, build_layers
from vpi_marl.testing import harness
from vpi_marl.testing.harness import LayerLike, SettingsLike, Subject

KIND = "scenario"
#: An option key no scenario layer takes, to check that unknown keys are refused.
UNKNOWN_KEY = "__not_an_option__"
FIELDS = {field.name for field in dataclasses.fields(Scenario)}


def expect_scenario(label: str, out: Any, params: Params) -> Scenario:
    """``out``, or AssertionError unless it is a valid :class:`Scenario` for ``params``."""
    if not isinstance(out, Scenario):
        raise AssertionError(
            f"{label}: sample() returned {out!r:.80}; expected a vpi_marl.scenario.Scenario"
        )
    what = "sample()"
    d_front = harness.real(label, f"{what}.d_front", out.d_front)
    speed = harness.real(label, f"{what}.vehicle_speed", out.vehicle_speed)
    harness.real(label, f"{what}.gap_threshold", out.gap_threshold)
    v0 = harness.real(label, f"{what}.ped_desired_speed", out.ped_desired_speed)
    if d_front < 0.0:
        raise AssertionError(f"{label}: {what}.d_front = {d_front!r}; expected >= 0 [m]")
    if not params.v_min <= speed <= params.v_max:
        raise AssertionError(
            f"{label}: {what}.vehicle_speed = {speed!r}; expected within [v_min, v_max] = "
            f"[{params.v_min}, {params.v_max}] m/s"
        )
    if not 0.0 < v0 <= params.ped_max_speed:
        raise AssertionError(
            f"{label}: {what}.ped_desired_speed = {v0!r}; expected within "
            f"(0, ped_max_speed] = (0, {params.ped_max_speed}] m/s"
        )
    for name in ("ped_start", "ped_velocity"):
        pair = getattr(out, name)
        if pair is None:
            continue
        if not (isinstance(pair, tuple) and len(pair) == 2):
            raise AssertionError(f"{label}: {what}.{name} = {pair!r}; expected None or (x, y)")
        for n, value in enumerate(pair):
            harness.real(label, f"{what}.{name}[{n}]", value)
    _, _, vx, vy = out.pedestrian_start(params)
    if math.hypot(vx, vy) > params.ped_max_speed * (1.0 + harness.LIMIT_RTOL):
        raise AssertionError(
            f"{label}: {what}.ped_velocity = {(vx, vy)!r} is faster than ped_max_speed = "
            f"{params.ped_max_speed} m/s"
        )
    try:
        out.check_layout(params)
    except (ValueError, TypeError) as error:
        raise AssertionError(f"{label}: {what}: {error}") from None
    return out


def _sample(
    subject: Subject, layer: Any, params: Params, seed: int, options: dict[str, Any]
) -> Scenario:
    given = dict(options)
    out = layer.sample(np.random.default_rng(seed), options)
    if options != given:
        raise AssertionError(f"{subject.label}: sample() changed the options it was given")
    return expect_scenario(subject.label, out, params)


def _option_keys(subject: Subject) -> tuple[str, ...]:
    keys = getattr(subject.layer, "option_keys", None)
    if not (isinstance(keys, tuple) and all(isinstance(key, str) for key in keys)):
        raise AssertionError(
            f"{subject.label}: option_keys = {keys!r:.80}; expected a tuple of strings (the "
            "draws reset(options=...) may fix)"
        )
    return keys


def _refuses_unknown_options(subject: Subject, seed: int) -> None:
    """AssertionError unless ``sample()`` refuses an unknown option key."""
    try:
        subject.layer.sample(np.random.default_rng(seed), {UNKNOWN_KEY: 1.0})
    except ValueError:
        pass
    else:
        raise AssertionError(
            f"{subject.label}: sample(options={{{UNKNOWN_KEY!r}: 1.0}}) did not raise "
            "ValueError; an unknown option key must be refused, naming the valid ones"
        )


def _directly(subject: Subject, params: Params, episodes: int, seed: int) -> list[Scenario]:
    keys = _option_keys(subject)
    drawn = [_sample(subject, subject.layer, params, seed + n, {}) for n in range(episodes)]
    again = [_sample(subject, subject.layer, params, seed + n, {}) for n in range(episodes)]
    if again != drawn:
        raise AssertionError(
            f"{subject.label}: sample() with the same seed gave another scenario ({drawn[0]} "
            f"then {again[0]}); it must draw from the generator it is given only"
        )
    if subject.make is not None:
        fresh = subject.make()
        if [_sample(subject, fresh, params, seed + n, {}) for n in range(episodes)] != drawn:
            raise AssertionError(
                f"{subject.label}: a freshly built layer drew other scenarios from the same seed"
            )
    first = drawn[0]
    for key in keys:
        if key not in FIELDS:
            continue
        value = getattr(first, key)
        fixed = _sample(subject, subject.layer, params, seed, {key: value})
        if getattr(fixed, key) != value:
            raise AssertionError(
                f"{subject.label}: sample(options={{{key!r}: {value!r}}}) gave {key} = "
                f"{getattr(fixed, key)!r}"
            )
    _refuses_unknown_options(subject, seed)
    return drawn


def _episodes(subject: Subject, params: Params, scenarios: list[Scenario], seed: int) -> None:
    """Each scenario run to its end on both engines, with the default layers."""
    layers = build_layers(params)
    layers = layers.replaced({KIND: subject.name}, **{KIND: subject.layer})
    single = []
    for n, scenario in enumerate(scenarios):
        sim = Simulation(params, layers)
        sim.reset(scenario, np.random.default_rng([seed, n]))
        sim.run()
        single.append(sim.metrics())
    batched = BatchedSimulation(params, layers, len(scenarios))
    rngs = [np.random.default_rng([seed, n]) for n in range(len(scenarios))]
    batched.reset(np.arange(len(scenarios)), scenarios, rngs)
    while batched.running.any():
        batched.step()
    for n, metrics in enumerate(single):
        other = batched.metrics(n)
        differ = sorted(key for key in metrics if not harness.same(metrics[key], other.get(key)))
        if differ:
            raise AssertionError(
                f"{subject.label}: episode {n} ({scenarios[n]}) ends with other metrics on the "
                f"batched engine: {differ[:5]}"
            )


def check_scenario(
    scenario: LayerLike,
    params: Params | str = "paper",
    *,
    episodes: int = 3,
    seed: int = 0,
    settings: SettingsLike = None,
) -> None:
    """Check a scenario layer against the ScenarioSampler contract (this module's docstring).

    Arguments as :func:`~vpi_marl.testing.check_predictor`.

    Raises:
        AssertionError: naming the scenario layer and what failed.
        ValueError: for an unknown name, a bad spec or an invalid ``episodes``.
        TypeError: for something that is not a layer, or bad ``settings``.
    """
    check_episodes(episodes)
    resolved = harness.resolve_params(params)
    subject = harness.subject(KIND, scenario, resolved, settings)
    if is_crowd(subject.layer):
        with harness.own_randomness(subject.label, "sample()"):
            crowds = _crowds_directly(subject, resolved, episodes, seed)
        _crowd_episodes(subject, resolved, crowds)
        return
    with harness.own_randomness(subject.label, "sample()"):
        drawn = _directly(subject, resolved, episodes, seed)
    _episodes(subject, resolved, drawn, seed)


def _crowd_draw(
    subject: Subject, layer: Any, params: Params, seed: int, options: dict[str, Any] | None = None
) -> CrowdScenario:
    """One crowd draw, checked: a CrowdScenario whose road users start clear of each other."""
    out = layer.sample(np.random.default_rng(seed), options or {})
    if not isinstance(out, CrowdScenario):
        raise AssertionError(
            f"{subject.label}: sample() returned {out!r:.80}; a crowd scenario (it has a "
            "road) must return a vpi_marl.crowd.scenario.CrowdScenario"
        )
    if (out.n_ped, out.n_veh) != (layer.n_ped, layer.n_veh):
        raise AssertionError(
            f"{subject.label}: sample() placed {out.n_ped} pedestrians and {out.n_veh} "
            f"vehicles; its n_ped and n_veh say {layer.n_ped} and {layer.n_veh}"
        )
    try:
        out.check_layout(layer.road.params(params), layer.road)
    except ValueError as error:
        raise AssertionError(f"{subject.label}: sample(): {error}") from None
    return out


def _crowds_directly(
    subject: Subject, params: Params, episodes: int, seed: int
) -> list[CrowdScenario]:
    """The crowd draws: valid, from the generator alone, unknown options refused."""
    _option_keys(subject)
    layer = subject.layer
    for name in ("n_ped", "n_veh"):
        value = getattr(layer, name, None)
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
            raise AssertionError(f"{subject.label}: {name} = {value!r}; expected an integer >= 0")
    lanes = np.asarray(getattr(layer, "veh_lane", None))
    if lanes.shape != (layer.n_veh,) or lanes.dtype.kind not in "iu":
        raise AssertionError(
            f"{subject.label}: veh_lane = {lanes!r:.60}; expected {layer.n_veh} lane indices"
        )
    harness.real(subject.label, "clear_x", getattr(layer, "clear_x", None))
    drawn = [_crowd_draw(subject, subject.layer, params, seed + n) for n in range(episodes)]
    layers = [subject.layer] + ([subject.make()] if subject.make is not None else [])
    for layer in layers:
        again = [_crowd_draw(subject, layer, params, seed + n) for n in range(episodes)]
        if any(_crowd_fields(a) != _crowd_fields(b) for a, b in zip(again, drawn, strict=True)):
            raise AssertionError(
                f"{subject.label}: sample() with the same seed gave another crowd; it must "
                "draw from the generator it is given only"
            )
    _refuses_unknown_options(subject, seed)
    first = drawn[0]
    for key, check in CROWD_OPTION_CHECKS.items():
        if key not in layer.option_keys or not first.n_veh:
            continue
        value = check(first, params)
        fixed = _crowd_draw(subject, layer, params, seed, {key: value})
        if check(fixed, params) != value:
            raise AssertionError(
                f"{subject.label}: sample(options={{{key!r}: {value!r}}}) gave "
                f"{key} = {check(fixed, params)!r}"
            )
    return drawn


def _first_d_front(scenario: CrowdScenario, params: Params) -> float:
    return float(-(scenario.veh_s[0] + params.front_overhang))


def _first_speed(scenario: CrowdScenario, params: Params) -> float:
    return float(scenario.vehicle_speed[0])


#: What fixing each of the paper's grid options must give a crowd (its first vehicle's).
CROWD_OPTION_CHECKS: dict[str, Callable[[CrowdScenario, Params], float]] = {
    "d_front": _first_d_front,
    "vehicle_speed": _first_speed,
}


def _crowd_fields(scenario: CrowdScenario) -> list[Any]:
    return [
        value.tolist() if isinstance(value, np.ndarray) else value
        for value in dataclasses.astuple(scenario)
    ]


def _crowd_episodes(subject: Subject, params: Params, scenarios: list[CrowdScenario]) -> None:
    """The draws run to their end on the crowd engine, together and one by one, alike."""
    layer = subject.layer

    def run(batch: list[CrowdScenario]) -> list[dict[str, Any]]:
        sim = CrowdSimulation(params, layer.road, layer.veh_lane, layer.n_ped, len(batch))
        sim.reset(np.arange(len(batch)), batch)
        while sim.running.any():
            sim.step()
        return [sim.metrics(n) for n in range(len(batch))]

    together = run(scenarios)
    for n, scenario in enumerate(scenarios):
        if run([scenario])[0] != together[n]:
            raise AssertionError(
                f"{subject.label}: crowd episode {n} ends otherwise in a batch of "
                f"{len(scenarios)} than alone"
            )
