"""One agent of a crowd as a Gymnasium env, and B crowds as its native vector env.

``gymnasium.make("vpi_marl/CrowdVehicle-v0")`` is ``vehicle_0`` of
:mod:`vpi_marl.crowd_crossing_v0` learned, every other road user driven by its layers
(the pedestrians' social force, the other vehicles' ``vehicle=`` controller);
``vpi_marl/CrowdPedestrian-v0`` is ``pedestrian_0`` learned. ``agent=`` picks another.
The observation, action and reward are that agent's (the card's); its episode ends when
the agent's does (terminated when it is across, clear of the crosswalk, or in a
collision; truncated at the time limit), even if the crowd's goes on.

``gymnasium.make_vec(..., num_envs=B)`` gives :class:`CrowdAgentVectorEnv` over one
:class:`~vpi_marl.crowd.env.BatchedCrowdEnv`: ``(B, ...)`` arrays, autoreset
``NEXT_STEP`` (the step after a row's end ignores its action and returns its next
episode's first observation, reward 0, no end); row i draws from
``SeedSequence(seed, spawn_key=(i,))``, the single env's episodes with the same seed
for row 0.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector.utils import batch_space

from vpi_marl.crowd.env import BatchedCrowdEnv
from vpi_marl.vector import autoreset_mode_of


class CrowdAgentEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """One learned agent (``agent``) in one crowd; keyword arguments as ``batched_env``'s."""

    metadata: dict[str, Any] = {  # noqa: RUF012 (Gymnasium reads it from the class)
        "render_modes": ["rgb_array"],
        "render_fps": 10,
    }

    def __init__(
        self, agent: str = "vehicle_0", render_mode: str | None = None, **kwargs: Any
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r}: expected None or 'rgb_array'")
        self.render_mode = render_mode
        self.agent = agent
        self.base = BatchedCrowdEnv(1, autoreset=None, learned=[agent], **kwargs)
        self.observation_space = self.base.observation_space(agent)
        self.action_space = self.base.action_space(agent)
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.base.params.dt}
        self._renderer: Any = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a crowd (``seed``: row 0 of ``batched_env(B).reset(seed=seed)``)."""
        super().reset(seed=seed)
        return self.base.next_episodes(seed, options)[self.agent][0], {"t": 0.0}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One step of the crowd under the agent's ``action``."""
        observations, rewards, terminated, truncated, infos = self.base.step(
            {self.agent: np.asarray(action, dtype=float)[None]}
        )
        info: dict[str, Any] = {"t": float(infos["t"][0])}
        if 0 in infos["episodes"]:
            info["episode"] = infos["episodes"][0]
        return (
            observations[self.agent][0],
            float(rewards[self.agent][0]),
            bool(terminated[self.agent][0]),
            bool(truncated[self.agent][0]),
            info,
        )

    def render(self) -> np.ndarray | None:  # type: ignore[override, unused-ignore]
        """An (H, W, 3) uint8 frame of the crowd (``rgb_array``), else None."""
        if self.render_mode is None:
            return None
        from vpi_marl.crowd_crossing_v0 import crowd_frame, crowd_renderer

        self._renderer = crowd_renderer(self.base.sim, 0, self._renderer)
        frame: np.ndarray = crowd_frame(self._renderer, self.base.sim, 0)
        return frame


class CrowdAgentVectorEnv(gymnasium.vector.VectorEnv[np.ndarray, Any, np.ndarray]):
    """``agent`` learned in ``num_envs`` crowds at once (see the module)."""

    metadata: dict[str, Any] = {  # noqa: RUF012 (Gymnasium reads it from the class)
        "render_modes": [],
        "autoreset_mode": autoreset_mode_of("NextStep"),
    }

    def __init__(
        self,
        num_envs: int,
        agent: str = "vehicle_0",
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        if render_mode is not None:
            raise ValueError(
                f"render_mode = {render_mode!r}: the vector env renders nothing (expected None)"
            )
        self.agent = agent
        self.base = BatchedCrowdEnv(num_envs, autoreset=None, learned=[agent], **kwargs)
        self.num_envs = self.base.num_envs
        self.single_observation_space = self.base.observation_space(agent)
        self.single_action_space = self.base.action_space(agent)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._ended = np.zeros(self.num_envs, dtype=bool)
        self._all = np.ones(self.num_envs, dtype=bool)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a crowd in every row (row i: ``SeedSequence(seed, spawn_key=(i,))``)."""
        super().reset(seed=seed)
        observations, infos = self.base.reset(seed=seed, options=options)
        self._ended[:] = False
        return observations[self.agent], {"t": infos["t"], "_t": self._all.copy()}

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Advance every row by one step; rows whose agent ended last step restart."""
        restart = np.flatnonzero(self._ended)
        observations, rewards, terminated, truncated, _ = self.base.step({self.agent: actions})
        if restart.size:
            self.base.reset_rows(restart)
            observations = self.base.observations()
            for values in (rewards, terminated, truncated):
                values[self.agent][restart] = 0
        term, trunc = terminated[self.agent], truncated[self.agent]
        self._ended = term | trunc
        return (
            observations[self.agent],
            rewards[self.agent].astype(np.float64),
            term,
            trunc,
            {"t": self.base.sim.world.t.copy(), "_t": self._all.copy()},
        )
