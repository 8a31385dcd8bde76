"""Layers driven by an RL action, one per kind: their roles become PettingZoo agents.

Each takes its role's action in the env (``set_action``) and makes it that layer's
output; the rest of the stack is unchanged:

* ``learned`` pedestrian: the action is a desired velocity ``[vx, vy]`` [m/s] in
  ``[-v_p,max, v_p,max]^2``; the layer turns it into the relaxation force
  ``k_des (v_cmd - v_p)``, and the motion layer enforces the speed and acceleration
  limits. Its phase is that of its position (:class:`vpi_marl.phases.PhaseOfPosition`).
* ``learned`` vehicle: the action is an acceleration command ``[u]`` [m/s^2] in
  ``[u_min, u_max]``; the vehicle motion layer applies the same rate and speed limits as
  to VKC and OAC.
* ``learned`` gap estimator: the action is the time gap t_gap [s] in ``[-100, 100]``
  the pedestrian perceives; the vehicle's contour, speed and command are perceived as
  ``time_gap`` perceives them. Until the first action, the gap is eq. 1's.
* ``learned`` predictor: the action is the ``(prediction_steps, 4)`` predicted
  pedestrian states 1..prediction_steps steps ahead, positions relative to the observed
  position now (row n within ``+-v_p,max n dt`` [m]) and velocities [m/s] within
  ``+-v_p,max``. Until the first action it predicts the pedestrian standing still.
* ``learned`` pedestrian dynamics: the action is the pedestrian's acceleration
  ``[ax, ay]`` [m/s^2] in ``[-a_p,max, a_p,max]^2``, integrated like ``point_mass``
  (the same speed and acceleration limits); the interaction layer's force is not used,
  its phase still is.
* ``learned`` vehicle dynamics: the action is the command ``[u]`` [m/s^2] in
  ``[u_min, u_max]`` applied through ``longitudinal``'s actuator limits (rate, bounds,
  speed); the controller's command is not used.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium
import numpy as np

from vpi_marl.batched.state import BatchedWorld, PedestrianPercepts, VehicleEstimates, set_rows
from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.layers.pedestrian_motion import PointMassPedestrian
from vpi_marl.layers.time_gap import BatchedTimeGapEstimator, TimeGapEstimator
from vpi_marl.layers.vehicle_motion import LongitudinalVehicle
from vpi_marl.observations import GAP_OBS_CAP
from vpi_marl.params import Params
from vpi_marl.percepts import PedestrianPercept, VehicleEstimate, VehiclePercept
from vpi_marl.phases import Phase, PhaseOfPosition
from vpi_marl.world import World


def _box(low: Any, high: Any, shape: tuple[int, ...]) -> gymnasium.spaces.Box:
    return gymnasium.spaces.Box(
        np.broadcast_to(np.asarray(low, dtype=np.float32), shape),
        np.broadcast_to(np.asarray(high, dtype=np.float32), shape),
        dtype=np.float32,
    )


class VelocityFollowingPedestrian:
    """A pedestrian that follows a commanded desired velocity ``(vx_cmd, vy_cmd)`` [m/s].

    The force is the relaxation ``k_des (v_cmd - v_p)``; the phase is that of the
    position. Subclasses set the command: from an RL action, or from a trained policy.
    """

    def __init__(self, params: Params) -> None:
        self.k_des = params.k_des
        self.phase_of = PhaseOfPosition(params)
        self.percept = PedestrianPercept()
        self.vx_cmd = 0.0
        self.vy_cmd = 0.0
        # The phase is asked for several times a step: worked out once per position.
        self._phase_at = (math.nan, Phase.APPROACH)

    @property
    def phase(self) -> Phase:
        """The phase of the current position (:class:`PhaseOfPosition`)."""
        y = self.percept.y
        seen, phase = self._phase_at
        if y != seen:
            phase = self.phase_of(y)
            self._phase_at = (y, phase)
        return phase

    def reset(self, percept: PedestrianPercept) -> None:
        """Start by keeping the initial velocity; the phase follows ``percept``'s position."""
        self.percept = percept
        self.vx_cmd, self.vy_cmd = percept.vx, percept.vy

    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        """k_des (v_cmd - v_p)."""
        return self.k_des * (self.vx_cmd - percept.vx), self.k_des * (self.vy_cmd - percept.vy)


class LearnedPedestrian(VelocityFollowingPedestrian):
    """The pedestrian follows the desired velocity given by the action."""

    def __init__(self, params: Params) -> None:
        super().__init__(params)
        limit = params.ped_max_speed
        self.action_space = _box(-limit, limit, (2,))

    def set_action(self, action: list[float]) -> None:
        """Store the desired velocity for the next step."""
        self.vx_cmd = float(action[0])
        self.vy_cmd = float(action[1])

    def batched(self, num_envs: int) -> BatchedLearnedPedestrian:
        """The batched form: commands per episode, the same force law."""
        return BatchedLearnedPedestrian(self, num_envs)


class BatchedVelocityFollowing:
    """:class:`VelocityFollowingPedestrian` for B episodes: commands ``(B, 1)`` each."""

    def __init__(self, layer: VelocityFollowingPedestrian, num_envs: int) -> None:
        self.layer = layer
        self.vx_cmd = np.zeros((num_envs, 1))
        self.vy_cmd = np.zeros((num_envs, 1))
        self.percept: PedestrianPercepts | None = None
        # Asked for several times a step: worked out once per set of positions, known by
        # their shape and bytes (comparing bytes costs a quarter of comparing the values).
        self._phase_at: tuple[tuple[tuple[int, ...], bytes], np.ndarray] | None = None

    @property
    def phase(self) -> np.ndarray:
        """The phase of each position (:class:`PhaseOfPosition`), ``(B, 1)`` int8, read-only."""
        assert self.percept is not None, "reset first"
        y = self.percept.y
        positions = (y.shape, y.tobytes())
        if self._phase_at is not None and self._phase_at[0] == positions:
            return self._phase_at[1]
        phase = np.asarray(self.layer.phase_of(y), dtype=np.int8)
        phase.setflags(write=False)
        self._phase_at = (positions, phase)
        return phase

    def reset(self, rows: np.ndarray, percept: PedestrianPercepts) -> None:
        """Keep the initial velocities of ``rows``."""
        self.percept = percept
        set_rows(self.vx_cmd, rows, percept.vx.take(rows, 0))
        set_rows(self.vy_cmd, rows, percept.vy.take(rows, 0))

    def force(self, percept: PedestrianPercepts) -> tuple[np.ndarray, np.ndarray]:
        """k_des (v_cmd - v_p) per episode."""
        k_des = self.layer.k_des
        return k_des * (self.vx_cmd - percept.vx), k_des * (self.vy_cmd - percept.vy)


class BatchedLearnedPedestrian(BatchedVelocityFollowing):
    """:class:`LearnedPedestrian` for B episodes; actions ``(B, 1, 2)``."""

    def __init__(self, layer: LearnedPedestrian, num_envs: int) -> None:
        super().__init__(layer, num_envs)
        self.action_space = layer.action_space

    def set_action(self, actions: np.ndarray) -> None:
        """Store each episode's desired velocity."""
        self.vx_cmd = actions[:, :, 0].astype(float)
        self.vy_cmd = actions[:, :, 1].astype(float)


class LearnedVehicle:
    """The vehicle's command is the action."""

    def __init__(self, params: Params) -> None:
        self.action_space = _box(params.u_min, params.u_max, (1,))
        self.u_cmd = 0.0

    def set_action(self, action: list[float]) -> None:
        """Store the command for the next step."""
        self.u_cmd = float(action[0])

    def reset(self, percept: VehiclePercept) -> None:
        """Start with no command."""
        self.u_cmd = 0.0

    def command(self, percept: VehiclePercept) -> float:
        """The stored action."""
        return self.u_cmd

    def batched(self, num_envs: int) -> BatchedCommand:
        """The batched form: one command per episode."""
        return BatchedCommand(self.action_space, num_envs)


class BatchedCommand:
    """One stored command per episode (``(B, 1)``), from actions ``(B, 1, 1)``."""

    def __init__(self, action_space: gymnasium.spaces.Box, num_envs: int) -> None:
        self.action_space = action_space
        self.u_cmd = np.zeros((num_envs, 1))

    def set_action(self, actions: np.ndarray) -> None:
        """Store each episode's command."""
        self.u_cmd = actions[:, :, 0].astype(float)

    def reset(self, rows: np.ndarray, percept: Any = None) -> None:
        """No command in ``rows`` until their first action."""
        set_rows(self.u_cmd, rows, 0.0)

    def command(self, percept: Any) -> np.ndarray:
        """The stored commands."""
        return self.u_cmd


class LearnedGapEstimator(TimeGapEstimator):
    """The perceived time gap is the action; the rest is perceived as ``time_gap`` does."""

    def __init__(self, params: Params) -> None:
        super().__init__(params)
        self.action_space = _box(-GAP_OBS_CAP, GAP_OBS_CAP, (1,))
        self.gap: float | None = None

    def set_action(self, action: list[float]) -> None:
        """Store the gap [s] to report."""
        self.gap = float(action[0])

    def reset(self) -> None:
        """Report eq. 1's gap until the first action."""
        self.gap = None

    def estimate(self, world: World) -> VehicleEstimate:
        """``time_gap``'s estimate with the action's gap."""
        estimate = super().estimate(world)
        return estimate if self.gap is None else estimate._replace(gap=self.gap)

    def batched(self, num_envs: int) -> BatchedLearnedGapEstimator:
        """The batched form: one gap per episode (NaN: eq. 1's, until the first action)."""
        return BatchedLearnedGapEstimator(self, num_envs)


class BatchedLearnedGapEstimator(BatchedTimeGapEstimator):
    """:class:`LearnedGapEstimator` for B episodes; actions ``(B, 1, 1)``."""

    def __init__(self, layer: LearnedGapEstimator, num_envs: int) -> None:
        super().__init__(layer)
        self.action_space = layer.action_space
        self.gap = np.full((num_envs, 1), np.nan)

    def set_action(self, actions: np.ndarray) -> None:
        """Store each episode's gap [s]."""
        self.gap = actions[:, :, 0].astype(float)

    def reset(self, rows: np.ndarray) -> None:
        """Eq. 1's gap in ``rows`` until their first action."""
        set_rows(self.gap, rows, np.nan)

    def estimate(self, world: BatchedWorld) -> VehicleEstimates:
        """``time_gap``'s estimates with the actions' gaps."""
        estimate = super().estimate(world)
        return estimate._replace(gap=np.where(np.isnan(self.gap), estimate.gap, self.gap))


class LearnedPredictor:
    """The prediction is the action: states relative to the observed position now."""

    def __init__(self, params: Params) -> None:
        steps, vp = params.prediction_steps, params.ped_max_speed
        reach = vp * params.dt * np.arange(1, steps + 1)[:, None]
        high = np.hstack([reach, reach, np.full((steps, 2), vp)])
        self.action_space = _box(-high, high, (steps, 4))
        self.steps = steps
        self.offsets = np.zeros((steps, 4))

    def set_action(self, action: list[Any]) -> None:
        """Store the predicted states relative to now, ``(prediction_steps, 4)``."""
        self.offsets = np.array(action, dtype=float).reshape(self.steps, 4)

    def reset(self) -> None:
        """Predict the pedestrian standing still until the first action."""
        self.offsets = np.zeros((self.steps, 4))

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        """The action's first ``horizon`` states, positions moved to the observed one.

        Raises:
            ValueError: for a horizon longer than the action's ``prediction_steps``.
        """
        if not 1 <= horizon <= self.steps:
            raise ValueError(
                f"horizon = {horizon!r}: the learned predictor's action covers 1..{self.steps} "
                "steps (prediction_steps)"
            )
        out = self.offsets[:horizon].copy()
        out[:, :2] += history[-1, :2]
        return out

    def batched(self, num_envs: int) -> BatchedLearnedPredictor:
        """The batched form: one predicted trajectory per episode."""
        return BatchedLearnedPredictor(self, num_envs)


class BatchedLearnedPredictor:
    """:class:`LearnedPredictor` for B episodes; actions ``(B, 1, prediction_steps, 4)``."""

    def __init__(self, layer: LearnedPredictor, num_envs: int) -> None:
        self.layer = layer
        self.action_space = layer.action_space
        self.offsets = np.zeros((num_envs, 1, layer.steps, 4))

    def set_action(self, actions: np.ndarray) -> None:
        """Store each episode's predicted states relative to now."""
        self.offsets = actions.astype(float).reshape(self.offsets.shape)

    def reset(self, rows: np.ndarray) -> None:
        """Predict standing still in ``rows`` until their first action."""
        self.offsets[rows] = 0.0

    def predict(
        self, history: np.ndarray, length: np.ndarray, horizon: int, dt: float
    ) -> np.ndarray:
        """Each episode's action, positions moved to its observed one."""
        out = self.offsets[:, :, :horizon].copy()
        now = np.take_along_axis(history, np.maximum(length - 1, 0)[:, None, None, None], axis=2)[
            :, :, 0
        ]
        out[..., :2] += now[:, :, None, :2]
        return out


class LearnedPedestrianMotion(PointMassPedestrian):
    """The pedestrian's acceleration is the action, under ``point_mass``'s limits."""

    def __init__(self, params: Params) -> None:
        super().__init__(params)
        limit = params.ped_max_accel
        self.action_space = _box(-limit, limit, (2,))
        self.ax = self.ay = 0.0

    def set_action(self, action: list[float]) -> None:
        """Store the acceleration [m/s^2] for the next step."""
        self.ax, self.ay = float(action[0]), float(action[1])

    def reset(self) -> None:
        """No acceleration until the first action."""
        self.ax = self.ay = 0.0

    def advance(self, world: World | BatchedWorld, fx: Any, fy: Any) -> None:
        """Advance under the action's force m_p a (the interaction layer's is not used)."""
        super().advance(world, self.mass * self.ax, self.mass * self.ay)

    def batched(self, num_envs: int) -> BatchedLearnedPedestrianMotion:  # type: ignore[override]
        """The batched form: one acceleration per episode, the same integration."""
        return BatchedLearnedPedestrianMotion(self, num_envs)


class BatchedLearnedPedestrianMotion:
    """:class:`LearnedPedestrianMotion` for B episodes; actions ``(B, 1, 2)``."""

    def __init__(self, layer: LearnedPedestrianMotion, num_envs: int) -> None:
        self.layer = layer
        self.action_space = layer.action_space
        self.ax = np.zeros((num_envs, 1))
        self.ay = np.zeros((num_envs, 1))

    def set_action(self, actions: np.ndarray) -> None:
        """Store each episode's acceleration [m/s^2]."""
        self.ax, self.ay = actions[:, :, 0].astype(float), actions[:, :, 1].astype(float)

    def reset(self, rows: np.ndarray) -> None:
        """No acceleration in ``rows`` until their first action."""
        set_rows(self.ax, rows, 0.0)
        set_rows(self.ay, rows, 0.0)

    def advance(self, world: BatchedWorld, fx: np.ndarray, fy: np.ndarray) -> None:
        """Advance under the actions' forces m_p a, as ``point_mass`` integrates."""
        mass = self.layer.mass
        PointMassPedestrian.advance(self.layer, world, mass * self.ax, mass * self.ay)


class LearnedVehicleMotion(LongitudinalVehicle):
    """The applied command is the action, through ``longitudinal``'s actuator limits."""

    def __init__(self, params: Params) -> None:
        super().__init__(params)
        self.action_space = _box(params.u_min, params.u_max, (1,))
        self.u_cmd = 0.0

    def set_action(self, action: list[float]) -> None:
        """Store the command [m/s^2] for the next step."""
        self.u_cmd = float(action[0])

    def reset(self) -> None:
        """No command until the first action."""
        self.u_cmd = 0.0

    def limit(self, world: World | BatchedWorld, u: Any) -> Any:
        """The action (not the controller's ``u``) through the actuator limits."""
        return super().limit(world, self.u_cmd)

    def batched(self, num_envs: int) -> BatchedLearnedVehicleMotion:  # type: ignore[override]
        """The batched form: one command per episode, the same actuator limits."""
        return BatchedLearnedVehicleMotion(self, num_envs)


class BatchedLearnedVehicleMotion(BatchedCommand):
    """:class:`LearnedVehicleMotion` for B episodes; actions ``(B, 1, 1)``."""

    def __init__(self, layer: LearnedVehicleMotion, num_envs: int) -> None:
        super().__init__(layer.action_space, num_envs)
        self.layer = layer

    def reset(self, rows: np.ndarray, percept: Any = None) -> None:
        """No command in ``rows`` until their first action."""
        set_rows(self.u_cmd, rows, 0.0)

    def limit(self, world: BatchedWorld, u: np.ndarray) -> np.ndarray:
        """The actions (not the controller's ``u``) through ``longitudinal``'s limits."""
        limited: np.ndarray = LongitudinalVehicle.limit(self.layer, world, self.u_cmd)
        return limited

    def advance(self, world: BatchedWorld, u: np.ndarray) -> None:
        """One step of eq. 9 under the applied commands."""
        self.layer.advance(world, u)


@hookimpl
def register_gap_estimators(register: Register) -> None:
    """Register the ``learned`` gap estimator."""
    register("learned", LearnedGapEstimator)


@hookimpl
def register_pedestrian_models(register: Register) -> None:
    """Register the ``learned`` pedestrian."""
    register("learned", LearnedPedestrian)


@hookimpl
def register_pedestrian_dynamics(register: Register) -> None:
    """Register the ``learned`` pedestrian motion."""
    register("learned", LearnedPedestrianMotion)


@hookimpl
def register_predictors(register: Register) -> None:
    """Register the ``learned`` predictor."""
    register("learned", LearnedPredictor)


@hookimpl
def register_vehicle_controllers(register: Register) -> None:
    """Register the ``learned`` vehicle."""
    register("learned", LearnedVehicle)


@hookimpl
def register_vehicle_dynamics(register: Register) -> None:
    """Register the ``learned`` vehicle motion."""
    register("learned", LearnedVehicleMotion)
