"""Single-role Gymnasium environments on crossing_v0: one role learned, the other simulated.

:class:`SingleRoleEnv` is a :class:`gymnasium.Env` around one
:class:`vpi_marl.crossing_v0.raw_env` whose only agent is the learned role; the other
role runs its built-in layers inside it. The step logic, spaces, rewards, infos, options,
rendering and episode end are that env's, for that agent. The scenario is drawn from the
env's Gymnasium generator ``np_random``, which is the PettingZoo env's generator too, so
``reset(seed=s)`` gives the same episode as ``crossing_v0`` with the same layers and seed.
The documentation cards are :mod:`vpi_marl.vehicle_v0` and :mod:`vpi_marl.pedestrian_v0`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, TypeVar

import gymnasium
import numpy as np

from vpi_marl import crossing_v0
from vpi_marl.kinds import KINDS, ROLES
from vpi_marl.simulation import Layers


class _RoleEnv(Protocol):
    possible_agents: list[str]
    layers: Layers


_Env = TypeVar("_Env", bound=_RoleEnv)


def learning_only(role: str, make: Callable[[], _Env]) -> _Env:
    """The env ``make()`` builds, checked to learn ``role`` and nothing of the other role.

    ``make`` builds a crossing_v0 env (per-episode or batched) from the caller's layers;
    the single-role envs and their vector forms share these checks and messages.

    Raises:
        ValueError: for a role that is not one, no layer of ``role`` taking actions, or
            a layer of the other role taking actions, naming the layers.
    """
    if role not in ROLES:
        raise ValueError(f"role = {role!r}: expected one of {list(ROLES)}")
    try:
        env = make()
    except crossing_v0.NoAgentsError as error:
        chosen = ", ".join(
            f"{kind.name} = {error.names[kind.name]!r}" for kind in KINDS if kind.role == role
        )
        raise ValueError(
            f"no layer of the {role} takes actions ({chosen}), but this env learns the "
            f"{role}: choose an action-driven layer such as {role}='learned'"
        ) from None
    if env.possible_agents != [role]:  # the other role learns a layer too
        (other,) = set(ROLES) - {role}
        names = env.layers.names
        taking = ", ".join(f"{kind} = {names[kind]!r}" for kind in env.layers.learned()[other])
        raise ValueError(
            f"{taking} takes actions, but this env simulates the {other}: choose layers "
            f"of the {other} that take none (for both roles learned use "
            "crossing_v0.parallel_env)"
        )
    return env


class SingleRoleEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """``role`` learned through the Gymnasium API; the other role simulated.

    Args:
        role: the learned role, "pedestrian" or "vehicle".
        render_mode: None, "human" or "rgb_array".
        preset: "paper", "reference" or a preset file (``.toml``).
        **kwargs: anything :class:`vpi_marl.crossing_v0.raw_env` accepts: the layer
            specs by kind, ``rewards``, ``strict_options``, ``infos`` and parameter
            overrides by name. A layer of the learned role must take actions, none of
            the other role's may.

    Raises:
        ValueError: for an invalid argument, naming it, its value and what is allowed.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 (Gymnasium reads it from the class)
        "render_modes": crossing_v0.metadata["render_modes"],  # "human" needs pygame
        "render_fps": crossing_v0.metadata["render_fps"],
    }

    def __init__(
        self, role: str, render_mode: str | None = None, preset: str = "paper", **kwargs: Any
    ) -> None:
        env = learning_only(role, lambda: crossing_v0.raw_env(preset, render_mode, **kwargs))
        self.role = role
        #: The class metadata, with the env's frame rate (1 / dt).
        self.metadata = {**type(self).metadata, "render_fps": env.metadata["render_fps"]}
        #: The underlying PettingZoo env (its ``sim``, ``params`` and ``layers``).
        self.crossing_env = env
        self.render_mode = render_mode
        self.observation_space = env.observation_space(role)
        self.action_space = env.action_space(role)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``options`` fixes any of the scenario's draws (see the card)."""
        super().reset(seed=seed)
        self.crossing_env.np_random = self.np_random
        observations, infos = self.crossing_env.reset(options=options)
        return observations[self.role], infos[self.role]

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Advance both roles by one step of ``dt``, the learned one by ``action``."""
        role = self.role
        observations, rewards, terminations, truncations, infos = self.crossing_env.step(
            {role: action}
        )
        return (
            observations[role],
            rewards[role],
            terminations[role],
            truncations[role],
            infos[role],
        )

    # Gymnasium < 1.3 types the frame as a TypeVar, later releases as a union with arrays.
    def render(self) -> np.ndarray | None:  # type: ignore[override, unused-ignore]
        """``rgb_array``: an (H, W, 3) uint8 frame; ``human``: show it, return None."""
        return self.crossing_env.render()

    def close(self) -> None:
        """Close the render window, if any."""
        self.crossing_env.close()
