"""Checks of what a plugin layer returns each step: a command, a force, a prediction.

Both engines check the per-step outputs of every layer that is not a built-in one
(:meth:`vpi_marl.simulation.Layers.built_in`): a wrong type, a wrong shape or a NaN is
refused with a ``ValueError`` naming the layer (and, in the batched engine, the row),
before anything moves. The built-in layers' outputs are finite for the finite inputs the
core gives them, so their steps pay nothing for the checks.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from typing import Any

import numpy as np

#: Units of the checked outputs, for the messages.
COMMAND_UNIT, FORCE_UNIT = "m/s^2", "N"


def checked_number(label: str, value: Any, unit: str) -> float:
    """``value`` as a float, or ValueError: ``{label} returned ...; expected a finite number``."""
    if (
        isinstance(value, numbers.Real)
        and not isinstance(value, bool | np.bool_)
        and math.isfinite(value)
    ):
        return float(value)
    raise ValueError(f"{label} returned {describe(value)}; expected a finite number [{unit}]")


def checked_command(label: str, u: Any) -> float:
    """A vehicle controller's command u, checked (:func:`checked_number`)."""
    return checked_number(label, u, COMMAND_UNIT)


def checked_force(label: str, force: Any) -> tuple[float, float]:
    """A pedestrian model's force ``(fx, fy)``, checked (:func:`checked_number`)."""
    fx, fy = _pair(label, force, "finite numbers")
    return checked_number(label, fx, FORCE_UNIT), checked_number(label, fy, FORCE_UNIT)


def checked_commands(label: str, u: Any, shape: tuple[int, ...]) -> np.ndarray:
    """A batched controller's commands u, checked (:func:`check_array`)."""
    check_array(label, u, shape, COMMAND_UNIT, rows=True)
    commands: np.ndarray = u
    return commands


def checked_forces(label: str, force: Any, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """A batched pedestrian model's forces ``(fx, fy)``, checked (:func:`check_array`)."""
    fx, fy = _pair(label, force, f"float arrays of shape {shape}")
    check_array(label, fx, shape, FORCE_UNIT, rows=True)
    check_array(label, fy, shape, FORCE_UNIT, rows=True)
    return fx, fy


def _pair(label: str, force: Any, what: str) -> tuple[Any, Any]:
    try:
        fx, fy = force
    except (TypeError, ValueError):
        raise ValueError(
            f"{label} returned {describe(force)}; expected a pair (fx, fy) of {what} [{FORCE_UNIT}]"
        ) from None
    return fx, fy


def check_array(
    label: str, value: Any, shape: tuple[int, ...], unit: str = "", rows: bool = False
) -> None:
    """Raise ValueError unless ``value`` is a float array of ``shape`` with a finite sum.

    One reduction instead of ``isfinite().all()``: the sum is finite unless a value is
    NaN or infinite, or the values are absurdly large (> 1e300), as wrong here.
    ``rows``: the first axis is the batched engine's rows, and the message names the
    first row with a non-finite value.
    """
    if (
        type(value) is not np.ndarray
        or value.shape != shape
        or value.dtype.kind != "f"
        or not math.isfinite(np.add.reduce(value, None))
    ):
        described = describe(value)
        if rows and isinstance(value, np.ndarray) and value.ndim and value.dtype.kind == "f":
            bad = ~np.isfinite(value.reshape(len(value), -1)).all(axis=1)
            if bad.any():
                described += f" (the first in row {int(bad.argmax())})"
        unit = f" [{unit}]" if unit else ""
        raise ValueError(
            f"{label} returned {described}; expected a finite float array of shape {shape}{unit}"
        )


def describe(value: Any) -> str:
    """``value`` for a message: its type and value, or an array's dtype, shape and values."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            values = "values"
        elif not np.isfinite(value).all():
            values = "non-finite values"
        elif value.dtype.kind == "f" and value.size and np.abs(value).max() > 1e300:
            values = "values beyond 1e300"
        else:
            values = "finite values"
        return f"a {value.dtype} array of shape {value.shape} with {values}"
    return f"{type(value).__name__} {value!r:.60}"


class Checked:
    """A layer's per-step method whose output is checked: called as the method is.

    ``Checked(layer, "command", checked_command, label)(percept)`` is
    ``checked_command(label, layer.command(percept))``.
    """

    def __init__(
        self, layer: Any, method: str, check: Callable[[str, Any], Any], label: str
    ) -> None:
        self.layer = layer
        self.method = getattr(layer, method)
        self.check, self.label = check, label

    def __call__(self, *args: Any) -> Any:
        """The method's output for ``args``, checked."""
        return self.check(self.label, self.method(*args))
