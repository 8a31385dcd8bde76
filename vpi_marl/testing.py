"""Contract checks for layer authors: does a layer keep its kind's contract?

Each ``check_*`` function takes a layer as a registered name, a factory (called as
``factory(params)``, like the host does) or an already built object, and raises
``AssertionError`` naming the layer, the check and what was wrong; it returns None when
every check passes. Use them in a plugin's own tests::

    from vpi_marl.testing import check_predictor

    def test_my_predictor_keeps_the_contract():
        check_predictor(MyPredictor)

What every check does (the protocols are in :mod:`vpi_marl.protocols`):

* **Closed loop**: ``episodes`` episodes of the crossing with the layer in place of the
  default of its kind (:data:`vpi_marl.simulation.DEFAULT_LAYERS`: the social force
  pedestrian, OAC, and so on), through the same simulation core as ``run_episode``. The
  first is the paper's qualitative scenario, the others are drawn from a generator
  seeded by ``seed``; a layer that takes RL actions gets actions drawn from that
  generator. Motion layers are also driven by a stress-test layer
  (:class:`FullForcePedestrian`, :class:`BangBangVehicle`) that asks for more than
  their limits allow. Every call is checked: outputs of the right type, finite; the shared world
  changed only by the motion layers, and only in their own agent's fields; the motion
  layers' limits kept.
* **Determinism and reset**: after the other episodes, the first is run again on the
  same object (the host calls ``reset`` between episodes) and, given a name or a
  factory, on a freshly built one; every recorded step must be identical.

:func:`check_predictor` also calls ``predict`` directly, as the host does, on observed
tracks (histories of 1..n rows, views into one buffer) with the configured horizon and
a horizon of 1: the output must be a new finite float array of shape ``(horizon, 4)``,
the history must be left untouched, and the same history must give the same
prediction. A history containing NaN must be rejected (``ValueError``, or a non-finite
output, which the host's :func:`~vpi_marl.simulation.check_prediction` turns into a
``ValueError`` naming the predictor) or handled (a finite prediction); any other
exception fails, and so does a predictor that, after ``reset()``, still predicts
differently on a clean track.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from vpi_marl import registry
from vpi_marl.layers.social_force import PED_STATES
from vpi_marl.params import Params, make_params
from vpi_marl.protocols import ActionDriven, PredictionFeed
from vpi_marl.simulation import (
    QUALITATIVE_SCENARIO,
    Scenario,
    Simulation,
    build_layers,
    check_prediction,
    sample_scenario,
)
from vpi_marl.world import World

#: The paper's qualitative scenario (Sec. VI-A): the first episode of every check.
PAPER_EXAMPLE = Scenario(**QUALITATIVE_SCENARIO)

#: Relative tolerance of the motion layers' limits (floating-point slack only).
LIMIT_RTOL = 1e-9

#: The methods each kind's object must have (its protocol in vpi_marl.protocols).
REQUIRED_METHODS: dict[str, tuple[str, ...]] = {
    "predictor": ("reset", "predict"),
    "gap_estimator": ("reset", "estimate"),
    "pedestrian": ("reset", "force"),
    "vehicle": ("reset", "command"),
    "pedestrian_dynamics": ("reset", "advance"),
    "vehicle_dynamics": ("reset", "limit", "advance"),
}

_WORLD_FIELDS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(World) if f.name != "params"
)
_PED_FIELDS = ("ped_x", "ped_y", "ped_vx", "ped_vy")
_VEHICLE_FIELDS = ("veh_s", "veh_v", "veh_u")

LayerLike = Any  # a registered name, a factory(params) or a layer object


@dataclasses.dataclass
class _Subject:
    """The layer under test: its name, one built object, and how to build another."""

    kind: str
    name: str
    layer: Any
    make: Callable[[], Any] | None

    @property
    def label(self) -> str:
        """How messages name the layer: its kind and name."""
        return f"{self.kind} {self.name!r}"


def _subject(kind: str, layer: LayerLike, params: Params) -> _Subject:
    methods = REQUIRED_METHODS[kind]
    if isinstance(layer, str):
        factory = registry.resolve(kind, layer).factory
        name = layer
    elif not isinstance(layer, type) and all(hasattr(layer, m) for m in methods[1:]):
        subject = _Subject(kind, type(layer).__name__, layer, None)
        _expect_methods(kind, subject.label, layer)
        return subject
    elif callable(layer):
        factory = layer
        name = getattr(layer, "__qualname__", repr(layer))
    else:
        raise TypeError(
            f"layer = {layer!r}: expected a registered {kind} name, a factory(params) or "
            f"an object with {', '.join(m + '()' for m in methods)}"
        )

    def make() -> Any:
        built = factory(params)
        _expect_methods(kind, f"{kind} {name!r}", built)
        return built

    return _Subject(kind, name, make(), make)


def _expect_methods(kind: str, label: str, layer: Any) -> None:
    missing = [m for m in REQUIRED_METHODS[kind] if not callable(getattr(layer, m, None))]
    if missing:
        raise AssertionError(f"{label}: {layer!r} has no {', '.join(m + '()' for m in missing)}")
    if kind == "pedestrian" and not hasattr(layer, "state"):
        raise AssertionError(f"{label}: {layer!r} has no state attribute")


def _params(params: Params | str) -> Params:
    return params if isinstance(params, Params) else make_params(params)


def _check_count(episodes: int) -> None:
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes = {episodes!r}: expected an integer >= 1")


def _real(label: str, what: str, value: Any, *, allow_inf: bool = False) -> float:
    """``value`` as a float, or AssertionError unless it is a real number (not NaN)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise AssertionError(f"{label}: {what} returned {value!r}; expected a real number")
    number = float(value)
    if math.isnan(number) or (math.isinf(number) and not allow_inf):
        raise AssertionError(f"{label}: {what} returned {number!r}; expected a finite number")
    return number


def _snapshot(world: World) -> dict[str, Any]:
    return {name: getattr(world, name) for name in _WORLD_FIELDS}


def _expect_changes_only(
    label: str, what: str, world: World, before: dict[str, Any], allowed: tuple[str, ...]
) -> None:
    changed = [
        name
        for name in _WORLD_FIELDS
        if name not in allowed and getattr(world, name) != before[name]
    ]
    if changed:
        details = ", ".join(f"{n}: {before[n]!r} -> {getattr(world, n)!r}" for n in changed)
        owner = f"only {', '.join(allowed)} may change" if allowed else "the world is read-only"
        raise AssertionError(f"{label}: {what} changed the world ({details}); {owner}")


def _expect_finite_fields(label: str, what: str, world: World, names: tuple[str, ...]) -> None:
    bad = [n for n in names if not math.isfinite(getattr(world, n))]
    if bad:
        details = ", ".join(f"{n} = {getattr(world, n)!r}" for n in bad)
        raise AssertionError(f"{label}: {what} left non-finite state ({details})")


# -- checking wrappers: the simulation calls them in place of the layer ------------------
class _CheckedPredictor:
    def __init__(self, inner: Any, name: str) -> None:
        self.inner, self.name, self.label = inner, name, f"predictor {name!r}"

    def reset(self) -> None:
        self.inner.reset()

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        before = history.copy()
        out = self.inner.predict(history, horizon, dt)
        _expect_prediction(self.name, out, horizon, f"{len(history)}-row history")
        if not np.array_equal(history, before):
            raise AssertionError(f"{self.label}: predict() modified the history it was given")
        return out  # type: ignore[no-any-return]


class _CheckedGapEstimator:
    def __init__(self, inner: Any, label: str) -> None:
        self.inner, self.label = inner, label

    def reset(self) -> None:
        self.inner.reset()

    def estimate(self, world: World) -> float:
        before = _snapshot(world)
        gap = _real(self.label, "estimate()", self.inner.estimate(world), allow_inf=True)
        _expect_changes_only(self.label, "estimate()", world, before, ())
        return gap


class _CheckedPedestrian:
    def __init__(self, inner: Any, label: str) -> None:
        self.inner, self.label = inner, label

    @property
    def state(self) -> str:
        state = self.inner.state
        if state not in PED_STATES:
            raise AssertionError(
                f"{self.label}: state = {state!r}; expected one of {list(PED_STATES)}"
            )
        return state  # type: ignore[no-any-return]

    def reset(self, world: World) -> None:
        self.inner.reset(world)
        _ = self.state

    def force(self, world: World, gap: float) -> tuple[float, float]:
        before = _snapshot(world)
        out = self.inner.force(world, gap)
        _expect_changes_only(self.label, "force()", world, before, ())
        if not isinstance(out, tuple | list | np.ndarray) or len(out) != 2:
            raise AssertionError(f"{self.label}: force() returned {out!r}; expected (fx, fy)")
        fx, fy = (_real(self.label, "force()", f) for f in out)
        _ = self.state
        return fx, fy


class _CheckedVehicle:
    def __init__(self, inner: Any, label: str) -> None:
        self.inner, self.label = inner, label

    def reset(self, world: World) -> None:
        self.inner.reset(world)

    def command(self, world: World, perception: PredictionFeed) -> float:
        before = _snapshot(world)
        u = _real(self.label, "command()", self.inner.command(world, perception))
        _expect_changes_only(self.label, "command()", world, before, ())
        return u


def _within(value: float, low: float, high: float) -> bool:
    slack = LIMIT_RTOL * max(1.0, abs(low), abs(high))
    return low - slack <= value <= high + slack


class _CheckedPedestrianDynamics:
    def __init__(self, inner: Any, label: str, params: Params) -> None:
        self.inner, self.label, self.params = inner, label, params

    def reset(self) -> None:
        self.inner.reset()

    def advance(self, world: World, fx: float, fy: float) -> None:
        p = self.params
        before = _snapshot(world)
        self.inner.advance(world, fx, fy)
        what = f"advance(world, {fx!r}, {fy!r})"
        _expect_changes_only(self.label, what, world, before, _PED_FIELDS)
        _expect_finite_fields(self.label, what, world, _PED_FIELDS)
        speed = math.hypot(world.ped_vx, world.ped_vy)
        if not _within(speed, 0.0, p.ped_max_speed):
            raise AssertionError(
                f"{self.label}: {what} reached speed {speed!r} m/s; "
                f"the limit is ped_max_speed = {p.ped_max_speed} m/s"
            )
        accel = math.hypot(world.ped_vx - before["ped_vx"], world.ped_vy - before["ped_vy"]) / p.dt
        if not _within(accel, 0.0, p.ped_max_accel):
            raise AssertionError(
                f"{self.label}: {what} accelerated at {accel!r} m/s^2; "
                f"the limit is ped_max_accel = {p.ped_max_accel} m/s^2"
            )


class _CheckedVehicleDynamics:
    def __init__(self, inner: Any, label: str, params: Params) -> None:
        self.inner, self.label, self.params = inner, label, params

    def reset(self) -> None:
        self.inner.reset()

    def limit(self, world: World, u: float) -> float:
        before = _snapshot(world)
        applied = _real(self.label, f"limit(world, {u!r})", self.inner.limit(world, u))
        _expect_changes_only(self.label, "limit()", world, before, ())
        return applied

    def advance(self, world: World, u: float) -> None:
        p = self.params
        before = _snapshot(world)
        self.inner.advance(world, u)
        what = f"advance(world, {u!r})"
        _expect_changes_only(self.label, what, world, before, _VEHICLE_FIELDS)
        _expect_finite_fields(self.label, what, world, _VEHICLE_FIELDS)
        if world.veh_u != u:
            raise AssertionError(
                f"{self.label}: {what} recorded veh_u = {world.veh_u!r}; it must record the "
                "applied command (the next step's rate limit starts from it)"
            )
        if not _within(u, p.u_min, p.u_max):
            raise AssertionError(
                f"{self.label}: limit() let through u = {u!r} m/s^2; "
                f"expected [u_min, u_max] = [{p.u_min}, {p.u_max}]"
            )
        v = world.veh_v
        if not _within(v, p.v_min, p.v_max):
            raise AssertionError(
                f"{self.label}: {what} reached speed {v!r} m/s; "
                f"expected [v_min, v_max] = [{p.v_min}, {p.v_max}]"
            )
        at_speed_bound = _within(v, p.v_min, p.v_min) or _within(v, p.v_max, p.v_max)
        change = u - before["veh_u"]
        if not at_speed_bound and not _within(change, p.du_min * p.dt, p.du_max * p.dt):
            raise AssertionError(
                f"{self.label}: the command changed by {change!r} m/s^2 in one step "
                f"(from {before['veh_u']!r} to {u!r}) while the speed was within its bounds; "
                f"the rate limit allows [du_min dt, du_max dt] = "
                f"[{p.du_min * p.dt}, {p.du_max * p.dt}]"
            )


def _checked(subject: _Subject, layer: Any, params: Params) -> Any:
    label = subject.label
    if subject.kind == "predictor":
        return _CheckedPredictor(layer, subject.name)
    if subject.kind == "gap_estimator":
        return _CheckedGapEstimator(layer, label)
    if subject.kind == "pedestrian":
        return _CheckedPedestrian(layer, label)
    if subject.kind == "vehicle":
        return _CheckedVehicle(layer, label)
    if subject.kind == "pedestrian_dynamics":
        return _CheckedPedestrianDynamics(layer, label, params)
    return _CheckedVehicleDynamics(layer, label, params)


# -- closed loop ---------------------------------------------------------------------------
def _scenarios(params: Params, episodes: int, rng: np.random.Generator) -> list[Scenario]:
    return [PAPER_EXAMPLE] + [sample_scenario(params, rng) for _ in range(episodes - 1)]


def _episode(
    subject: _Subject,
    layer: Any,
    params: Params,
    scenario: Scenario,
    seed: int,
    driver: dict[str, Callable[[Params], Any]],
) -> list[dict[str, Any]]:
    """One recorded episode with ``layer`` in place of its kind's default.

    ``driver`` builds other layers to use instead of the defaults, by kind.
    """
    layers = build_layers(params)
    layers = dataclasses.replace(
        layers,
        names={**layers.names, subject.kind: subject.label, **dict.fromkeys(driver, "stress")},
        **{kind: factory(params) for kind, factory in driver.items()},
        **{subject.kind: _checked(subject, layer, params)},
    )
    acting = [
        candidate
        for candidate in (layer, layers.pedestrian, layers.vehicle)
        if isinstance(candidate, ActionDriven)
    ]
    sim = Simulation(params, layers, record=True)
    actions = np.random.default_rng(seed)
    stress = "".join(f", driven by {factory.__name__}" for factory in driver.values())
    where = f"in the episode {scenario}{stress}"
    try:
        sim.reset(scenario)
        for _ in range(params.n_steps):
            for actor in acting:
                space = actor.action_space
                actor.set_action([float(a) for a in actions.uniform(space.low, space.high)])
            if sim.step():
                break
    except AssertionError as error:
        raise AssertionError(f"{error} ({where}, step {sim.world.k})") from error
    except Exception as error:
        raise AssertionError(
            f"{subject.label} raised {type(error).__name__}: {error} ({where}, step {sim.world.k})"
        ) from error
    return sim.trajectory


def _first_difference(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> str | None:
    for step, (row_a, row_b) in enumerate(zip(a, b, strict=False)):
        if row_a != row_b:
            return f"step {step}: {row_a} vs {row_b}"
    if len(a) != len(b):
        return f"{len(a)} steps vs {len(b)} steps"
    return None


def _closed_loop(subject: _Subject, params: Params, episodes: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    scenarios = _scenarios(params, episodes, rng)
    action_seeds = [int(s) for s in rng.integers(2**31, size=len(scenarios))]
    for driver in _DRIVERS.get(subject.kind, ({},)):
        runs = [
            _episode(subject, subject.layer, params, scenario, action_seed, driver)
            for scenario, action_seed in zip(scenarios, action_seeds, strict=True)
        ]
        first = (scenarios[0], action_seeds[0], driver)
        difference = _first_difference(runs[0], _episode(subject, subject.layer, params, *first))
        if difference is not None:
            raise AssertionError(
                f"{subject.label}: not deterministic, or reset() does not forget the "
                f"previous episode: the episode {scenarios[0]} run again on the same "
                f"object differs at {difference}"
            )
        if subject.make is not None:
            difference = _first_difference(
                runs[0], _episode(subject, subject.make(), params, *first)
            )
            if difference is not None:
                raise AssertionError(
                    f"{subject.label}: a freshly built object behaves differently in the "
                    f"episode {scenarios[0]}, at {difference}"
                )


# -- direct predictor checks -------------------------------------------------------------------
def _expect_prediction(name: str, out: Any, horizon: int, given: str) -> None:
    try:
        check_prediction(name, out, (horizon, 4))
    except ValueError as error:
        raise AssertionError(f"{error} (given a {given}, horizon {horizon})") from None


def _tracks(params: Params, scenarios: list[Scenario]) -> list[np.ndarray]:
    """Observed pedestrian tracks ``(n, 4)`` of the default layers in ``scenarios``."""
    tracks = []
    for scenario in scenarios:
        sim = Simulation(params, build_layers(params))
        sim.reset(scenario)
        sim.run()
        tracks.append(sim.track.history[: sim.track.length].copy())
    return tracks


def _replay(
    subject: _Subject, predictor: Any, track: np.ndarray, horizon: int, dt: float, lengths: range
) -> list[np.ndarray]:
    """Predict from ``track[:k]`` for each k, as the host does, checking every output."""
    label = subject.label
    buffer = track.copy()
    outputs = []
    for k in lengths:
        history = buffer[:k]
        try:
            out = predictor.predict(history, horizon, dt)
        except Exception as error:
            raise AssertionError(
                f"{label}: predict() raised {type(error).__name__}: {error} "
                f"(given a {k}-row history, horizon {horizon})"
            ) from error
        _expect_prediction(subject.name, out, horizon, f"{k}-row history")
        if not np.array_equal(buffer, track):
            raise AssertionError(
                f"{label}: predict() modified the history it was given ({k} rows, horizon "
                f"{horizon}); it is a view into the host's buffer and must be left untouched"
            )
        if np.may_share_memory(out, buffer):
            raise AssertionError(
                f"{label}: predict() returned an array sharing memory with the history "
                f"({k} rows); it must return a new array"
            )
        outputs.append(out.copy())
    return outputs


def _first_mismatch(a: list[np.ndarray], b: list[np.ndarray]) -> int | None:
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        if not np.array_equal(x, y):
            return k + 1
    return None


def _predictor_directly(subject: _Subject, params: Params, tracks: list[np.ndarray]) -> None:
    label, predictor, dt = subject.label, subject.layer, params.dt
    for horizon in dict.fromkeys((params.prediction_steps, 1)):
        track, other = tracks[0], tracks[-1]
        lengths = range(1, len(track) + 1)
        predictor.reset()
        first = _replay(subject, predictor, track, horizon, dt, lengths)
        again = _replay(subject, predictor, track, horizon, dt, range(len(track), len(track) + 1))
        if not np.array_equal(again[0], first[-1]):
            raise AssertionError(
                f"{label}: the same {len(track)}-row history predicted twice in a row gave "
                f"different predictions (horizon {horizon})"
            )
        _replay(subject, predictor, other, horizon, dt, range(1, len(other) + 1))
        predictor.reset()
        k = _first_mismatch(first, _replay(subject, predictor, track, horizon, dt, lengths))
        if k is not None:
            raise AssertionError(
                f"{label}: after reset() the same track gave a different prediction from "
                f"the {k}-row history on (horizon {horizon}): reset() must forget the "
                "previous track, and predict() must be deterministic"
            )
        if subject.make is not None:
            fresh = subject.make()
            fresh.reset()
            k = _first_mismatch(first, _replay(subject, fresh, track, horizon, dt, lengths))
            if k is not None:
                raise AssertionError(
                    f"{label}: a freshly built predictor predicted differently from the "
                    f"{k}-row history on (horizon {horizon})"
                )
    _predictor_nan(subject, params, tracks[0])


def _predictor_nan(subject: _Subject, params: Params, track: np.ndarray) -> None:
    label, predictor = subject.label, subject.layer
    horizon, dt = params.prediction_steps, params.dt
    lengths = range(1, len(track) + 1)
    predictor.reset()
    clean = _replay(subject, predictor, track, horizon, dt, lengths)
    n = min(len(track), 5)
    for row, column in ((n - 1, 0), (n - 1, 3), (0, 1)):
        history = track[:n].copy()
        history[row, column] = math.nan
        where = f"a {n}-row history with NaN at [{row}, {column}]"
        predictor.reset()
        try:
            out = predictor.predict(history, horizon, dt)
        except ValueError:
            pass  # rejected, as the contract allows
        except Exception as error:
            raise AssertionError(
                f"{label}: given {where}, predict() raised {type(error).__name__}: {error}; "
                "reject NaN input with ValueError, or handle it"
            ) from error
        else:
            finite = isinstance(out, np.ndarray) and bool(np.isfinite(out).all())
            if finite:  # handled: it must still be a valid prediction
                _expect_prediction(subject.name, out, horizon, where)
        predictor.reset()
        k = _first_mismatch(clean, _replay(subject, predictor, track, horizon, dt, lengths))
        if k is not None:
            raise AssertionError(
                f"{label}: after {where} and reset(), a clean track gave a different "
                f"prediction from the {k}-row history on: NaN input must not outlive reset()"
            )


def _gap_estimator_directly(subject: _Subject, params: Params) -> None:
    world = World(params)
    world.veh_s = -(10.0 + params.front_overhang)
    world.veh_v = 0.0
    subject.layer.reset()
    gap = _real(subject.label, "estimate()", subject.layer.estimate(world), allow_inf=True)
    if gap != math.inf:
        raise AssertionError(
            f"{subject.label}: estimate() of a stopped vehicle 10 m before the crossing line "
            f"returned {gap!r}; the contract asks for math.inf"
        )


def _closed_loop_check(
    kind: str, layer: LayerLike, params: Params | str, episodes: int, seed: int
) -> None:
    """The whole check of a layer kind that has no direct checks: the closed loop."""
    _check_count(episodes)
    resolved = _params(params)
    _closed_loop(_subject(kind, layer, resolved), resolved, episodes, seed)


# -- public checks -----------------------------------------------------------------------------
def check_predictor(
    predictor: LayerLike, params: Params | str = "paper", *, episodes: int = 3, seed: int = 0
) -> None:
    """Check a vehicle perception layer against the Predictor contract.

    Args:
        predictor: a registered predictor name, a factory called as ``factory(params)``
            (e.g. the class), or a built predictor (then the fresh-object checks are
            skipped).
        params: the parameters (or a preset name) to build and run it with.
        episodes: closed-loop episodes (and observed tracks) to use, >= 1.
        seed: seeds the one generator behind the scenarios.

    Raises:
        AssertionError: naming the predictor and what failed.
        ValueError: for an unknown name or an invalid ``episodes``.
    """
    _check_count(episodes)
    resolved = _params(params)
    subject = _subject("predictor", predictor, resolved)
    scenarios = _scenarios(resolved, max(episodes, 2), np.random.default_rng(seed))
    _predictor_directly(subject, resolved, _tracks(resolved, scenarios))
    _closed_loop(subject, resolved, episodes, seed)


def check_gap_estimator(
    estimator: LayerLike, params: Params | str = "paper", *, episodes: int = 3, seed: int = 0
) -> None:
    """Check a pedestrian perception layer against the GapEstimator contract.

    Every estimate must be a real number (``math.inf`` allowed, NaN not) that leaves the
    world untouched, ``math.inf`` for a stopped vehicle; plus the closed-loop and
    determinism checks of the module docstring. Arguments as :func:`check_predictor`.

    Raises:
        AssertionError: naming the estimator and what failed.
        ValueError: for an unknown name or an invalid ``episodes``.
    """
    _check_count(episodes)
    resolved = _params(params)
    subject = _subject("gap_estimator", estimator, resolved)
    _gap_estimator_directly(subject, resolved)
    _closed_loop(subject, resolved, episodes, seed)


def check_pedestrian_model(
    model: LayerLike, params: Params | str = "paper", *, episodes: int = 3, seed: int = 0
) -> None:
    """Check a pedestrian interaction layer against the PedestrianModel contract.

    Every force must be a pair of finite numbers, the world must be left untouched and
    ``state`` must be one of ``approach``, ``wait``, ``cross``, ``finish``; plus the
    closed-loop and determinism checks. A layer that takes RL actions (``set_action``)
    is driven with random actions from the seeded generator. Arguments as
    :func:`check_predictor`.

    Raises:
        AssertionError: naming the model and what failed.
        ValueError: for an unknown name or an invalid ``episodes``.
    """
    _closed_loop_check("pedestrian", model, params, episodes, seed)


def check_vehicle_controller(
    controller: LayerLike, params: Params | str = "paper", *, episodes: int = 3, seed: int = 0
) -> None:
    """Check a vehicle interaction layer against the VehicleController contract.

    Every command must be a finite number and the world must be left untouched; plus the
    closed-loop and determinism checks (random actions for a layer that takes them).
    Arguments as :func:`check_predictor`.

    Raises:
        AssertionError: naming the controller and what failed.
        ValueError: for an unknown name or an invalid ``episodes``.
    """
    _closed_loop_check("vehicle", controller, params, episodes, seed)


def check_pedestrian_dynamics(
    dynamics: LayerLike, params: Params | str = "paper", *, episodes: int = 3, seed: int = 0
) -> None:
    """Check a pedestrian motion layer against the PedestrianDynamics contract.

    ``advance`` may change only the pedestrian's position and velocity, must leave them
    finite, and must keep the speed within ``ped_max_speed`` and the acceleration within
    ``ped_max_accel``; plus the closed-loop and determinism checks. Arguments as
    :func:`check_predictor`.

    Raises:
        AssertionError: naming the layer and what failed.
        ValueError: for an unknown name or an invalid ``episodes``.
    """
    _closed_loop_check("pedestrian_dynamics", dynamics, params, episodes, seed)


def check_vehicle_dynamics(
    dynamics: LayerLike, params: Params | str = "paper", *, episodes: int = 3, seed: int = 0
) -> None:
    """Check a vehicle motion layer against the VehicleDynamics contract.

    ``limit`` must return a finite command and leave the world untouched; ``advance``
    may change only ``veh_s``, ``veh_v`` and ``veh_u``, must record the applied command
    in ``veh_u``, and the actuator limits must hold: u in ``[u_min, u_max]``, the speed
    in ``[v_min, v_max]``, and the change of u per step within ``[du_min dt, du_max
    dt]`` except in a step that ends at a speed bound. Plus the closed-loop and
    determinism checks. Arguments as :func:`check_predictor`.

    Raises:
        AssertionError: naming the layer and what failed.
        ValueError: for an unknown name or an invalid ``episodes``.
    """
    _closed_loop_check("vehicle_dynamics", dynamics, params, episodes, seed)


#: The check of each layer kind.
CHECKS: dict[str, Callable[..., None]] = {
    "predictor": check_predictor,
    "gap_estimator": check_gap_estimator,
    "pedestrian": check_pedestrian_model,
    "vehicle": check_vehicle_controller,
    "pedestrian_dynamics": check_pedestrian_dynamics,
    "vehicle_dynamics": check_vehicle_dynamics,
}


def check_layer(
    kind: str,
    layer: LayerLike,
    params: Params | str = "paper",
    *,
    episodes: int = 3,
    seed: int = 0,
) -> None:
    """Run the check of ``kind`` (a key of :data:`CHECKS`) on ``layer``.

    Raises:
        AssertionError: naming the layer and what failed.
        ValueError: for an unknown kind or name, or an invalid ``episodes``.
    """
    if kind not in CHECKS:
        raise ValueError(f"kind = {kind!r}: expected one of {list(CHECKS)}")
    CHECKS[kind](layer, params, episodes=episodes, seed=seed)


# -- stress-test layers for the motion layers ------------------------------------------
class FullForcePedestrian:
    """A stress test for pedestrian motion layers: pushes far beyond the limits.

    Its force is three times ``m_p a_p,max``, turning slowly, so that the speed and
    acceleration limits both bind.
    """

    state = "cross"

    def __init__(self, params: Params) -> None:
        self.magnitude = 3.0 * params.ped_mass * params.ped_max_accel

    def reset(self, world: World) -> None:
        """Stateless: nothing to forget."""

    def force(self, world: World, gap: float) -> tuple[float, float]:
        """Three times the force limit, its direction turning by 0.1 rad per step."""
        angle = 0.1 * world.k
        return self.magnitude * math.sin(angle), self.magnitude * math.cos(angle)


class BangBangVehicle:
    """A stress test for vehicle motion layers: commands beyond the limits.

    Three times ``u_max`` for 30 steps, then three times ``u_min`` for 70, so that the
    rate limit, the command bounds and both speed bounds bind within one episode.
    """

    def __init__(self, params: Params) -> None:
        self.high, self.low = 3.0 * params.u_max, 3.0 * params.u_min

    def reset(self, world: World) -> None:
        """Stateless: nothing to forget."""

    def command(self, world: World, perception: PredictionFeed) -> float:
        """Full throttle, then full brake."""
        return self.high if world.k % 100 < 30 else self.low


#: Besides the defaults, motion layers are also driven by a stress-test layer.
_DRIVERS: dict[str, tuple[dict[str, Callable[[Params], Any]], ...]] = {
    "pedestrian_dynamics": ({}, {"pedestrian": FullForcePedestrian}),
    "vehicle_dynamics": ({}, {"vehicle": BangBangVehicle}),
}
