"""What every check shares: the layer under test, the closed loop, and the common rules.

A check builds a :class:`Subject` from what it was given (:func:`subject`), runs
:func:`closed_loop` with its kind's checking wrapper in place of the default layer, and
adds its kind's direct checks. The wrappers derive from :class:`Checked`: the simulation
calls them in place of the layer; they call the layer, check the call and pass its
result on. The rules every kind shares live here:

* **The world**: perception and motion layers get the simulation's
  :class:`~vpi_marl.world.World`; interaction layers and predictors never do, and must
  not reach it (:func:`expect_isolated`); only motion layers write it, and only their
  own agent's fields (:func:`expect_world_changes_only`).
* **Actions**: any layer that takes RL actions (:class:`~vpi_marl.protocols.ActionDriven`)
  must offer a finite ``gymnasium.spaces.Box`` and is driven with random actions from
  the seeded generator, every step (:func:`expect_action_space`).
* **Randomness**: a layer that draws random numbers
  (:class:`~vpi_marl.protocols.Stochastic`) gets its generator through
  ``Simulation.reset(scenario, rng)`` and must draw from nothing else: numpy's and
  Python's global random states must be left as they were (:class:`GlobalRandomState`),
  and the same episode must come out the same.
* **Episode metrics**: what a layer reports (:class:`~vpi_marl.protocols.EpisodeReporter`)
  must be a flat dict of names to numbers, text or None, none of them a core metric
  (:func:`expect_episode_metrics`).
* **Determinism and reset**: the first episode is run again after the others, on the
  same object and on a freshly built one, and every recorded step and metric must be
  identical.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import math
import random
import types
import typing
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import gymnasium
import numpy as np

from vpi_marl import registry
from vpi_marl.crossing_v0 import INFO_NAMES
from vpi_marl.kinds import KINDS
from vpi_marl.metrics import RESERVED_METRICS
from vpi_marl.params import Params, make_params
from vpi_marl.protocols import ActionDriven, EpisodeReporter, Stochastic
from vpi_marl.scenario import QUALITATIVE_SCENARIO, Scenario, sample_scenario
from vpi_marl.settings import Settings
from vpi_marl.simulation import Layers, Simulation, build_layers
from vpi_marl.specs import LayerSpec
from vpi_marl.world import World

#: The paper's qualitative scenario (Sec. VI-A): the first episode of every check.
PAPER_EXAMPLE = Scenario(
    QUALITATIVE_SCENARIO["d_front"],
    QUALITATIVE_SCENARIO["vehicle_speed"],
    QUALITATIVE_SCENARIO["gap_threshold"],
    QUALITATIVE_SCENARIO["ped_desired_speed"],
)

#: Relative tolerance of the motion layers' limits (floating-point slack only).
LIMIT_RTOL = 1e-9

#: A layer as the checks take it: a registered name, a spec ``{"type": name,
#: **settings}``, a factory or a built object.
LayerLike = Any
#: The settings a factory is built with: a Settings instance, or a class for its defaults.
SettingsLike = Settings | type[Settings] | None


def _members(protocol: type) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The methods and the attributes (properties) a protocol declares, in order."""
    methods, attributes = [], []
    for name, member in vars(protocol).items():
        if name.startswith("_"):
            continue
        if isinstance(member, property):
            attributes.append(name)
        elif callable(member):
            methods.append(name)
    return tuple(methods), tuple(attributes)


def _receives_world(protocol: type) -> bool:
    """Whether any method of ``protocol`` is handed the :class:`World`."""
    return any(
        World in typing.get_type_hints(member).values()
        for name, member in vars(protocol).items()
        if callable(member) and not name.startswith("_")
    )


#: The methods each kind's object must have (its protocol in :mod:`vpi_marl.protocols`).
REQUIRED_METHODS: dict[str, tuple[str, ...]] = {
    kind.name: _members(kind.protocol)[0] for kind in KINDS
}
#: The attributes each kind's object must have besides its methods (the pedestrian's
#: ``phase``).
REQUIRED_ATTRIBUTES: dict[str, tuple[str, ...]] = {
    kind.name: _members(kind.protocol)[1] for kind in KINDS
}
#: The kinds whose contract hands them the world (perception of the other road user,
#: motion); the others (predictors, interaction layers) must not reach it.
RECEIVES_WORLD: dict[str, bool] = {kind.name: _receives_world(kind.protocol) for kind in KINDS}


# -- the layer under test --------------------------------------------------------------
@dataclasses.dataclass
class Subject:
    """The layer under test: its kind, its name, one built object, how to build another."""

    kind: str
    name: str
    layer: Any
    #: Builds a fresh object (None for a layer given as an object).
    make: Callable[[], Any] | None

    @property
    def label(self) -> str:
        """How messages name the layer: its kind and name."""
        return f"{self.kind} {self.name!r}"


def resolve_params(params: Params | str) -> Params:
    """``params`` itself, or the preset of that name."""
    return params if isinstance(params, Params) else make_params(params)


def _is_built(kind: str, layer: Any) -> bool:
    """An object (not a class) with its kind's methods besides ``reset``: a built layer."""
    methods = [m for m in REQUIRED_METHODS[kind] if m != "reset"]
    return not isinstance(layer, type) and all(hasattr(layer, m) for m in methods)


def _settings_for(
    kind: str, factory: Callable[..., Any], settings: SettingsLike, owner: str
) -> Settings | None:
    """The settings a factory is built with: given, or its registered class's defaults."""
    if isinstance(settings, Settings):
        return settings
    if isinstance(settings, type) and issubclass(settings, Settings):
        return settings.from_mapping({}, owner)
    if settings is not None:
        raise TypeError(
            f"settings = {settings!r}: expected a vpi_marl.settings.Settings class (its "
            "defaults are used) or instance"
        )
    for entry in registry.layers()[kind].values():
        if entry.factory is factory and entry.settings is not None:
            return entry.settings.from_mapping({}, owner)
    return None


def subject(kind: str, layer: LayerLike, params: Params, settings: SettingsLike = None) -> Subject:
    """The layer under test, from a name, a spec, a factory or a built object.

    A factory is called as the host calls it: ``factory(params)``, or
    ``factory(params, settings)`` when ``settings`` (a
    :class:`~vpi_marl.settings.Settings` instance, or a class for its defaults) is
    given or the factory is registered with a settings class. Names and specs take
    their settings in the spec.

    Raises:
        ValueError: for an unknown name, a bad spec (unknown, missing or out-of-range
            settings), or ``settings`` given with a name, a spec or an object.
        TypeError: for something that is none of the four, or bad ``settings``.
        AssertionError: if the factory raises or builds an object without its kind's
            methods.
    """
    if isinstance(layer, str | Mapping | LayerSpec):
        if settings is not None:
            raise ValueError(
                f"settings = {settings!r}: a {kind} given by name or spec takes its "
                f"settings in the spec, {{'type': name, **settings}} (given {layer!r})"
            )
        spec = LayerSpec.of(kind, layer)
        name = spec.label
        call = f"the factory of {spec.type!r}"

        def build() -> Any:
            return spec.build(params)

    elif _is_built(kind, layer):
        if settings is not None:
            raise ValueError(
                f"settings = {settings!r}: {layer!r} is already built; pass its factory "
                "to build it with settings"
            )
        built = Subject(kind, type(layer).__name__, layer, None)
        expect_members(kind, built.label, layer)
        refuse_crowd_only(built.label, layer)
        return built
    elif callable(layer):
        name = getattr(layer, "__qualname__", None) or repr(layer)
        chosen = _settings_for(kind, layer, settings, f"{kind} {name!r}")
        call = "factory(params)" if chosen is None else "factory(params, settings)"
        factory = layer

        def build() -> Any:
            return factory(params) if chosen is None else factory(params, chosen)

    else:
        methods = ", ".join(m + "()" for m in REQUIRED_METHODS[kind])
        raise TypeError(
            f"layer = {layer!r}: expected a registered {kind} name, a spec {{'type': name, "
            f"**settings}}, a factory or an object with {methods}"
        )
    label = f"{kind} {name!r}"

    def make() -> Any:
        try:
            made = build()
        except Exception as error:
            hint = ""
            if isinstance(error, TypeError) and call == "factory(params)":
                hint = (
                    "; a factory that takes settings is called factory(params, settings): "
                    "pass settings= (its Settings class or an instance)"
                )
            raise AssertionError(
                f"{label}: {call} raised {type(error).__name__}: {error}{hint}"
            ) from error
        expect_members(kind, label, made)
        return made

    made = make()
    refuse_crowd_only(label, made)
    return Subject(kind, name, made, make)


def refuse_crowd_only(label: str, layer: Any) -> None:
    """ValueError for a layer that runs in crowds only: the checks run one-on-one episodes."""
    why = getattr(layer, "crowd_only", None)  # vpi_marl.crowd.policy
    if why:
        raise ValueError(f"{label}: {why}; the checks run one-on-one episodes")


def expect_members(kind: str, label: str, layer: Any) -> None:
    """AssertionError unless ``layer`` has its kind's methods and attributes.

    Also for the optional protocols: a layer with ``set_action`` needs ``action_space``
    (and the other way round), and its space must be a finite Box
    (:func:`expect_action_space`).
    """
    missing = [m + "()" for m in REQUIRED_METHODS[kind] if not callable(getattr(layer, m, None))]
    missing += [a for a in REQUIRED_ATTRIBUTES[kind] if not hasattr(layer, a)]
    if missing:
        raise AssertionError(f"{label}: {layer!r} has no {', '.join(missing)}")
    has_space, has_setter = hasattr(layer, "action_space"), hasattr(layer, "set_action")
    if has_space != has_setter:
        if has_setter:
            present, absent = "set_action()", "action_space"
        else:
            present, absent = "action_space", "set_action()"
        raise AssertionError(
            f"{label}: has {present} but no {absent}; a layer that takes RL actions needs "
            "both (vpi_marl.protocols.ActionDriven), or the host never gives it any"
        )
    if has_space:
        expect_action_space(label, layer.action_space)


def expect_action_space(label: str, space: Any) -> None:
    """AssertionError unless ``space`` is a float ``gymnasium.spaces.Box`` with finite bounds."""
    if not isinstance(space, gymnasium.spaces.Box):
        raise AssertionError(f"{label}: action_space = {space!r}; expected a gymnasium.spaces.Box")
    if space.dtype is None or space.dtype.kind != "f":
        raise AssertionError(
            f"{label}: action_space {space} has dtype {space.dtype}; expected floats"
        )
    if not (np.isfinite(space.low).all() and np.isfinite(space.high).all()):
        raise AssertionError(
            f"{label}: action_space {space} has non-finite bounds; expected finite low and high"
        )


# -- common value checks -----------------------------------------------------------------
def real(label: str, what: str, value: Any, *, allow_inf: bool = False) -> float:
    """``value`` as a float, or AssertionError unless it is a finite real number.

    ``allow_inf`` also allows ``math.inf`` (not ``-math.inf``).
    """
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise AssertionError(f"{label}: {what} returned {value!r}; expected a real number")
    number = float(value)
    if math.isnan(number) or (math.isinf(number) and not (allow_inf and number > 0)):
        expected = "a finite number or math.inf" if allow_inf else "a finite number"
        raise AssertionError(f"{label}: {what} returned {number!r}; expected {expected}")
    return number


def same(a: Any, b: Any) -> bool:
    """Equal, or both NaN (for comparing recorded values)."""
    if a is b or a == b:
        return True
    return isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)


#: The world's fields, as :func:`snapshot_world` records them.
WORLD_FIELDS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(World) if f.name != "params"
)


def snapshot_world(world: World) -> dict[str, Any]:
    """Every field of ``world`` (but the parameters), by name."""
    return {name: getattr(world, name) for name in WORLD_FIELDS}


def expect_world_changes_only(
    label: str, what: str, world: World, before: dict[str, Any], allowed: tuple[str, ...]
) -> None:
    """AssertionError if ``what`` changed a field of ``world`` not in ``allowed``."""
    changed = [
        name
        for name in WORLD_FIELDS
        if name not in allowed and not same(getattr(world, name), before[name])
    ]
    if changed:
        details = ", ".join(f"{n}: {before[n]!r} -> {getattr(world, n)!r}" for n in changed)
        owner = f"only {', '.join(allowed)} may change" if allowed else "the world is read-only"
        raise AssertionError(f"{label}: {what} changed the world ({details}); {owner}")


def snapshot_fields(obj: Any) -> dict[str, Any]:
    """Every field of the dataclass ``obj`` (a percept), by name."""
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


def expect_unchanged(label: str, what: str, name: str, obj: Any, before: dict[str, Any]) -> None:
    """AssertionError if ``what`` changed a field of the dataclass ``obj`` (called ``name``)."""
    changed = [n for n, value in before.items() if not same(getattr(obj, n), value)]
    if changed:
        details = ", ".join(f"{n}: {before[n]!r} -> {getattr(obj, n)!r}" for n in changed)
        raise AssertionError(
            f"{label}: {what} changed {name} ({details}); it belongs to the host, read only"
        )


# -- what a layer can reach -----------------------------------------------------------------
_OPAQUE = (str, bytes, int, float, complex, type(None), type, types.ModuleType, np.generic)


def _children(obj: Any) -> Iterator[tuple[str, Any]]:
    """``(path step, child)`` of the references an object holds that a layer could follow."""
    if isinstance(obj, Checked):
        yield ".inner", obj.inner  # the checks' own wrapper: only what it wraps
        return
    if isinstance(obj, dict):
        for key, value in obj.items():
            yield f"[{key!r}]", value
        return
    if isinstance(obj, list | tuple | set | frozenset | collections.deque):
        for i, value in enumerate(obj):
            yield f"[{i}]", value
        return
    if isinstance(obj, np.ndarray):
        if obj.dtype == object:
            for i, value in enumerate(obj.flat):
                yield f".flat[{i}]", value
        return
    if isinstance(obj, types.MethodType):
        yield ".__self__", obj.__self__
        return
    if isinstance(obj, functools.partial):
        yield ".func", obj.func
        yield ".args", obj.args
        yield ".keywords", obj.keywords
        return
    if isinstance(obj, types.FunctionType):
        for cell, var in zip(obj.__closure__ or (), obj.__code__.co_freevars, strict=True):
            try:
                value = cell.cell_contents
            except ValueError:  # an empty cell
                continue
            yield f".<closure {var}>", value
        return
    attributes = getattr(obj, "__dict__", None)
    if isinstance(attributes, dict):
        for name, value in attributes.items():
            yield f".{name}", value
    for cls in type(obj).__mro__:
        slots = getattr(cls, "__slots__", ())
        for name in (slots,) if isinstance(slots, str) else slots:
            if name in ("__dict__", "__weakref__"):
                continue
            value = getattr(obj, name, _MISSING)
            if value is not _MISSING:
                yield f".{name}", value


_MISSING = object()


def path_to(target: Any, roots: Mapping[str, Any], limit: int = 20_000) -> str | None:
    """The attribute path from one of ``roots`` (by name) to ``target``, or None.

    Follows instance attributes, containers, bound methods, partials and closures
    (breadth first, at most ``limit`` objects), not modules, classes or functions'
    globals: what a layer can reach from the objects it holds.
    """
    seen: set[int] = set()
    queue: collections.deque[tuple[Any, str]] = collections.deque()
    for name, root in roots.items():
        if id(root) not in seen:
            seen.add(id(root))
            queue.append((root, name))
    while queue and len(seen) < limit:
        obj, path = queue.popleft()
        if obj is target:
            return path
        for step, child in _children(obj):
            if isinstance(child, _OPAQUE) or id(child) in seen:
                continue
            seen.add(id(child))
            queue.append((child, path + step))
    return None


def expect_isolated(label: str, world: World, roots: Mapping[str, Any]) -> None:
    """AssertionError if the simulation's ``world`` can be reached from ``roots``.

    For the kinds whose contract does not hand them the world (:data:`RECEIVES_WORLD`):
    interaction layers decide on their percept, predictors on the observed track.
    """
    path = path_to(world, roots)
    if path is not None:
        raise AssertionError(
            f"{label} can reach the simulation's World through {path}; its contract never "
            "hands it the world (interaction layers decide on their percept, predictors on "
            "the observed track), so it must not hold the world or anything leading to it"
        )


# -- randomness and metrics ---------------------------------------------------------------
class GlobalRandomState:
    """numpy's and Python's global random states when made, to compare with later."""

    def __init__(self) -> None:
        # The legacy global state is what is watched here: nothing draws from it.
        self.numpy = np.random.get_state(legacy=False)  # noqa: NPY002
        self.python = random.getstate()

    def changed(self) -> list[str]:
        """The global random states that changed since this was made."""
        now = np.random.get_state(legacy=False)["state"]  # noqa: NPY002
        then = self.numpy["state"]
        numpy_moved = now["pos"] != then["pos"] or not np.array_equal(now["key"], then["key"])
        return [
            name
            for name, moved in (
                ("numpy's global random state (np.random.*)", numpy_moved),
                ("Python's global random state (random.*)", random.getstate() != self.python),
            )
            if moved
        ]

    def expect_unchanged(self, label: str, what: str) -> None:
        """AssertionError if either global random state changed since this was made."""
        changed = self.changed()
        if changed:
            raise AssertionError(
                f"{label}: {what} used {' and '.join(changed)}; a layer that draws random "
                "numbers must draw only from the generator it gets in reseed(rng) "
                "(vpi_marl.protocols.Stochastic), so that a seed gives the same episode"
            )


@contextlib.contextmanager
def own_randomness(label: str, what: str) -> Iterator[None]:
    """Fail if the global random states change within; that failure comes first.

    A layer drawing from them usually fails a determinism check too; the cause is
    reported instead.
    """
    state = GlobalRandomState()
    try:
        yield
    except AssertionError as error:
        if state.changed():
            state.expect_unchanged(label, what)
        raise error
    state.expect_unchanged(label, what)


def restart(layer: Any, seed: int) -> None:
    """Start ``layer`` (of a kind whose ``reset`` takes no percept) as the host does.

    A :class:`~vpi_marl.protocols.Stochastic` layer is reseeded first, from ``seed``.
    """
    if isinstance(layer, Stochastic):
        layer.reseed(np.random.default_rng(seed))
    layer.reset()


def expect_episode_metrics(label: str, layer: Any) -> dict[str, Any]:
    """``layer.episode_metrics()``, or AssertionError unless it keeps the contract.

    A flat ``dict`` of text names to plain numbers (``bool``, ``int``, ``float``), text
    or None (what the results store keeps as JSON), no name a core metric, a
    ``<kind>_layer`` (:data:`vpi_marl.metrics.RESERVED_METRICS`) or an env info key
    (:data:`vpi_marl.crossing_v0.INFO_NAMES`).
    """
    try:
        out = layer.episode_metrics()
    except Exception as error:
        raise AssertionError(
            f"{label}: episode_metrics() raised {type(error).__name__}: {error}"
        ) from error
    if not isinstance(out, dict):
        raise AssertionError(
            f"{label}: episode_metrics() returned {out!r}; expected a dict {{name: value}}"
        )
    for name, value in out.items():
        if not isinstance(name, str) or not name:
            raise AssertionError(
                f"{label}: episode_metrics() has the name {name!r}; expected non-empty text"
            )
        if name in RESERVED_METRICS or name in INFO_NAMES:
            raise AssertionError(
                f"{label}: episode_metrics() reports {name!r}, a name the core reports "
                "(vpi_marl.metrics.RESERVED_METRICS: the core metrics and the <kind>_layer "
                "names; vpi_marl.crossing_v0.INFO_NAMES: the env's infos); rename it"
            )
        if not isinstance(value, bool | int | float | str | type(None)):
            raise AssertionError(
                f"{label}: episode_metrics()[{name!r}] = {value!r} ({type(value).__name__}); "
                "expected a number (bool, int, float), text or None: the dict is flat and "
                "its values are stored as JSON (convert numpy numbers with float() or int())"
            )
    return out


# -- the checking wrappers ------------------------------------------------------------------
class Checked:
    """Base of the checking wrappers: the simulation calls them in place of the layer.

    The wrapper offers the optional protocols of the layer it wraps (its
    ``action_space``, ``set_action``, ``reseed`` and ``episode_metrics``), so that the
    host treats it as it would the layer. :func:`episode` sets :attr:`world` to the
    simulation's world before the episode, calls :meth:`after_reset` after the host's
    reset and :meth:`at_end` after the last step.
    """

    def __init__(self, inner: Any, kind: str, label: str) -> None:
        self.inner = inner
        self.kind = kind
        self.label = label
        #: The simulation's world (set by :func:`episode`; None outside an episode).
        self.world: World | None = None
        #: The percept the layer was last given (interaction layers).
        self.percept: Any = None
        if isinstance(inner, ActionDriven):
            self.action_space = inner.action_space
            self.set_action = inner.set_action
        if isinstance(inner, Stochastic):
            self.reseed = inner.reseed
        if isinstance(inner, EpisodeReporter):
            self.episode_metrics = inner.episode_metrics

    def world_before(self) -> dict[str, Any] | None:
        """A snapshot of the simulation's world, to compare after a call (None outside one)."""
        return None if self.world is None else snapshot_world(self.world)

    def expect_world_unchanged(self, what: str, before: dict[str, Any] | None) -> None:
        """AssertionError if ``what`` changed the simulation's world since ``before``."""
        if self.world is not None and before is not None:
            expect_world_changes_only(self.label, what, self.world, before, ())

    def _checks(self) -> None:
        if self.world is not None and not RECEIVES_WORLD[self.kind]:
            roots = {"layer": self.inner}
            if self.percept is not None:
                roots["percept"] = self.percept
            expect_isolated(self.label, self.world, roots)
        if isinstance(self.inner, EpisodeReporter):
            expect_episode_metrics(self.label, self.inner)

    def after_reset(self) -> None:
        """Checks after the host's reset: isolation from the world, episode metrics."""
        self._checks()

    def at_end(self) -> None:
        """Checks at the end of an episode: as :meth:`after_reset`."""
        self._checks()


#: Builds the layers that replace the defaults for an episode: ``wrap(subject, layer,
#: params, layers)`` -> ``{kind: layer}``, the subject's :class:`Checked` wrapper under
#: its kind and any helper the check needs.
Wrap = Callable[[Subject, Any, Params, Layers], dict[str, Any]]

#: Layers to use instead of the defaults, by kind: ``{kind: factory(params)}``.
Driver = dict[str, Callable[[Params], Any]]


@dataclasses.dataclass
class Run:
    """One recorded episode: its steps and its metrics."""

    trajectory: list[dict[str, Any]]
    metrics: dict[str, Any]


def scenarios(params: Params, episodes: int, rng: np.random.Generator) -> list[Scenario]:
    """:data:`PAPER_EXAMPLE`, then ``episodes - 1`` scenarios drawn from ``rng``."""
    return [PAPER_EXAMPLE] + [sample_scenario(params, rng) for _ in range(episodes - 1)]


def episode(
    subject: Subject,
    layer: Any,
    params: Params,
    scenario: Scenario,
    seed: int,
    wrap: Wrap,
    driver: Driver,
) -> Run:
    """One recorded episode with ``layer`` (checked by ``wrap``) in place of its default.

    ``seed`` seeds the episode's generator (handed to ``Simulation.reset``) and the
    actions drawn for every layer that takes them.
    """
    layers = build_layers(params)
    if driver:
        built = {kind: factory(params) for kind, factory in driver.items()}
        layers = layers.replaced(dict.fromkeys(driver, "stress"), **built)
    replacements = wrap(subject, layer, params, layers)
    layers = layers.replaced({subject.kind: subject.name}, **replacements)
    sim = Simulation(params, layers, record=True)
    for replacement in replacements.values():
        if isinstance(replacement, Checked):
            replacement.world = sim.world
    checked = replacements[subject.kind]
    acting = [actor for role in layers.learned().values() for actor in role.values()]
    layer_seed, action_seed = np.random.SeedSequence(seed).spawn(2)
    actions = np.random.default_rng(action_seed)
    stress = "".join(f", driven by {factory.__name__}" for factory in driver.values())
    where = f"in the episode {scenario}{stress}"
    try:
        with own_randomness(subject.label, "its calls"):
            sim.reset(scenario, np.random.default_rng(layer_seed))
            checked.after_reset()
            for _ in range(params.n_steps):
                for actor in acting:
                    space = actor.action_space
                    actor.set_action(actions.uniform(space.low, space.high).tolist())
                if sim.step():
                    break
            checked.at_end()
            metrics = sim.metrics()
    except AssertionError as error:
        raise AssertionError(f"{error} ({where}, step {sim.world.k})") from error
    except Exception as error:
        raise AssertionError(
            f"{subject.label} raised {type(error).__name__}: {error} ({where}, step {sim.world.k})"
        ) from error
    return Run(sim.trajectory, metrics)


def first_difference(a: Run, b: Run) -> str | None:
    """Where two runs of one episode first differ, or None."""
    for step, (row_a, row_b) in enumerate(zip(a.trajectory, b.trajectory, strict=False)):
        if row_a != row_b:
            return f"step {step}: {row_a} vs {row_b}"
    if len(a.trajectory) != len(b.trajectory):
        return f"{len(a.trajectory)} steps vs {len(b.trajectory)} steps"
    for name in dict.fromkeys([*a.metrics, *b.metrics]):
        x, y = a.metrics.get(name, _MISSING), b.metrics.get(name, _MISSING)
        if not same(x, y):
            shown = ["(absent)" if v is _MISSING else repr(v) for v in (x, y)]
            return f"the metric {name!r}: {shown[0]} vs {shown[1]}"
    return None


def closed_loop(
    subject: Subject,
    params: Params,
    episodes: int,
    seed: int,
    wrap: Wrap,
    drivers: tuple[Driver, ...] = ({},),
) -> None:
    """The closed-loop, determinism and reset checks of ``subject``.

    For each driver (layers used instead of the defaults; ``{}``: none), ``episodes``
    episodes (:func:`scenarios`), then the first again on the same object and, if the
    subject can be built again, on a fresh one; every run must be identical.

    Raises:
        AssertionError: naming the layer, the episode, the step and what failed.
    """
    rng = np.random.default_rng(seed)
    chosen = scenarios(params, episodes, rng)
    seeds = [int(s) for s in rng.integers(2**31, size=len(chosen))]
    for driver in drivers:
        runs = [
            episode(subject, subject.layer, params, scenario, episode_seed, wrap, driver)
            for scenario, episode_seed in zip(chosen, seeds, strict=True)
        ]
        first = (chosen[0], seeds[0], wrap, driver)
        difference = first_difference(runs[0], episode(subject, subject.layer, params, *first))
        if difference is not None:
            raise AssertionError(
                f"{subject.label}: not deterministic, or reset() does not forget the "
                f"previous episode: the episode {chosen[0]} run again on the same object "
                f"differs at {difference}"
            )
        if subject.make is not None:
            difference = first_difference(runs[0], episode(subject, subject.make(), params, *first))
            if difference is not None:
                raise AssertionError(
                    f"{subject.label}: a freshly built object behaves differently in the "
                    f"episode {chosen[0]}, at {difference}"
                )


def within(value: float, low: float, high: float) -> bool:
    """``low <= value <= high`` up to :data:`LIMIT_RTOL` of the bounds."""
    slack = LIMIT_RTOL * max(1.0, abs(low), abs(high))
    return low - slack <= value <= high + slack
