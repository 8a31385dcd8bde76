"""Vehicle-v0: the vehicle learned through the Gymnasium API, the pedestrian simulated.

``gymnasium.make("vpi_marl/Vehicle-v0", pedestrian="social_force")`` after
``import vpi_marl``, or ``gymnasium.make("vpi_marl:vpi_marl/Vehicle-v0")`` without it.
The vehicle agent of :mod:`vpi_marl.crossing_v0` with the pedestrian driven by its
built-in layers (by default the multi-state social force model); the same step, spaces,
rewards, infos, options and rendering (:class:`vpi_marl.single_role.SingleRoleEnv`).
``gymnasium.make_vec("vpi_marl/Vehicle-v0", num_envs=B)`` steps B episodes at once
on the batched engine (:class:`vpi_marl.vector.VehicleVectorEnv`, docs/gymnasium.md).

==================  ===================================================================
Id                  ``vpi_marl/Vehicle-v0`` (class :class:`VehicleEnv`)
Action space        ``Box(u_min, u_max, (1,), float32)``: acceleration command u [m/s^2]
Observation space   ``Box((11,), float32)``, crossing_v0's vehicle observation
Reward              crossing_v0's vehicle reward (``rewards=`` replaces it)
==================  ===================================================================

Action: the command u [m/s^2]; the vehicle's motion layer applies the rate limit,
``[u_min, u_max]`` and the speed bounds. Finite out-of-range actions are clipped to the
space; NaN, infinite, non-numeric or wrongly shaped ones raise ``ValueError`` (a scalar
is accepted).

Observation (float32):

=====  ========================================================  ======  ===============
index  meaning                                                   unit    bounds
=====  ========================================================  ======  ===============
0      distance from the front bumper to the crossing line       m       +-inf
1      own speed v                                               m/s     [v_min, v_max]
2      own desired speed v_0,veh                                 m/s     [0, v_max]
3      own control applied in the last step                      m/s^2   [u_min, u_max]
4      pedestrian x minus own front bumper                       m       +-inf
5      pedestrian y                                              m       +-inf
6, 7   pedestrian velocity vx, vy                                m/s     +-v_p,max
8      1 if the predictor's trajectory obstructs the lane        -       [0, 1]
9      time until the first obstructing predicted state          s       [0, T_pred]
       (T_pred = prediction_steps dt if none)
10     that state's target minus own front bumper (0 if none)    m       +-inf
=====  ========================================================  ======  ===============

Reward (:class:`vpi_marl.rewards.CrossingRewards`): the shared safety terms (a collision
penalty, a proximity penalty within d_safe while the pedestrian is in the lane), speed
tracking ``-(1 - v / v_0,veh)^2`` and smoothness (|u| and its rate), weighted.

Episode end: ``terminated`` on a collision or when both roles are done (the pedestrian
in ``finish`` and the vehicle's rear bumper past it); ``truncated`` at ``time_limit``
(10 s, 100 steps) otherwise; the env enforces the limit itself, so the id is registered
without ``max_episode_steps``. ``step()`` after the end raises until ``reset()``.
``info`` is crossing_v0's, numbers by default (``ped_phase``, ``gap``, ``collided``,
``distance``, ``min_distance``, ``t``, ``ped_done``, ``vehicle_done``, ...).

Arguments: ``render_mode`` (None, "rgb_array", or "human" with the ``human`` extra),
``preset`` ("paper", "reference", a preset file), ``pedestrian`` (the simulated pedestrian's
interaction layer: any registered one that takes no actions, default "social_force"),
``vehicle`` (the learned vehicle's layer: an action-driven one, default "learned"),
``predictor``, ``gap_estimator``, ``pedestrian_dynamics``, ``vehicle_dynamics``,
``rewards``, ``strict_options``, ``infos`` and any parameter of
:class:`vpi_marl.params.Params` by name (``d_safe=2.5``). ``reset(seed=...,
options=...)``: ``options`` fixes any of ``d_front`` [m], ``vehicle_speed`` [m/s],
``gap_threshold`` [s] and ``ped_desired_speed`` [m/s]; the rest is drawn from
``np_random``, so a seed gives the episode crossing_v0 gives with that seed.

Every layer argument is a spec: a registered name or ``{"type": name, **settings}``; any
layer of the learned role may be learned (``predictor="learned"`` makes the action a
``Dict`` keyed by kind), none of the simulated role's.

Version history: v0, the first release. Since vpi_marl 0.2: layer specs, numeric default
infos, unknown reset options warned about.
"""

from __future__ import annotations

from typing import Any

from vpi_marl.crossing_v0 import VEHICLE
from vpi_marl.kinds import DEFAULT_LAYERS
from vpi_marl.single_role import SingleRoleEnv


class VehicleEnv(SingleRoleEnv):
    """The vehicle learned, the pedestrian simulated; see the module docstring (the card)."""

    def __init__(
        self,
        render_mode: str | None = None,
        preset: str = "paper",
        *,
        pedestrian: Any = DEFAULT_LAYERS["pedestrian"],
        **kwargs: Any,
    ) -> None:
        super().__init__(VEHICLE, render_mode, preset, pedestrian=pedestrian, **kwargs)
