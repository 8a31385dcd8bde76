"""An agent's action: its space, the checks, and the hand-over to its learned layers.

A role is an agent when any of its layers takes actions
(:class:`~vpi_marl.protocols.ActionDriven`). With one such layer the agent's action
space is that layer's ``Box``; with several it is a ``Dict`` keyed by kind, each entry
that layer's ``Box``. Finite out-of-range values are clipped to the space; NaN,
infinite, non-numeric or wrongly shaped actions, and a ``Dict`` action missing a kind or
naming an unknown one, raise ``ValueError`` naming the agent and what is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import gymnasium
import numpy as np

from vpi_marl.protocols import ActionDriven


class Limits(NamedTuple):
    """A ``Box``'s shape and, for a one-dimensional one, its bounds as lists (else None)."""

    shape: tuple[int, ...]
    low: list[float] | None
    high: list[float] | None

    @classmethod
    def of(cls, box: gymnasium.spaces.Box) -> Limits:
        """The limits of ``box``, looked up once (``Box.shape`` is a property)."""
        if len(box.shape) == 1:
            return cls(box.shape, box.low.tolist(), box.high.tolist())
        return cls(box.shape, None, None)


def checked(agent: str, space: gymnasium.spaces.Box, limits: Limits, action: Any) -> Any:
    """``action`` as floats within ``space`` (nested lists for a multi-dimensional one)."""
    shape, low, high = limits
    if type(action) is np.ndarray and action.shape == shape and action.dtype.kind == "f":
        array = action
    else:
        try:
            array = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(
                f"action for {agent!r} = {action!r} is not numeric; expected {space}"
            ) from error
        scalar_for_one = array.shape == () and shape == (1,)
        if array.shape != shape and not scalar_for_one:
            raise ValueError(f"action for {agent!r} has shape {array.shape}; expected {space}")
        array = array.reshape(shape)
    if low is None or high is None:  # a multi-dimensional Box: whole-array checks
        if not np.isfinite(array).all():
            raise ValueError(f"action for {agent!r} is not finite; expected {space}")
        return np.clip(array, space.low, space.high).tolist()
    clipped = []
    for value, lo, hi in zip(array.tolist(), low, high):  # noqa: B905 (same length: checked)
        if not math.isfinite(value):
            raise ValueError(f"action for {agent!r} = {action!r} is not finite; expected {space}")
        clipped.append(lo if value < lo else (hi if value > hi else value))
    return clipped


class AgentActions:
    """One agent's action space and its dispatch to the layers that take actions."""

    def __init__(self, agent: str, layers: Mapping[str, ActionDriven]) -> None:
        if not layers:
            raise ValueError(f"agent {agent!r} has no layer that takes actions")
        self.agent = agent
        self.layers = dict(layers)
        boxes: dict[str, gymnasium.spaces.Box] = {
            kind: layer.action_space for kind, layer in self.layers.items()
        }
        self._limits = {kind: Limits.of(box) for kind, box in boxes.items()}
        #: The agent's action space: one ``Box``, or a ``Dict`` of them keyed by kind.
        self.space: gymnasium.spaces.Space[Any] = (
            next(iter(boxes.values())) if len(boxes) == 1 else gymnasium.spaces.Dict(dict(boxes))
        )
        self._boxes = boxes
        #: With one layer, ``(set_action, box, limits)``: what :meth:`apply` does, for a
        #: caller on the per-step path to do without the extra call
        #: (``set_action(checked(agent, box, limits, action))``).
        self.single: tuple[Callable[[Any], None], gymnasium.spaces.Box, Limits] | None = None
        if len(self.layers) == 1:
            ((kind, layer),) = self.layers.items()
            self.single = (layer.set_action, boxes[kind], self._limits[kind])

    def apply(self, action: Any) -> None:
        """Check ``action`` and hand it to the layer(s) (``set_action``).

        Raises:
            ValueError: for an action outside the rules of the module docstring.
        """
        if self.single is not None:
            set_action, box, limits = self.single
            set_action(checked(self.agent, box, limits, action))
            return
        if not isinstance(action, Mapping):
            raise ValueError(
                f"action for {self.agent!r} = {action!r}: expected a dict keyed by kind "
                f"{sorted(self.layers)} ({self.space})"
            )
        missing = sorted(set(self.layers) - set(action))
        unknown = sorted(set(action) - set(self.layers))
        if missing or unknown:
            problem = f"missing kind(s) {missing}" if missing else f"unknown kind(s) {unknown}"
            raise ValueError(
                f"action for {self.agent!r}: {problem}; expected the kinds "
                f"{sorted(self.layers)} ({self.space})"
            )
        parts = {
            kind: checked(f"{self.agent}.{kind}", self._boxes[kind], self._limits[kind], part)
            for kind, part in action.items()
        }
        for kind, values in parts.items():  # all checked before any is applied
            self.layers[kind].set_action(values)
