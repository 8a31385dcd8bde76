"""Typed settings with units, documentation and range checks: the model's and each layer's.

A settings class is a frozen dataclass deriving from :class:`Settings` whose fields are
declared with :func:`setting`; every value is checked when the object is built, against
the field's type and range, with a message that names the setting, the value and what
is allowed. :class:`vpi_marl.params.Params` is one; a plugin declares its layer's own
and registers it with the factory (``register(name, factory, settings=MySettings)``)::

    @dataclass(frozen=True)
    class KalmanSettings(Settings):
        sigma_a: float = setting(1.0, "m/s^2", "white-noise acceleration std", gt=0.0)

Supported field types: ``bool``, ``int``, ``float``, ``str`` (with ``choices`` for an
enumeration), ``tuple[float, ...]`` and any of them ``| None``. An ``int`` given for a
``float`` field is stored as a float. :func:`check_declaration` refuses a class with
another field type or a default its own field refuses. A setting declared with
:data:`REQUIRED` as its default has no default: it must be given (a trained policy's
checkpoint, say).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import math
import numbers
import operator
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar, TypeVar

S = TypeVar("S", bound="Settings")


class _Required:
    """The default of a setting that must be given."""

    def __repr__(self) -> str:
        return "REQUIRED"


#: The default of a setting that has none: building the settings without it fails.
REQUIRED: Any = _Required()


def setting(
    default: Any,
    unit: str,
    doc: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[Any, ...] | None = None,
    min_length: int | None = None,
) -> Any:
    """A dataclass field with its unit, one-line description and allowed range.

    The bounds apply to a number, or to each element of a list setting;
    ``min_length`` is the fewest elements a list setting may have.
    """
    return dataclasses.field(
        default=default,
        metadata={
            "unit": unit,
            "doc": doc,
            "gt": gt,
            "ge": ge,
            "lt": lt,
            "le": le,
            "choices": choices,
            "min_length": min_length,
        },
    )


def check_episodes(episodes: int) -> None:
    """Raise ValueError, naming ``episodes``, unless it is an integer >= 1."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes = {episodes!r}: expected an integer >= 1")


def unknown_names(
    what: str, unknown: Sequence[str], valid: Sequence[str], listing: str | None = None
) -> str:
    """``unknown {what}(s) [...] ('x': did you mean 'y'?); valid {what}s: ...``.

    ``listing`` replaces the plain list of ``valid`` names (with units, say).
    """
    hints = {n: difflib.get_close_matches(n, valid, n=1) for n in unknown}
    hint = "; ".join(f"{n!r}: did you mean {h[0]!r}?" for n, h in hints.items() if h)
    shown = listing if listing is not None else ", ".join(valid)
    return (
        f"unknown {what}(s) {sorted(unknown)}{' (' + hint + ')' if hint else ''}; "
        f"valid {what}s: {shown or 'none'}"
    )


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@functools.cache
def _field_types(cls: type) -> dict[str, tuple[Any, bool]]:
    """Each field's declared type and whether None is allowed (annotations resolved once)."""
    out = {}
    for name, hint in typing.get_type_hints(cls).items():
        optional = False
        if typing.get_origin(hint) in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(hint) if a is not type(None)]
            optional = len(args) < len(typing.get_args(hint))
            hint = args[0] if len(args) == 1 else hint
        out[name] = (hint, optional)
    return out


#: The field types a settings class may declare, each also ``| None``.
SUPPORTED_TYPES: tuple[Any, ...] = (bool, int, float, str, tuple[float, ...])


def check_declaration(cls: type) -> None:
    """Raise TypeError for a field of an unsupported type, or a default its field refuses.

    For the host to refuse a plugin's settings class when it is registered.
    """
    for f in dataclasses.fields(cls):
        kind, _ = _field_types(cls)[f.name]
        if kind not in SUPPORTED_TYPES:
            shown = kind.__name__ if isinstance(kind, type) else str(kind)
            raise TypeError(
                f"field {f.name!r}: type {shown} is not supported; supported: bool, int, "
                "float, str, tuple[float, ...], each also | None"
            )
        if f.default is REQUIRED:
            continue
        try:
            _check(cls, f, f.default)
        except ValueError as error:
            raise TypeError(
                f"field {f.name!r}: the default {f.default!r} is not allowed by the field "
                f"({error}); allowed: {allowed(cls, f)}"
            ) from None


def allowed(cls: type, f: dataclasses.Field[Any]) -> str:
    """The values field ``f`` of settings class ``cls`` allows, in words."""
    meta = f.metadata
    kind, optional = _field_types(cls)[f.name]
    none = ", or None" if optional else ""
    if meta.get("choices") is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"]) + none
    if kind is bool:
        return "True or False" + none
    if kind is str:
        return "text" + none
    bounds = [f"{op} {meta[key]:g}" for key, op in _BOUNDS if meta.get(key) is not None]
    if typing.get_origin(kind) is tuple:
        count = meta.get("min_length")
        text = "a list of finite numbers"
        if count:
            text = (
                "a non-empty list of finite numbers"
                if count == 1
                else f"a list of at least {count} finite numbers"
            )
        return " ".join([text, *(["each", ", ".join(bounds)] if bounds else [])]) + none
    return ", ".join(["an integer" if kind is int else "a finite number", *bounds]) + none


def _check(cls: type, f: dataclasses.Field[Any], value: Any) -> Any:
    """``value`` checked against field ``f`` (ValueError otherwise), as it is stored."""
    name, meta = f.name, f.metadata
    kind, optional = _field_types(cls)[name]
    if value is REQUIRED:
        raise ValueError(f"{name} is required: {meta['doc']} ({allowed(cls, f)})")
    if value is None and optional:
        return None
    choices = meta.get("choices")
    if choices is not None:
        if value not in choices or isinstance(value, bool) is not (kind is bool):
            raise ValueError(f"{name} = {value!r}: expected one of {list(choices)}")
        return choices[choices.index(value)]  # the choice itself: 2 for 2.0
    if kind is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{name} = {value!r}: expected True or False")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ValueError(f"{name} = {value!r}: expected text (a string)")
        return value
    if typing.get_origin(kind) is tuple:
        if getattr(value, "ndim", None) == 1 and hasattr(value, "tolist"):  # a numpy array
            value = value.tolist()
        if not isinstance(value, list | tuple):
            raise ValueError(
                f"{name} = {value!r}: expected a list or tuple of numbers (or a 1-D array)"
            )
        count = meta.get("min_length")
        if count and len(value) < count:
            wanted = "one value" if count == 1 else f"{count} values"
            raise ValueError(f"{name} = {value!r}: expected at least {wanted}")
        try:
            return tuple(_number(meta, float, element) for element in value)
        except ValueError as error:
            raise ValueError(f"{name} = {value!r}: element {error}") from None
    if kind is int and (not isinstance(value, numbers.Integral) or isinstance(value, bool)):
        raise ValueError(f"{name} = {value!r}: expected an integer")
    try:
        return _number(meta, kind, value)
    except ValueError as error:
        raise ValueError(f"{name} = {error}") from None


def _number(meta: Mapping[str, Any], kind: type, value: Any) -> Any:
    """``value`` as a ``kind`` (int or float) within the bounds in ``meta``.

    Raises:
        ValueError: ``"<value>: <what is wrong> [<unit>]"``, for the caller to prefix.
    """
    unit = meta["unit"]
    if not _is_real(value) or not math.isfinite(value):
        raise ValueError(f"{value!r}: expected a finite number [{unit}]")
    number = int(value) if kind is int else float(value)
    for key, op in _BOUNDS:
        bound = meta.get(key)
        if bound is not None and not _COMPARE[op](number, bound):
            raise ValueError(f"{value!r}: must be {op} {bound:g} [{unit}]")
    return number


_BOUNDS = (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))
_COMPARE: dict[str, Callable[[float, float], bool]] = {
    ">": operator.gt,
    ">=": operator.ge,
    "<": operator.lt,
    "<=": operator.le,
}


@dataclasses.dataclass(frozen=True)
class Settings:
    """Base class of settings dataclasses: every field is checked on construction.

    Raises:
        ValueError: for a value of the wrong type or outside its range, naming the
            setting, the value and what is allowed.
    """

    #: What error messages call a setting of this class (``"setting"``, ``"parameter"``).
    WHAT: ClassVar[str] = "setting"

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = _check(type(self), f, getattr(self, f.name))
            if value is not getattr(self, f.name):
                object.__setattr__(self, f.name, value)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Every setting's name, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def required(cls) -> tuple[str, ...]:
        """The settings that have no default and must be given."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.default is REQUIRED)

    @classmethod
    def describe(cls) -> list[tuple[str, Any, str, str, str]]:
        """Rows ``(name, default, unit, allowed, description)``, for docs and the CLI."""
        return [
            (f.name, f.default, f.metadata["unit"], allowed(cls, f), f.metadata["doc"])
            for f in dataclasses.fields(cls)
        ]

    @classmethod
    def unknown_names_error(cls, unknown: list[str], owner: str) -> ValueError:
        """The error for ``unknown`` names: close matches, and every valid name."""
        listed = ", ".join(f"{n} [{u}] (default {d!r})" for n, d, u, _, _ in cls.describe())
        prefix = f"{owner}: " if owner else ""
        return ValueError(prefix + unknown_names(cls.WHAT, unknown, cls.names(), listed))

    @classmethod
    def from_mapping(cls: type[S], values: Mapping[str, Any], owner: str = "") -> S:
        """An instance from ``{name: value}``; ``owner`` prefixes every error message.

        Raises:
            ValueError: for an unknown name (the message lists the valid ones with
                their units and defaults), a wrong type or an out-of-range value.
        """
        unknown = sorted(set(values) - set(cls.names()))
        if unknown:
            raise cls.unknown_names_error(unknown, owner)
        try:
            return cls(**values)
        except ValueError as error:
            raise ValueError(f"{owner}: {error}" if owner else str(error)) from None

    @classmethod
    def check_value(cls, name: str, value: Any) -> Any:
        """``value`` checked for setting ``name`` alone, as it is stored.

        The checks between settings (one below another, say) are left to construction.

        Raises:
            ValueError: for an unknown name, a wrong type or an out-of-range value.
        """
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if name not in fields:
            raise cls.unknown_names_error([name], "")
        return _check(cls, fields[name], value)

    @classmethod
    def parse_value(cls, name: str, text: str) -> Any:
        """A value of setting ``name`` given as command-line text.

        Text settings take the text as it is (``null`` is None where None is allowed);
        a switch takes ``true`` or ``false`` in any case (``True``, as Python writes it);
        the others read it as JSON (``2.5``, ``[2, 10]``), keeping the text where it is
        not JSON, for the range check to report.
        """
        fields: type = cls  # a plain type for the cached lookup (mypy: Hashable)
        kind, optional = _field_types(fields)[name] if name in cls.names() else (None, False)
        if kind is str:
            return None if optional and text.strip() == "null" else text
        if kind is bool and text.strip().lower() in ("true", "false"):
            return text.strip().lower() == "true"
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return text
