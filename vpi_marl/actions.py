"""An agent's action: its space, the checks, and the hand-over to its learned layers.

A role is an agent when any of its layers takes actions
(:class:`~vpi_marl.protocols.ActionDriven`). With one such layer the agent's action
space is that layer's ``Box``; with several it is a ``Dict`` keyed by kind, each entry
that layer's ``Box``. Finite out-of-range values are clipped to the space; NaN,
infinite, non-numeric or wrongly shaped actions, and a ``Dict`` action missing a kind or
naming an unknown one, raise ``ValueError`` naming the agent and what is allowed. A
layer's ``action_space`` must be a ``Box`` with finite bounds.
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


def describe_space(space: gymnasium.spaces.Space[Any]) -> str:
    """A space in a few words for messages: a large ``Box`` by shape and range only."""
    if isinstance(space, gymnasium.spaces.Dict):
        return "Dict(" + ", ".join(f"{k}: {describe_space(v)}" for k, v in space.items()) + ")"
    if isinstance(space, gymnasium.spaces.Box) and space.low.size > 4:
        low, high = float(space.low.min()), float(space.high.max())
        return f"Box of shape {space.shape} within [{low:g}, {high:g}]"
    return str(space)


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
                f"action for {agent!r} = {action!r} is not numeric; "
                f"expected {describe_space(space)}"
            ) from error
        scalar_for_one = array.shape == () and shape == (1,)
        if array.shape != shape and not scalar_for_one:
            raise ValueError(
                f"action for {agent!r} has shape {array.shape}; expected {describe_space(space)}"
            )
        array = array.reshape(shape)
    if low is None or high is None:  # a multi-dimensional Box: whole-array checks
        if not np.isfinite(array).all():
            raise ValueError(
                f"action for {agent!r} is not finite; expected {describe_space(space)}"
            )
        return np.clip(array, space.low, space.high).tolist()
    clipped = []
    for value, lo, hi in zip(array.tolist(), low, high):  # noqa: B905 (same length: checked)
        if not math.isfinite(value):
            raise ValueError(
                f"action for {agent!r} = {action!r} is not finite; expected {describe_space(space)}"
            )
        clipped.append(lo if value < lo else (hi if value > hi else value))
    return clipped


class AgentActions:
    """One agent's action space and its dispatch to the layers that take actions."""

    def __init__(
        self,
        agent: str,
        layers: Mapping[str, ActionDriven],
        names: Mapping[str, str] | None = None,
    ) -> None:
        """``layers`` by kind; ``names`` (by kind) are what messages call them.

        Raises:
            ValueError: without layers, or for a layer whose ``action_space`` is not a
                ``Box`` with finite bounds, naming it.
        """
        if not layers:
            raise ValueError(f"agent {agent!r} has no layer that takes actions")
        self.agent = agent
        self.layers = dict(layers)
        names = names or {}
        boxes = {
            kind: checked_space(kind, names.get(kind, kind), layer.action_space)
            for kind, layer in self.layers.items()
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
        for set_action, values in self.check(action):
            set_action(values)

    def check(self, action: Any) -> list[tuple[Callable[[Any], None], Any]]:
        """``(set_action, values)`` for each layer: ``action`` checked, nothing applied.

        Raises:
            ValueError: for an action outside the rules of the module docstring.
        """
        if self.single is not None:
            set_action, box, limits = self.single
            return [(set_action, checked(self.agent, box, limits, action))]
        if not isinstance(action, Mapping):
            raise ValueError(
                f"action for {self.agent!r} = {action!r}: expected a dict keyed by kind "
                f"{sorted(self.layers)} ({describe_space(self.space)})"
            )
        missing = sorted(set(self.layers) - set(action))
        unknown = sorted(set(action) - set(self.layers))
        if missing or unknown:
            problem = f"missing kind(s) {missing}" if missing else f"unknown kind(s) {unknown}"
            raise ValueError(
                f"action for {self.agent!r}: {problem}; expected the kinds "
                f"{sorted(self.layers)} ({describe_space(self.space)})"
            )
        return [
            (
                self.layers[kind].set_action,
                checked(f"{self.agent}.{kind}", self._boxes[kind], self._limits[kind], part),
            )
            for kind, part in action.items()
        ]


def checked_space(kind: str, name: str, space: Any) -> gymnasium.spaces.Box:
    """A layer's ``action_space``, which must be a ``Box`` with finite bounds."""
    if not isinstance(space, gymnasium.spaces.Box):
        raise ValueError(
            f"{kind} {name!r}: action_space = {space!r}: expected a gymnasium.spaces.Box"
        )
    if not (np.isfinite(space.low).all() and np.isfinite(space.high).all()):
        raise ValueError(
            f"{kind} {name!r}: action_space = {describe_space(space)} has infinite bounds; "
            "expected finite ones (out-of-range actions are clipped to them)"
        )
    return space


def refuse_agents(agents: list[str], actions: Mapping[str, Any]) -> None:
    """Raise ValueError for ``actions`` that miss one of ``agents`` or name another."""
    missing = [agent for agent in agents if agent not in actions]
    if missing:
        raise ValueError(f"no action for agent(s) {missing}; expected {agents}")
    extra = sorted(set(actions) - set(agents))
    raise ValueError(f"actions for unknown agent(s) {extra}; agents: {agents}")
