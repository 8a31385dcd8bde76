"""Layer specs: which registered layer to build, with which of its settings.

Everywhere a layer is chosen (the envs, :func:`vpi_marl.run_episode`, the experiment,
the command line) a spec is either a registered name, ``"kalman"``, or a mapping with
the name under ``"type"`` and the layer's settings beside it, ``{"type": "kalman",
"sigma_a": 0.5}`` (highway-env's convention, resolved through the registry). The
settings are checked against the class the layer registered (:mod:`vpi_marl.settings`)
when the spec is made, so a bad spec fails before anything runs. On the command line a
spec is written ``NAME[:KEY=VALUE,...]`` (:func:`parse_spec_text`).
"""

from __future__ import annotations

import functools
import inspect
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vpi_marl import registry
from vpi_marl.kinds import KIND, KIND_NAMES
from vpi_marl.params import PARAM_NAMES, Params
from vpi_marl.settings import Settings, unknown_names

#: A spec as users write it: a registered name or ``{"type": name, **settings}``.
SpecLike = Any


@dataclass(frozen=True)
class LayerSpec:
    """A checked spec: the layer's kind, registered name and settings as given.

    numpy scalars and arrays given are kept as Python numbers and lists.
    """

    kind: str
    type: str
    #: The settings given, as ``(name, value)`` pairs (defaults fill the rest).
    given: tuple[tuple[str, Any], ...] = ()

    @classmethod
    def of(cls, kind: str, spec: SpecLike) -> LayerSpec:
        """Check ``spec`` (a name, a mapping or a :class:`LayerSpec`) for ``kind``.

        Raises:
            ValueError: for an unknown kind, a spec of the wrong form, an unregistered
                name, or settings the layer does not have, of the wrong type or out of
                range; the message names the kind, the layer and what is allowed.
        """
        if kind not in KIND:
            raise ValueError(f"layer kind = {kind!r}: expected one of {list(KIND_NAMES)}")
        if isinstance(spec, LayerSpec):
            if spec.kind != kind:
                raise ValueError(f"{kind} = {spec!r}: a spec of kind {spec.kind!r}")
            return spec
        if isinstance(spec, str):
            name, given = spec, {}
        elif isinstance(spec, Mapping):
            given = dict(spec)
            name = given.pop("type", None)
            if not isinstance(name, str):
                raise ValueError(
                    f"{kind} = {spec!r}: a spec mapping needs 'type', the registered name "
                    f"(e.g. {{'type': {KIND[kind].default!r}}})"
                )
        else:
            raise ValueError(
                f"{kind} = {spec!r}: expected a registered name or {{'type': name, **settings}}"
            )
        out = cls(kind, name, tuple(sorted((k, _plain(v)) for k, v in given.items())))
        out.settings()  # checks the name and the settings now
        return out

    @property
    def entry(self) -> registry.LayerEntry:
        """The registry entry of this spec's layer."""
        return registry.resolve(self.kind, self.type)

    def settings(self, entry: registry.LayerEntry | None = None) -> Settings | None:
        """The layer's settings object (defaults filled in); None if it has none.

        ``entry`` is this spec's registry entry, when the caller has it at hand.

        Raises:
            ValueError: as :meth:`of`.
        """
        entry = self.entry if entry is None else entry
        owner = f"{self.kind} {self.type!r}"
        if entry.settings is None:
            if self.given:
                names = [name for name, _ in self.given]
                raise ValueError(f"{owner} takes no settings; got {names}")
            return None
        return entry.settings.from_mapping(dict(self.given), owner)

    def build(self, params: Params) -> Any:
        """Build the layer with ``params`` and this spec's settings."""
        entry = self.entry
        return entry.build(params, self.settings(entry))

    @property
    def label(self) -> str:
        """The spec in one word: ``kalman``, or ``kalman(sigma_a=0.5)`` with settings."""
        return spec_label(self.as_config())

    def as_config(self) -> str | dict[str, Any]:
        """The spec as users write it (JSON-ready): the name, or the mapping form."""
        if not self.given:
            return self.type
        return {"type": self.type, **dict(self.given)}


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays as Python numbers and lists (labels, JSON)."""
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    if isinstance(value, list):
        return [_plain(element) for element in value]
    if isinstance(value, tuple):
        return tuple(_plain(element) for element in value)
    return value


def spec_label(spec: str | Mapping[str, Any] | Sequence[Any]) -> str:
    """A spec as given or stored, in one word: ``kalman``, or ``kalman(sigma_a=0.5)``.

    Settings in name order; a list of specs (one per vehicle of a crowd) in brackets,
    ``[oac, idm]``. The name need not be registered (a store's old spec).
    """
    if isinstance(spec, list | tuple):
        return "[" + ", ".join(spec_label(one) for one in spec) + "]"
    if isinstance(spec, Mapping):
        settings = ", ".join(f"{k}={v!r}" for k, v in sorted(spec.items()) if k != "type")
        return f"{spec.get('type')}({settings})" if settings else str(spec.get("type"))
    return str(spec)


def spec_text(spec: str | Mapping[str, Any]) -> str:
    """A spec as the command line writes it, ``NAME[:KEY=VALUE,...]``.

    :func:`parse_spec_text` reads it back: text as it is unless it needs quotes, the
    rest as JSON.
    """
    if not isinstance(spec, Mapping):
        return str(spec)

    def value_text(value: Any) -> str:
        plain = (
            value and value == value.strip() and value != "null"
            if isinstance(value, str)
            else False
        )
        if plain and not any(c in value for c in ',"[]{}\\'):
            return str(value)
        return json.dumps(value)

    pairs = ",".join(f"{k}={value_text(v)}" for k, v in sorted(spec.items()) if k != "type")
    return f"{spec.get('type')}:{pairs}" if pairs else str(spec.get("type"))


def layer_specs(**specs: SpecLike) -> dict[str, LayerSpec]:
    """Every kind's checked spec: ``specs`` by kind, the defaults for the rest.

    Raises:
        ValueError: for an unknown kind (listing the kinds) or a bad spec.
    """
    unknown = sorted(set(specs) - set(KIND_NAMES))
    if unknown:
        raise ValueError(f"unknown layer kind(s) {unknown}; valid kinds: {list(KIND_NAMES)}")
    return {name: LayerSpec.of(name, specs.get(name, KIND[name].default)) for name in KIND_NAMES}


@functools.cache
def own_arguments(function: Callable[..., Any]) -> tuple[str, ...]:
    """The named keyword arguments of ``function`` (not ``self``, not ``**kwargs``)."""
    return tuple(
        name
        for name, parameter in inspect.signature(function).parameters.items()
        if name != "self" and parameter.kind is not inspect.Parameter.VAR_KEYWORD
    )


def split_layer_kwargs(
    kwargs: Mapping[str, Any], arguments: Sequence[str] = ()
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``kwargs`` split into layer specs (keys that are kinds) and model parameters.

    ``arguments`` are the caller's own keyword arguments, suggested for a misspelt key.

    Raises:
        ValueError: for a key that is neither, with a close match among all three and
            every valid key.
    """
    layers = {key: value for key, value in kwargs.items() if key in KIND}
    rest = {key: value for key, value in kwargs.items() if key not in KIND}
    unknown = sorted(set(rest) - set(PARAM_NAMES))
    if unknown:
        own = f"{', '.join(arguments)}, " if arguments else ""
        listing = (
            f"{own}the layer kinds {', '.join(KIND_NAMES)} and the model parameters "
            f"{', '.join(PARAM_NAMES)}"
        )
        valid = (*arguments, *KIND_NAMES, *PARAM_NAMES)
        raise ValueError(unknown_names("keyword argument", unknown, valid, listing))
    return layers, rest


def parse_spec_text(kind: str, text: str) -> str | dict[str, Any]:
    """A spec written ``NAME[:KEY=VALUE,...]`` as a name or a mapping.

    Values are read by the layer's settings class (:meth:`Settings.parse_value`: text
    settings as they are, the others as JSON); a comma inside brackets or double quotes
    belongs to its value (``grid=[1, 2],gain=3``), and a double-quoted value is read as
    a JSON string (``checkpoint="runs/a,b.pt"`` is ``runs/a,b.pt``). The spec is not
    checked here; pass the result to :meth:`LayerSpec.of`.

    Raises:
        ValueError: for text that does not parse (no name, a pair without ``=``, an
            empty or repeated key, an open quote or bracket), saying what the form is.
    """
    form = f"{kind} = {text!r}: expected NAME[:KEY=VALUE,...] (e.g. kalman:sigma_a=0.5)"
    name, sep, rest = text.partition(":")
    name = name.strip()
    if not name:
        raise ValueError(form)
    if not sep:
        return name
    entry = registry.resolve(kind, name)
    settings: dict[str, Any] = {}
    for pair in split_outside(rest, form):
        key, eq, raw = pair.partition("=")
        key = key.strip()
        if not eq or not key:
            raise ValueError(f"{form}; {pair.strip()!r} is not KEY=VALUE")
        if key in settings:
            raise ValueError(f"{form}; {key!r} is given twice")
        settings[key] = _setting_value(entry.settings, key, raw.strip(), form)
    return {"type": name, **settings}


def split_outside(text: str, form: str, separator: str = ",") -> list[str]:
    """``text`` split at each ``separator`` outside brackets and double quotes.

    ``g=[1, 2],k=3`` splits at the second comma only.

    Raises:
        ValueError: ``"{form}; ..."`` for an unclosed double quote or unbalanced brackets.
    """
    pairs, start, depth, quoted, escaped = [], 0, 0, False, False
    for i, char in enumerate(text):
        if quoted:  # JSON string rules: a backslash escapes the next character
            quoted = escaped or char != '"'
            escaped = not escaped and char == "\\"
        elif char == '"':
            quoted = True
        elif char in "[{":
            depth += 1
        elif char in "]}":
            depth -= 1
            if depth < 0:
                raise ValueError(f"{form}; {text!r} closes a bracket it did not open")
        elif char == separator and depth == 0:
            pairs.append(text[start:i])
            start = i + 1
    if quoted or depth:
        what = "a double quote" if quoted else "a bracket"
        raise ValueError(f"{form}; {text!r} leaves {what} open")
    pairs.append(text[start:])
    return pairs


def _setting_value(settings: type[Settings] | None, key: str, text: str, form: str) -> Any:
    """A setting's value from its text: a double-quoted one as the JSON string it is.

    Raises:
        ValueError: ``"{form}; ..."`` for a double-quoted value that is not a JSON string.
    """
    if text.startswith('"'):
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = None
        if not isinstance(value, str):
            raise ValueError(
                f"{form}; {key} = {text}: a double-quoted value must be one JSON string "
                '(write \\\\ for a backslash, \\" for a quote)'
            )
        return value
    return settings.parse_value(key, text) if settings else text


def split_kind(text: str, where: str, form: str) -> tuple[str, str]:
    """``KIND=SPEC`` as ``(kind, spec text)``, the kind checked.

    Raises:
        ValueError: ``"{form}; '...' is not KIND=SPEC"``, or ``"{where}: unknown kind
            '...'"`` with a close match and the kinds.
    """
    kind, sep, spec = text.partition("=")
    kind = kind.strip()
    if not sep or not kind:
        raise ValueError(
            f"{form}; {text.strip()!r} is not KIND=SPEC; kinds: {', '.join(KIND_NAMES)}"
        )
    if kind not in KIND:
        raise ValueError(f"{where}: {unknown_names('kind', [kind], KIND_NAMES)}")
    return kind, spec.strip()


def parse_layer_text(text: str) -> tuple[str, str | dict[str, Any]]:
    """``KIND=NAME[:KEY=VALUE,...]`` (the ``--layer`` flag) as ``(kind, spec)``.

    Raises:
        ValueError: for an unknown kind or text that does not parse.
    """
    where = f"--layer {text!r}"
    form = f"{where}: expected KIND=NAME[:KEY=VALUE,...] (e.g. predictor=kalman:sigma_a=0.5)"
    kind, spec = split_kind(text, where, form)
    return kind, parse_spec_text(kind, spec)
