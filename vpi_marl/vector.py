"""Vehicle-v0 and Pedestrian-v0 for B episodes at once: native Gymnasium vector envs.

``gymnasium.make_vec("vpi_marl/Vehicle-v0", num_envs=B)`` (its default
``vectorization_mode="vector_entry_point"``) gives a :class:`VehicleVectorEnv`, and
Pedestrian-v0 a :class:`PedestrianVectorEnv`: a :class:`gymnasium.vector.VectorEnv`
over one :class:`~vpi_marl.batched.env.BatchedCrossingEnv` whose only agent is the
learned role, the other role simulated by its built-in layers. The spaces, the
observations, the rewards and the episode end are the single-role env's
(:class:`vpi_marl.single_role.SingleRoleEnv`), for ``(B, ...)`` arrays; the arguments
are its arguments and are checked by the same function.

Autoreset (``metadata["autoreset_mode"]``): ``AutoresetMode.NEXT_STEP`` by default, as
Gymnasium's ``SyncVectorEnv``: the step after a row's end ignores its action and returns
its next episode's first observation, reward 0, no end. ``AutoresetMode.SAME_STEP``
resets the row within the step that ended it and puts the last observation in
``infos["final_obs"]`` (an object array, None for rows that did not end) and that
step's infos in ``infos["final_info"]``, each with its ``"_key"`` mask. Gymnasium 1.0
has no ``AutoresetMode``: there the mode is given and declared as its value,
``"NextStep"`` or ``"SameStep"``.

Seeding: ``reset(seed=s)`` gives row i the generator of
``numpy.random.SeedSequence(s, spawn_key=(i,))``, so row i plays the episodes of a
single-role env whose ``np_random`` is that generator, whatever B is (``SyncVectorEnv``
seeds its env i with ``s + i`` instead).

Infos: crossing_v0's step numbers (:data:`vpi_marl.crossing_v0.STEP_INFO_KEYS`) as
``(B,)`` arrays, each with its ``"_key"`` mask; the simulated layers' own metrics (the
single env's ``mpc_infeasible_steps``) are not among them. ``render_mode`` is None only
(render an episode with the single-role env). Bad input raises ``ValueError``: the
arguments as the single-role env's, ``num_envs < 1``, and an action of the wrong shape
or not finite in a row, naming the row; nothing is stepped.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector.utils import batch_space

from vpi_marl.batched.env import BatchedCrossingEnv, check_keywords
from vpi_marl.crossing_v0 import PEDESTRIAN, VEHICLE
from vpi_marl.kinds import DEFAULT_LAYERS
from vpi_marl.scenario import checked_seed
from vpi_marl.single_role import learning_only
from vpi_marl.specs import own_arguments

#: ``gymnasium.vector.AutoresetMode`` (Gymnasium >= 1.1), or None (Gymnasium 1.0).
AutoresetMode: Any = getattr(gymnasium.vector, "AutoresetMode", None)
#: The autoreset modes offered, by their ``AutoresetMode`` value: the batched env's mode.
AUTORESET_MODES = {"NextStep": "next_step", "SameStep": "same_step"}


def autoreset_mode_of(mode: Any) -> Any:
    """``mode`` (an ``AutoresetMode`` or its value) as declared in ``metadata``.

    Raises:
        ValueError: for a mode not offered (``AutoresetMode.DISABLED`` included).
    """
    value = getattr(mode, "value", mode)
    if not isinstance(value, str) or value not in AUTORESET_MODES:
        raise ValueError(
            f"autoreset_mode = {mode!r}: expected AutoresetMode.NEXT_STEP or "
            f"AutoresetMode.SAME_STEP (or their values {list(AUTORESET_MODES)})"
        )
    return value if AutoresetMode is None else AutoresetMode(value)


def _masked(infos: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """Gymnasium's vector infos: every entry with its ``"_key"`` mask."""
    out = dict(infos)
    for key in infos:
        out[f"_{key}"] = mask.copy()
    return out


class SingleRoleVectorEnv(gymnasium.vector.VectorEnv[np.ndarray, Any, np.ndarray]):
    """``role`` learned in ``num_envs`` episodes at once; the other role simulated.

    Args:
        role: the learned role, "pedestrian" or "vehicle".
        num_envs: B >= 1.
        render_mode: None (the only mode; see the module).
        preset: "paper", "reference" or a preset file (``.toml``).
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default) or ``SAME_STEP``, or their
            values "NextStep", "SameStep".
        **kwargs: the layer specs by kind, ``rewards`` (a
            :class:`~vpi_marl.rewards.CrossingRewards`) and parameter overrides by
            name. A layer of the learned role must take actions, none of the other's.

    Raises:
        ValueError: for an invalid argument, naming it, its value and what is allowed.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 (Gymnasium reads it from the class)
        "render_modes": [],
        "autoreset_mode": autoreset_mode_of("NextStep"),
    }

    def __init__(
        self,
        role: str,
        num_envs: int,
        render_mode: str | None = None,
        preset: str = "paper",
        *,
        autoreset_mode: Any = "NextStep",
        **kwargs: Any,
    ) -> None:
        if render_mode is not None:
            raise ValueError(
                f"render_mode = {render_mode!r}: the vector env renders nothing (expected "
                "None); render an episode with gymnasium.make's single-role env"
            )
        declared = autoreset_mode_of(autoreset_mode)
        refused = {
            "autoreset": "the vector env takes autoreset_mode (AutoresetMode.NEXT_STEP or "
            "SAME_STEP)",
            "strict_options": "the vector env always refuses an unknown reset option",
            "infos": "the vector env's infos are the single env's default numbers",
        }
        for name, reason in refused.items():
            if name in kwargs:
                raise ValueError(f"{name} = {kwargs[name]!r:.60}: {reason}")
        arguments = [a for a in own_arguments(SingleRoleVectorEnv.__init__) if a != "role"]
        check_keywords(kwargs, arguments)
        mode = AUTORESET_MODES[getattr(declared, "value", declared)]
        #: The batched crossing_v0 env stepped (its ``sim``, ``params`` and ``layers``).
        self.batched = learning_only(
            role,
            lambda: BatchedCrossingEnv(num_envs, preset, autoreset=mode, **kwargs),
        )
        self.role = role
        self.num_envs = self.batched.num_envs
        self.metadata = {**type(self).metadata, "autoreset_mode": declared}
        self.single_observation_space = self.batched.observation_space(role)
        self.single_action_space = self.batched.action_space(role)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._all = np.ones(self.num_envs, dtype=bool)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode in every row (seeding: see the module).

        ``seed`` gives row i ``SeedSequence(seed, spawn_key=(i,))``; ``options`` fixes
        any of the scenario's draws (the card's) in the episodes this reset starts (the
        automatic resets after them draw freely, as ``SyncVectorEnv``'s do).

        Raises:
            ValueError: for a seed that is not None or a non-negative int, or an unknown
                option.
        """
        seed = checked_seed(seed)
        super().reset(seed=seed)
        observations, infos = self.batched.reset(seed=seed, options=options, keep_options=False)
        return observations[self.role], _masked(infos, self._all)

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Advance every row by one step of ``dt``, row i by ``actions[i]``.

        Returns ``(observations (B, obs_dim) float32, rewards (B,) float64, terminated,
        truncated, infos)``.

        Raises:
            ValueError: for actions of the wrong shape, non-numeric or not finite in a
                row, naming the first bad row; nothing is stepped.
            RuntimeError: before :meth:`reset`.
        """
        role = self.role
        observations, rewards, terminated, truncated, step_infos = self.batched.step(
            {role: actions}
        )
        ended = terminated | truncated
        final = step_infos.pop("final_observation", None)
        final_info = step_infos.pop("final_info", None)
        infos = _masked(step_infos, self._all)  # same-step: the reset rows' new episode's
        if final is not None:
            final_obs = np.full(self.num_envs, None, dtype=object)
            for row in np.flatnonzero(ended).tolist():
                final_obs[row] = final[role][row]
            infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
            infos["final_info"], infos["_final_info"] = _masked(final_info, ended), ended.copy()
        return observations[role], rewards[role].astype(np.float64), terminated, truncated, infos


class VehicleVectorEnv(SingleRoleVectorEnv):
    """Vehicle-v0 for ``num_envs`` episodes: the vehicle learned, the pedestrian simulated."""

    def __init__(
        self,
        num_envs: int,
        render_mode: str | None = None,
        preset: str = "paper",
        *,
        pedestrian: Any = DEFAULT_LAYERS["pedestrian"],
        **kwargs: Any,
    ) -> None:
        super().__init__(VEHICLE, num_envs, render_mode, preset, pedestrian=pedestrian, **kwargs)


class PedestrianVectorEnv(SingleRoleVectorEnv):
    """Pedestrian-v0 for ``num_envs`` episodes: the pedestrian learned, the vehicle simulated."""

    def __init__(
        self,
        num_envs: int,
        render_mode: str | None = None,
        preset: str = "paper",
        *,
        vehicle: Any = DEFAULT_LAYERS["vehicle"],
        **kwargs: Any,
    ) -> None:
        super().__init__(PEDESTRIAN, num_envs, render_mode, preset, vehicle=vehicle, **kwargs)
