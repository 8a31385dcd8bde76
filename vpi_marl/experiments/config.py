"""What an experiment runs: its conditions, the grid, the replicates, the seed, the parameters.

A condition is a name and a full set of layers, one spec per kind (a registered name or
``{"type": name, **settings}``, :mod:`vpi_marl.specs`). The kinds a condition does not
give take the experiment's base layers (:attr:`ExperimentConfig.layers`, the same for
every condition), then the kinds' defaults (:data:`vpi_marl.kinds.DEFAULT_LAYERS`). The
paper's experiment is three conditions named after their vehicle controllers, ``vkc``,
``oac`` and ``mpc``, everything else the defaults.

The same configuration is written three ways: in Python (:class:`ExperimentConfig`), in
a TOML experiment file (:meth:`ExperimentConfig.from_toml`, the keys of
:data:`FILE_KEYS`) and on the command line (``--condition NAME=KIND=SPEC;...``,
:func:`parse_condition_text`). The results store keeps it as JSON
(:meth:`ExperimentConfig.as_dict`), each condition with every kind's spec.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vpi_marl import __version__
from vpi_marl.crowd.engine import car_following_spec, vehicle_specs
from vpi_marl.crowd.scenario import is_crowd, refuse_road_params
from vpi_marl.experiments.crowds import CAR_FOLLOWING, DEFAULT_CAR_FOLLOWING, check_crowd_condition
from vpi_marl.failures import describe_layer
from vpi_marl.kinds import DEFAULT_LAYERS, KIND_NAMES
from vpi_marl.params import PARAM_NAMES, Params, is_preset_file, make_params, read_preset_file
from vpi_marl.scenario import checked_seed
from vpi_marl.settings import unknown_names
from vpi_marl.simulation import Layers
from vpi_marl.specs import (
    LayerSpec,
    SpecLike,
    parse_spec_text,
    spec_label,
    split_kind,
    split_outside,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: The vehicle controllers of the paper, in its order: the roles of its findings.
PAPER_CONTROLLERS: tuple[str, ...] = ("vkc", "oac", "mpc")
#: What a condition name may be: it names files (the qualitative figures) and table rows.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")
NAME_RULE = "letters, digits and _ . + - (starting with a letter or digit)"
#: The command line's form of a condition (``--condition``).
CONDITION_FORM = (
    "NAME=KIND=SPEC[;KIND=SPEC...] (e.g. mpc-kalman=vehicle=mpc;predictor=kalman:sigma_a=0.5; "
    "on a crowd scenario also vehicle=[SPEC;SPEC...], one per vehicle, and "
    "car_following=SPEC or none)"
)
#: The keys of a TOML experiment file (and of the stored configuration, with ``version``).
FILE_KEYS: tuple[str, ...] = (
    "preset",
    "episodes",
    "d_fronts",
    "speeds",
    "seed",
    "overrides",
    "layers",
    "conditions",
)
#: The largest seed: the store keeps it as a SQLite INTEGER (64-bit, signed).
MAX_SEED = 2**63 - 1
#: The scenario options the experiment fixes in every grid cell.
GRID_OPTIONS = ("d_front", "vehicle_speed")
#: The layers of a 0.1.0 store's conditions that its configuration does not name: that
#: version's defaults (its pedestrian was always the social force model).
LEGACY_LAYERS: dict[str, str] = {
    "gap_estimator": "time_gap",
    "pedestrian": "social_force",
    "pedestrian_dynamics": "point_mass",
    "predictor": "constant_velocity",
    "vehicle": "oac",
    "vehicle_dynamics": "longitudinal",
    "scenario": "paper_crossing",
}
#: The scenario of a stored condition that names none: stores written before the
#: scenario kind existed ran the paper's crossing.
LEGACY_SCENARIO = LEGACY_LAYERS["scenario"]


@dataclass(frozen=True)
class Condition:
    """One condition of the experiment: a name and layer specs by kind.

    ``layers`` maps a kind (:data:`vpi_marl.kinds.KIND_NAMES`) to a spec; the kinds it
    leaves out take the experiment's base layers, then the defaults. A condition on a
    crowd scenario may also give ``vehicle`` as a list, one spec per vehicle (mixed
    traffic), and :data:`CAR_FOLLOWING`, the layer that caps a vehicle behind a leader
    (``"none"`` for none; :data:`DEFAULT_CAR_FOLLOWING` if not given).
    """

    name: str
    layers: Mapping[str, SpecLike] = field(default_factory=dict)

    def specs(self, base: Mapping[str, SpecLike] | None = None) -> dict[str, Any]:
        """Every kind's checked spec: this condition's, else ``base``'s, else the default.

        Each is a :class:`LayerSpec`, but a ``vehicle`` list, which is a tuple of them;
        :data:`CAR_FOLLOWING` is there where given (this condition's or ``base``'s), a
        :class:`LayerSpec` or None (``"none"``).

        Raises:
            ValueError: for an unknown kind or a bad spec, naming the condition.
        """
        _check_keys(self.layers, f"condition {self.name!r}")
        given = {**DEFAULT_LAYERS, **(base or {}), **self.layers}
        try:
            return {key: checked_entry(key, given[key]) for key in ENTRY_KEYS if key in given}
        except ValueError as error:
            raise ValueError(f"condition {self.name!r}: {error}") from None

    def config(self) -> dict[str, Any]:
        """The layers as given, JSON-ready (:meth:`vpi_marl.specs.LayerSpec.as_config`)."""
        return _spec_configs(self.layers)


#: Why an empty vehicle list is refused.
EMPTY_VEHICLE_LIST = "vehicle = []: expected one spec, or a list of one per vehicle"
#: The keys of a condition's layers (and of the base layers), in order.
ENTRY_KEYS = (*KIND_NAMES, CAR_FOLLOWING)


def _check_keys(layers: Mapping[str, Any], where: str) -> None:
    """Raise ValueError naming ``where`` for keys of ``layers`` not in :data:`ENTRY_KEYS`."""
    unknown = sorted(set(layers) - set(ENTRY_KEYS))
    if unknown:
        raise ValueError(
            f"{where}: unknown layer kind(s) {unknown}; kinds: {', '.join(KIND_NAMES)} (and "
            f"{CAR_FOLLOWING} on a crowd scenario)"
        )


def checked_entry(key: str, spec: Any) -> Any:
    """One entry of a condition's layers checked (:meth:`Condition.specs`).

    A kind's :class:`LayerSpec`; for ``vehicle`` a list gives a tuple of them (one per
    vehicle); :data:`CAR_FOLLOWING` a vehicle layer's :class:`LayerSpec`, or None.

    Raises:
        ValueError: for a bad spec, or an empty vehicle list.
    """
    if key == CAR_FOLLOWING:
        return car_following_spec(spec)
    if key == "vehicle" and isinstance(spec, list | tuple):
        if not spec:
            raise ValueError(EMPTY_VEHICLE_LIST)
        return tuple(vehicle_specs(spec, len(spec)))
    return LayerSpec.of(key, spec)


def each_spec(spec: LayerSpec | tuple[LayerSpec, ...] | None) -> tuple[LayerSpec, ...]:
    """The layer specs of one entry of :meth:`Condition.specs`: none, one or a list's."""
    if spec is None:
        return ()
    return spec if isinstance(spec, tuple) else (spec,)


def controller_conditions(controllers: Iterable[str]) -> tuple[Condition, ...]:
    """One condition per vehicle controller, named after it (``vkc`` -> vehicle ``vkc``)."""
    return tuple(Condition(name, {"vehicle": name}) for name in controllers)


#: The paper's conditions: VKC, OAC and MPC, every other layer the default.
PAPER_CONDITIONS: tuple[Condition, ...] = controller_conditions(PAPER_CONTROLLERS)


def parse_condition_text(text: str) -> Condition:
    """A condition written ``NAME=KIND=SPEC[;KIND=SPEC...]`` (the ``--condition`` flag).

    Each ``KIND=SPEC`` is a layer (``SPEC`` as ``NAME[:KEY=VALUE,...]``, read by
    :func:`vpi_marl.specs.parse_spec_text`), e.g.
    ``mpc-kalman=vehicle=mpc;predictor=kalman:sigma_a=0.5``. The specs are checked when
    the experiment is resolved.

    Raises:
        ValueError: for text that does not parse (no name, no layer, an unknown or
            repeated kind, a spec that does not parse), saying what the form is.
    """
    where = f"--condition {text!r}"
    form = f"{where}: expected {CONDITION_FORM}"
    name, sep, rest = text.partition("=")
    name = name.strip()
    if not name or not sep or not rest.strip():
        raise ValueError(f"{form}; give the name and at least one KIND=SPEC")
    layers: dict[str, SpecLike] = {}
    for part in split_outside(rest, form, ";"):
        key, _, spec = part.partition("=")
        if key.strip() == CAR_FOLLOWING:
            kind, spec = CAR_FOLLOWING, spec.strip()
        else:
            kind, spec = split_kind(part, where, form)
        if kind in layers:
            raise ValueError(f"{form}; the {kind} layer is given twice")
        try:
            layers[kind] = parse_condition_entry(kind, spec, form)
        except ValueError as error:
            raise ValueError(f"{where}: {error}") from None
    return Condition(name, layers)


def parse_condition_entry(kind: str, text: str, form: str = CONDITION_FORM) -> SpecLike:
    """One ``KIND=SPEC`` of a condition's text: a spec, a vehicle list, a car-following layer.

    ``vehicle=[SPEC;SPEC...]`` is one spec per vehicle; ``car_following=none`` is none.
    ``form`` starts the message of text that does not parse.

    Raises:
        ValueError: for text that does not parse.
    """
    if kind == CAR_FOLLOWING:
        return "none" if text == "none" else parse_spec_text("vehicle", text)
    if kind == "vehicle" and text.startswith("["):
        if not text.endswith("]"):
            raise ValueError(f"{form}; vehicle = {text!r}: a list is [SPEC;SPEC...]")
        if not text[1:-1].strip():
            raise ValueError(EMPTY_VEHICLE_LIST)
        parts = split_outside(text[1:-1], form, ";")
        specs = []
        for j, part in enumerate(parts):
            try:
                specs.append(parse_spec_text("vehicle", part.strip()))
            except ValueError as error:
                raise ValueError(f"vehicle[{j}]: {error}") from None
        return specs
    return parse_spec_text(kind, text)


@dataclass(frozen=True)
class ExperimentConfig:
    """What to run. ``d_fronts`` / ``speeds`` default to the preset's grid.

    ``conditions`` are run in their order on the same pedestrians (common random
    numbers); ``layers`` are the base layers of every condition (by kind); ``overrides``
    are model parameters by name (:func:`vpi_marl.params.make_params`).
    """

    preset: str = "paper"
    episodes: int = 200
    d_fronts: tuple[float, ...] = ()
    speeds: tuple[float, ...] = ()
    conditions: tuple[Condition, ...] = PAPER_CONDITIONS
    layers: Mapping[str, SpecLike] = field(default_factory=dict)
    seed: int = 0
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def params(self) -> Params:
        """The resolved parameters (preset + overrides)."""
        return make_params(self.preset, **self.overrides)

    def names(self) -> tuple[str, ...]:
        """The conditions' names, in order."""
        return tuple(condition.name for condition in self.conditions)

    def resolved(self) -> ExperimentConfig:
        """This configuration checked, with the grid filled in and every layer named.

        Each condition of the result gives every kind's spec (the base layers folded
        in, ``layers`` empty); a preset file becomes its base preset and its parameters
        as overrides (under the configuration's own), so the stored configuration holds
        the values and not the file's name. Every condition's layers are built once here, so a layer
        that cannot be built (a missing checkpoint, a factory that raises) fails now.

        Raises:
            ValueError: for an unknown preset or parameter, a bad number of episodes or
                seed, no conditions, a bad or repeated condition name, a bad spec, a
                layer that cannot be built or takes RL actions, a base layer every
                condition replaces, or an empty or out-of-range grid.
        """
        if is_preset_file(self.preset):  # stored as what it holds: a base and overrides
            name, parameters = read_preset_file(self.preset)
            held = {**parameters, **self.overrides}
            return dataclasses.replace(self, preset=name, overrides=held).resolved()
        params = self.params()
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int):
            raise ValueError(f"episodes = {self.episodes!r}: expected an integer >= 1")
        if self.episodes < 1:
            raise ValueError(f"episodes = {self.episodes!r}: must be >= 1")
        checked_seed(self.seed, optional=False)
        if self.seed > MAX_SEED:
            raise ValueError(f"seed = {self.seed!r}: expected an integer in [0, 2**63 - 1]")
        self._check_names()
        base = self._checked_base()
        conditions = tuple(
            dataclasses.replace(condition, layers=_built(condition, base, params))
            for condition in self.conditions
        )
        # every crowd condition has a car-following entry now, the others none
        crowds = [c.name for c in conditions if CAR_FOLLOWING in c.layers]
        if crowds:
            try:
                refuse_road_params(self.overrides)
            except ValueError as error:
                raise ValueError(f"condition {crowds[0]!r}: {error}") from None
        if CAR_FOLLOWING in base and not any(CAR_FOLLOWING in c.layers for c in conditions):
            raise ValueError(
                f"base layers: {CAR_FOLLOWING} = {entry_label(base[CAR_FOLLOWING])}: no "
                "condition runs a crowd scenario, whose vehicles it would follow with"
            )
        d_fronts = tuple(float(d) for d in self.d_fronts) or params.d_front_grid
        speeds = tuple(float(s) for s in self.speeds) or params.speed_grid
        for name, values in (("d_fronts", d_fronts), ("speeds", speeds)):
            if not all(math.isfinite(v) and v >= 0.0 for v in values):
                raise ValueError(f"{name} = {values!r}: expected finite numbers >= 0")
            if len({round(v * 1000) for v in values}) != len(values):
                raise ValueError(f"{name} = {values!r}: values must differ by >= 1e-3")
        if not all(params.v_min <= s <= params.v_max and s > 0.0 for s in speeds):
            raise ValueError(
                f"speeds = {speeds!r}: must lie in [v_min, v_max] = "
                f"[{params.v_min:g}, {params.v_max:g}] m/s and be > 0 (a vehicle's "
                "efficiency is its mean speed over this desired speed)"
            )
        return dataclasses.replace(
            self, d_fronts=d_fronts, speeds=speeds, conditions=conditions, layers={}
        )

    def _check_names(self) -> None:
        if not self.conditions:
            raise ValueError("conditions is empty: give at least one condition")
        seen: dict[str, str] = {}
        for condition in self.conditions:
            name = condition.name
            if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
                raise ValueError(f"condition name {name!r}: expected {NAME_RULE}")
            if name.lower() in seen:
                raise ValueError(
                    f"condition name {name!r}: given twice ({seen[name.lower()]!r}); "
                    "condition names must be unique (ignoring case)"
                )
            seen[name.lower()] = name

    def _checked_base(self) -> dict[str, Any]:
        _check_keys(self.layers, "base layers")
        try:
            base = {kind: checked_entry(kind, spec) for kind, spec in self.layers.items()}
        except ValueError as error:
            raise ValueError(f"base layers: {error}") from None
        for kind, spec in base.items():
            if all(kind in condition.layers for condition in self.conditions):
                raise ValueError(
                    f"base layers: {kind} = {entry_label(spec)} is replaced by every "
                    f"condition's own {kind} layer ({', '.join(self.names())}); give it in a "
                    "condition instead (to run one controller: --controllers NAME)"
                )
        return base

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form of a resolved configuration, stored with the results.

        ``conditions`` maps each name, in order, to its layers by kind (every kind's
        spec once resolved); ``version`` is the package's; ``parameters`` every model
        parameter the preset and the overrides give (:func:`parameters_record`), so
        that a store cannot be resumed by a version whose preset means something else.
        """
        return {
            "version": __version__,
            "preset": self.preset,
            "episodes": self.episodes,
            "d_fronts": list(self.d_fronts),
            "speeds": list(self.speeds),
            "conditions": {condition.name: condition.config() for condition in self.conditions},
            **({"layers": _spec_configs(self.layers)} if self.layers else {}),
            "seed": self.seed,
            "overrides": dict(self.overrides),
            "parameters": parameters_record(self.params()),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ExperimentConfig:
        """Inverse of :meth:`as_dict` (a stored configuration).

        Raises:
            ValueError: for a configuration of another package version (its metrics
                may differ) or one that is not of this form.
        """
        version = data.get("version", __version__)
        if version != __version__:
            raise ValueError(
                f"the run was made with vpi_marl {version}, this is {__version__}: "
                "its metrics may differ; start a new run directory"
            )
        derived = ("version", "parameters")
        fields = {key: value for key, value in data.items() if key not in derived}
        config = cls(**config_fields(fields, "the stored configuration"))
        if "parameters" in data:
            changed = parameter_differences(data["parameters"], parameters_record(config.params()))
            if changed:
                raise ValueError(
                    f"the stored parameters differ from what preset {config.preset!r} and "
                    f"the overrides give in this version ({'; '.join(changed)}); start a new "
                    "run directory"
                )
        return config

    @classmethod
    def from_toml(cls, path: str | Path) -> ExperimentConfig:
        """The experiment of a TOML experiment file (:func:`read_experiment_file`)."""
        return cls(**read_experiment_file(path))


def _spec_configs(specs: Mapping[str, Any]) -> dict[str, Any]:
    """``specs`` by kind, JSON-ready: each :class:`LayerSpec` as users write it.

    A list stays a list (of specs as written); no car-following layer is ``"none"``.
    """
    return {kind: spec_config(spec) for kind, spec in specs.items()}


def spec_config(spec: Any) -> Any:
    """One entry of :meth:`Condition.specs` (or a spec as given) as users write it."""
    if isinstance(spec, LayerSpec):
        return spec.as_config()
    if isinstance(spec, list | tuple):
        return [spec_config(one) for one in spec]
    return "none" if spec is None else spec


def _built(condition: Condition, base: Mapping[str, LayerSpec], params: Params) -> dict[str, Any]:
    """``condition``'s every spec (:meth:`Condition.specs`), its layers built once to check them.

    A crowd condition gets :data:`CAR_FOLLOWING` (:data:`DEFAULT_CAR_FOLLOWING` unless
    given), so that the stored configuration names it.
    """
    specs = condition.specs(base)
    built: dict[str, Any] = {}
    for key, entry in specs.items():
        for j, spec in enumerate(each_spec(entry)):
            try:
                layer = spec.build(params)
            except Exception as error:  # any failure of a plugin's factory: say whose
                what = describe_layer(spec.kind, spec.label, spec.type)
                if isinstance(entry, tuple) or key == CAR_FOLLOWING:
                    what = f"{key}[{j}] = {what}" if isinstance(entry, tuple) else f"{key} = {what}"
                raise ValueError(
                    f"condition {condition.name!r}: {what} could not be built: "
                    f"{type(error).__name__}: {error}"
                ) from error
            built.setdefault(key, layer)
    scenario = built["scenario"]
    missing = [key for key in GRID_OPTIONS if key not in scenario.option_keys]
    if missing:
        raise ValueError(
            f"condition {condition.name!r}: scenario {specs['scenario'].label!r} does not "
            f"take the option(s) {missing}: the experiment fixes d_front,0 and the speed of "
            "each grid cell, so its scenario must take both (the Euro NCAP tests run with "
            "vpi-marl ncap)"
        )
    if is_crowd(scenario):
        specs.setdefault(CAR_FOLLOWING, car_following_spec(DEFAULT_CAR_FOLLOWING))
        check_crowd_condition(condition.name, specs, params, scenario)
        return specs
    if CAR_FOLLOWING in specs and CAR_FOLLOWING not in condition.layers:
        del specs[CAR_FOLLOWING]  # a base layer: for the crowd conditions only
    for key, what in (
        ("vehicle", "a list of vehicle layers"),
        (CAR_FOLLOWING, "a car-following layer"),
    ):
        if key in specs and (key == CAR_FOLLOWING or isinstance(specs[key], tuple)):
            raise ValueError(
                f"condition {condition.name!r}: {key} = {entry_label(specs[key])}: {what} is for "
                f"crowd scenarios; scenario {specs['scenario'].label!r} has one vehicle"
            )
    try:
        layers = Layers({k: specs[k] for k in KIND_NAMES}, {k: built[k] for k in KIND_NAMES})
    except ValueError as error:  # a layer for crowds only
        raise ValueError(f"condition {condition.name!r}: {error}") from None
    layers.refuse_learned(
        f"condition {condition.name!r}: ",
        "the experiment needs layers that do not (a trained policy runs as "
        "{'type': 'policy', 'checkpoint': PATH})",
    )
    return specs


def entry_label(entry: LayerSpec | tuple[LayerSpec, ...] | None) -> str:
    """An entry of :meth:`Condition.specs` in one word (a list's in brackets)."""
    if isinstance(entry, tuple):
        return "[" + ", ".join(spec.label for spec in entry) + "]"
    return "none" if entry is None else repr(entry.label)


def config_fields(data: Mapping[str, Any], source: str) -> dict[str, Any]:
    """:class:`ExperimentConfig` keyword arguments from a file's or the store's mapping.

    The keys are :data:`FILE_KEYS`, each optional: ``preset`` (text), ``episodes`` and
    ``seed`` (integers), ``d_fronts`` and ``speeds`` (lists of numbers [m], [m/s]),
    ``overrides`` (parameters by name), ``layers`` (base layer specs by kind) and
    ``conditions`` (name -> layer specs by kind, in order). ``source`` names the
    mapping in error messages.

    Raises:
        ValueError: for an unknown key or a value of the wrong form.
    """
    unknown = sorted(set(data) - set(FILE_KEYS))
    if unknown:
        raise ValueError(f"{source}: {unknown_names('key', unknown, FILE_KEYS)}")
    fields: dict[str, Any] = {}
    for key, value in data.items():
        where = f"{source}: {key} = {value!r}"
        if key == "preset":
            if not isinstance(value, str):
                raise ValueError(f"{where}: expected the name of a preset")
            fields[key] = value
        elif key in ("episodes", "seed"):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{where}: expected an integer")
            fields[key] = value
        elif key in ("d_fronts", "speeds"):
            if not isinstance(value, Sequence) or isinstance(value, str):
                raise ValueError(f"{where}: expected a list of numbers")
            if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
                raise ValueError(f"{where}: expected a list of numbers")
            if not value:
                raise ValueError(
                    f"{where}: expected at least one number (leave it out for the preset's grid)"
                )
            fields[key] = tuple(float(v) for v in value)
        elif key in ("overrides", "layers"):
            if not isinstance(value, Mapping):
                what = "parameters by name" if key == "overrides" else "layer specs by kind"
                raise ValueError(f"{where}: expected a table of {what}")
            if key == "overrides":
                _check_overrides(value, source)
            fields[key] = dict(value)
        else:  # conditions
            if not isinstance(value, Mapping):
                raise ValueError(
                    f"{where}: expected a table of conditions, each a table of layer specs "
                    'by kind (e.g. conditions.vkc = {vehicle = "vkc"})'
                )
            if not value:
                raise ValueError(
                    f"{where}: no conditions; give at least one, each a table of layer "
                    'specs by kind (e.g. conditions.vkc = {vehicle = "vkc"})'
                )
            conditions = []
            for name, layers in value.items():
                if not isinstance(layers, Mapping):
                    raise ValueError(
                        f"{source}: conditions.{name} = {layers!r}: expected a table of layer "
                        'specs by kind (e.g. vehicle = "mpc")'
                    )
                conditions.append(Condition(str(name), dict(layers)))
            fields[key] = tuple(conditions)
    return fields


def _check_overrides(overrides: Mapping[str, Any], source: str) -> None:
    """Each override's name and value alone (ValueError naming ``source``)."""
    unknown = sorted(set(overrides) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(f"{source}: overrides: {unknown_names('parameter', unknown, PARAM_NAMES)}")
    for name, value in overrides.items():
        try:
            Params.check_value(name, value)
        except ValueError as error:
            raise ValueError(f"{source}: overrides.{error}") from None


def read_experiment_file(path: str | Path) -> dict[str, Any]:
    """The :class:`ExperimentConfig` keyword arguments a TOML experiment file gives.

    The file's keys are :data:`FILE_KEYS` (see :func:`config_fields` and
    docs/experiments.md for an example); the ones it leaves out are not in the result.

    Raises:
        ValueError: for a missing file, text that is not TOML, or content that is not
            an experiment.
    """
    source = Path(path)
    try:
        text = source.read_text()
    except OSError as error:
        raise ValueError(f"experiment file {str(source)!r}: {error.strerror or error}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"experiment file {str(source)!r}: not valid TOML ({error})") from None
    return config_fields(data, f"experiment file {str(source)!r}")


def parameters_record(params: Params) -> dict[str, Any]:
    """Every parameter of ``params`` by name, JSON-ready (tuples as lists)."""
    return {
        name: list(value) if isinstance(value, tuple) else value
        for name, value in dataclasses.asdict(params).items()
    }


def parameter_differences(stored: Any, requested: Mapping[str, Any]) -> list[str]:
    """``"k_i: stored 0.2, requested 0.1"`` for each parameter that differs."""
    if not isinstance(stored, Mapping):
        return [
            "parameters: not recorded (written before vpi_marl recorded them; a preset may "
            "mean something else now)"
        ]
    return [
        f"{name}: stored {stored.get(name)!r}, requested {requested.get(name)!r}"
        for name in sorted(stored.keys() | requested.keys())
        if stored.get(name) != requested.get(name)
    ]


def stored_parameters(config: Mapping[str, Any]) -> dict[str, Any]:
    """The parameters a stored run used on top of its preset: all of them, or its overrides.

    All of them where the store records them, so that the run's episodes can be
    simulated again whatever its preset means now; else (older stores) the overrides.
    """
    recorded = config.get("parameters")
    return dict(recorded) if isinstance(recorded, Mapping) else dict(config.get("overrides") or {})


def stored_conditions(config: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Each condition's layers (kind -> spec) as a stored configuration records them.

    A store of this version records them (``conditions``; one written before the
    scenario kind existed gets the paper's crossing). A 0.1.0 store recorded its
    ``controllers``, its ``predictor`` and its ``learned`` conditions (trained
    policies); their layers are mapped to this form: the controller (or the policies)
    with the predictor, every other kind as 0.1.0 ran it (:data:`LEGACY_LAYERS`). An
    empty configuration records nothing.
    """
    if "conditions" in config:
        return {
            str(name): {**dict(layers), "scenario": dict(layers).get("scenario", LEGACY_SCENARIO)}
            for name, layers in dict(config["conditions"]).items()
        }
    predictor = config.get("predictor", LEGACY_LAYERS["predictor"])
    out = {
        str(name): {**LEGACY_LAYERS, "vehicle": name, "predictor": predictor}
        for name in config.get("controllers", ())
    }
    for name, spec in dict(config.get("learned") or {}).items():
        layers: dict[str, Any] = {**LEGACY_LAYERS, "predictor": predictor}
        layers["vehicle"] = spec.get("vehicle", LEGACY_LAYERS["vehicle"])
        for role in ("vehicle", "pedestrian"):
            if spec.get(f"{role}_policy"):
                layers[role] = {"type": "policy", "checkpoint": spec[f"{role}_policy"]}
        out[str(name)] = layers
    return out


def spec_type(spec: Any) -> str:
    """The registered name of a stored spec (a name or ``{"type": name, ...}``).

    A list's (one spec per vehicle) is the name they share, else the list's label.
    """
    if isinstance(spec, list | tuple):
        names = {spec_type(one) for one in spec}
        return names.pop() if len(names) == 1 else spec_label(spec)
    return str(spec.get("type")) if isinstance(spec, Mapping) else str(spec)


def condition_label(name: str) -> str:
    """The name shown in figures and tables: the paper's controllers in capitals."""
    return name.upper() if name.lower() in PAPER_CONTROLLERS else name


def order_conditions(names: Iterable[str], order: Sequence[str] = ()) -> list[str]:
    """``names`` without repeats: ``order``'s first, then the paper's controllers, the rest.

    The paper's controllers (matched ignoring case) come in the paper's order, the rest
    sorted.
    """
    unique = set(names)
    first = [name for name in dict.fromkeys(order) if name in unique]
    rest = unique - set(first)
    known = [n for c in PAPER_CONTROLLERS for n in sorted(rest) if n.lower() == c]
    return first + known + sorted(rest - set(known))


def config_json(value: Any) -> str:
    """``value`` as canonical JSON (sorted keys), to compare or key configurations."""
    return json.dumps(value, sort_keys=True, default=str)
