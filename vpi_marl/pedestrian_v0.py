"""Pedestrian-v0: the pedestrian learned through the Gymnasium API, the vehicle simulated.

``gymnasium.make("vpi_marl/Pedestrian-v0", vehicle="mpc")`` after ``import vpi_marl``,
or ``gymnasium.make("vpi_marl:vpi_marl/Pedestrian-v0")`` without it. The pedestrian agent
of :mod:`vpi_marl.crossing_v0` with the vehicle driven by its built-in layers (by default
OAC); the same step, spaces, rewards, infos, options and rendering
(:class:`vpi_marl.single_role.SingleRoleEnv`).
``gymnasium.make_vec("vpi_marl/Pedestrian-v0", num_envs=B)`` steps B episodes at once
on the batched engine (:class:`vpi_marl.vector.PedestrianVectorEnv`, docs/gymnasium.md).

==================  ===================================================================
Id                  ``vpi_marl/Pedestrian-v0`` (class :class:`PedestrianEnv`)
Action space        ``Box(-v_p,max, v_p,max, (2,), float32)``: desired velocity [m/s]
Observation space   ``Box((10,), float32)``, crossing_v0's pedestrian observation
Reward              crossing_v0's pedestrian reward (``rewards=`` replaces it)
==================  ===================================================================

Action: the desired velocity ``[vx, vy]`` [m/s]; the pedestrian's interaction layer
(``pedestrian="learned"``, the default) turns it into the force k_des (v_cmd - v), which
the motion layer applies under the speed and acceleration limits. Finite
out-of-range actions are clipped to the space; NaN, infinite, non-numeric or wrongly
shaped ones raise ``ValueError``.

Observation (float32):

=====  ========================================================  ======  ===============
index  meaning                                                   unit    bounds
=====  ========================================================  ======  ===============
0, 1   own position x, y                                         m       +-inf
2, 3   own velocity vx, vy                                       m/s     +-v_p,max
4      own desired walking speed v0                              m/s     [0, v_p,max]
5      vehicle front bumper minus own x                          m       +-inf
6      vehicle rear bumper minus own x                           m       +-inf
7      vehicle speed                                             m/s     [v_min, v_max]
8      vehicle control applied in the last step                  m/s^2   [u_min, u_max]
9      gap estimate t_gap (clipped; +100 when stopped)           s       [-100, 100]
=====  ========================================================  ======  ===============

Reward (:class:`vpi_marl.rewards.CrossingRewards`): the shared safety terms (a collision
penalty, a proximity penalty within d_safe while in the vehicle's lane), progress toward
the destination and an acceleration penalty, weighted.

Episode end: ``terminated`` on a collision or when both roles are done (the pedestrian
in ``finish`` and the vehicle's rear bumper past it); ``truncated`` at ``time_limit``
(10 s, 100 steps) otherwise; the env enforces the limit itself, so the id is registered
without ``max_episode_steps``. ``step()`` after the end raises until ``reset()``.
``info`` is crossing_v0's, numbers by default (``ped_phase``, ``gap``, ``collided``,
``distance``, ``min_distance``, ``t``, ``ped_done``, ``vehicle_done``, ..., and
``mpc_infeasible_steps`` with the MPC).

Arguments: ``render_mode`` (None, "rgb_array", or "human" with the ``human`` extra),
``preset`` ("paper", "reference", a preset file), ``vehicle`` (the simulated vehicle's interaction
layer: any registered one that takes no actions, such as "vkc", "oac" or "mpc"; default
"oac"), ``pedestrian`` (the learned pedestrian's layer: an action-driven one, default
"learned"), ``predictor``, ``gap_estimator``, ``pedestrian_dynamics``,
``vehicle_dynamics``, ``rewards``, ``strict_options``, ``infos`` and any parameter of
:class:`vpi_marl.params.Params` by name (``mpc_horizon=30``). ``reset(seed=...,
options=...)``: ``options`` fixes any of ``d_front`` [m], ``vehicle_speed`` [m/s],
``gap_threshold`` [s] and ``ped_desired_speed`` [m/s]; the rest is drawn from
``np_random``, so a seed gives the episode crossing_v0 gives with that seed.

Every layer argument is a spec: a registered name or ``{"type": name, **settings}``; any
layer of the learned role may be learned (``gap_estimator="learned"`` makes the action a
``Dict`` keyed by kind), none of the simulated role's.

Version history: v0, the first release. Since vpi_marl 0.2: layer specs, numeric default
infos, unknown reset options warned about.
"""

from __future__ import annotations

from typing import Any

from vpi_marl.crossing_v0 import PEDESTRIAN
from vpi_marl.kinds import DEFAULT_LAYERS
from vpi_marl.single_role import SingleRoleEnv


class PedestrianEnv(SingleRoleEnv):
    """The pedestrian learned, the vehicle simulated; see the module docstring (the card)."""

    def __init__(
        self,
        render_mode: str | None = None,
        preset: str = "paper",
        *,
        vehicle: Any = DEFAULT_LAYERS["vehicle"],
        **kwargs: Any,
    ) -> None:
        super().__init__(PEDESTRIAN, render_mode, preset, vehicle=vehicle, **kwargs)
