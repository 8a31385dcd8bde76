"""What each role observes: the rows of the observation tables in :mod:`crossing_v0`.

Built from the role's percept (:mod:`vpi_marl.percepts`), so an agent observes what its
perception layer reports, exactly as a built-in interaction layer would. Shared by the
environment, which hands them to the learning algorithm, and by the policy-driven layers
of :mod:`vpi_marl.policies`, which compute them inside a plain simulation, so a trained
policy sees the same numbers in training and in evaluation.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import gymnasium
import numpy as np

from vpi_marl.obstruction import ObstructionTest
from vpi_marl.ops import clip, minimum, select
from vpi_marl.params import Params
from vpi_marl.percepts import PedestrianPercept, VehiclePercept

if TYPE_CHECKING:
    from vpi_marl.batched.state import PedestrianPercepts, VehiclePercepts

#: Gap observations are clipped to +-this [s]; a stopped vehicle reads +this.
GAP_OBS_CAP = 100.0

#: What the vehicle observes of a pedestrian it has not perceived yet (hidden behind an
#: occluder): ``(x - front, y, vx, vy)`` of one standing far off the road and already
#: passed, 100 m behind the front bumper and 10 m beside the near kerb [m, m/s], with no
#: obstruction predicted: nobody ahead to yield to.
UNSEEN_PEDESTRIAN = (-100.0, -10.0, 0.0, 0.0)

#: Length of each role's observation.
PEDESTRIAN_SIZE, VEHICLE_SIZE = 10, 11


def _box(low: list[float], high: list[float]) -> gymnasium.spaces.Box:
    return gymnasium.spaces.Box(
        np.array(low, dtype=np.float32), np.array(high, dtype=np.float32), dtype=np.float32
    )


def observation_space(params: Params, role: str) -> gymnasium.spaces.Box:
    """The observation space of ``role`` (the tables of :mod:`vpi_marl.crossing_v0`)."""
    p = params
    inf, vp = math.inf, p.ped_max_speed
    if role == "pedestrian":
        return _box(
            [-inf, -inf, -vp, -vp, 0.0, -inf, -inf, p.v_min, p.u_min, -GAP_OBS_CAP],
            [inf, inf, vp, vp, vp, inf, inf, p.v_max, p.u_max, GAP_OBS_CAP],
        )
    horizon = p.prediction_steps * p.dt
    return _box(
        [-inf, p.v_min, 0.0, p.u_min, -inf, -inf, -vp, -vp, 0.0, 0.0, -inf],
        [inf, p.v_max, p.v_max, p.u_max, inf, inf, vp, vp, 1.0, horizon, inf],
    )


def state_space(params: Params) -> gymnasium.spaces.Box:
    """The space of the global state (:func:`global_state`)."""
    p = params
    inf, vp = math.inf, p.ped_max_speed
    return _box(
        [-inf, -inf, -vp, -vp, 0.0, -GAP_OBS_CAP, -inf, p.v_min, 0.0, p.u_min, 0.0],
        [inf, inf, vp, vp, vp, GAP_OBS_CAP, inf, p.v_max, p.v_max, p.u_max, p.time_limit],
    )


def global_state(world: Any, params: Params) -> tuple[Any, ...]:
    """The global state's 11 values (floats, or arrays for a batched world).

    ``[x_p, y_p, vx_p, vy_p, v0, tau_gap, d_front, v, v_0,veh, u, t]``: the pedestrian's
    position [m], velocity [m/s], desired speed [m/s] and gap threshold [s] (clipped to
    +-100), the vehicle's front bumper to crossing line [m], speed, desired speed [m/s],
    last applied command [m/s^2], and the time [s].
    """
    return (
        world.ped_x,
        world.ped_y,
        world.ped_vx,
        world.ped_vy,
        minimum(world.ped_desired_speed, params.ped_max_speed),
        clip(world.gap_threshold, -GAP_OBS_CAP, GAP_OBS_CAP),
        -(world.veh_s + params.front_overhang),
        world.veh_v,
        world.veh_desired_speed,
        world.veh_u,
        world.t,
    )


class Observer:
    """Builds both roles' observations from their percepts, configured once from ``params``.

    The same equations for one episode (floats) and for many (arrays, ``(B, 1)`` each:
    :meth:`pedestrian` and :meth:`vehicle` take a batched percept too).
    """

    def __init__(self, params: Params) -> None:
        self.obstruction = ObstructionTest(params)
        self._ped_max_speed, self._dt = params.ped_max_speed, params.dt
        self._prediction_time = params.prediction_steps * params.dt

    def pedestrian(self, percept: PedestrianPercept | PedestrianPercepts) -> tuple[Any, ...]:
        """The pedestrian's 10 values, from its percept."""
        vehicle = percept.vehicle
        x = percept.x
        return (
            x,
            percept.y,
            percept.vx,
            percept.vy,
            minimum(percept.desired_speed, self._ped_max_speed),
            vehicle.front - x,
            vehicle.rear - x,
            vehicle.speed,
            vehicle.accel,
            clip(vehicle.gap, -GAP_OBS_CAP, GAP_OBS_CAP),
        )

    def vehicle(self, percept: VehiclePercept) -> tuple[Any, ...]:
        """The vehicle's 11 values, from its percept."""
        hit = self.obstruction.first(percept.pedestrian)
        if hit is None:
            return self.vehicle_values(percept, False, 0, 0.0)
        return self.vehicle_values(percept, True, hit[0], hit[1])

    def vehicles(self, percept: VehiclePercepts) -> tuple[Any, ...]:
        """The vehicle's 11 values in each of B episodes, ``(B, 1)`` each (or floats)."""
        hit, steps, target = self.obstruction.first_batch(percept.pedestrian)
        return self.vehicle_values(percept, hit[:, :1], steps[:, :1], target[:, :1])

    def vehicle_values(
        self, percept: VehiclePercept | VehiclePercepts, hit: Any, steps: Any, target: Any
    ) -> tuple[Any, ...]:
        """The 11 values, given the first obstructing predicted point (if ``hit``)."""
        front = percept.front
        track = percept.pedestrian
        pedestrian = (track.x - front, track.y, track.vx, track.vy)
        if not track.all_seen:  # occluded: UNSEEN_PEDESTRIAN where x is NaN (hit is False)
            seen = track.x == track.x
            pedestrian = tuple(
                select(seen, value, unseen)
                for value, unseen in zip(pedestrian, UNSEEN_PEDESTRIAN, strict=True)
            )
        return (
            -front,
            percept.v,
            percept.desired_speed,
            percept.u,
            *pedestrian,
            select(hit, 1.0, 0.0),
            select(hit, steps * self._dt, self._prediction_time),
            select(hit, target - front, 0.0),
        )


def as_rows(values: tuple[Any, ...], num_envs: int) -> np.ndarray:
    """``(B, len(values))`` float32 observations from ``(B, 1)`` or ``(B,)`` arrays and floats."""
    try:  # the usual case, every value (B, 1), without testing each first (a sixth more)
        rows = np.concatenate(values, axis=1, dtype=np.float32)
    except ValueError:  # floats or (B,) arrays among them
        pass
    else:
        if rows.shape == (num_envs, len(values)):
            return rows
    out = np.empty((num_envs, len(values)), dtype=np.float32)
    for column, value in enumerate(values):
        out[:, column] = value[:, 0] if np.ndim(value) == 2 else value
    return out
