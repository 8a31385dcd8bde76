"""The batched world and percepts: an array per field of the per-episode ones.

The per-episode forms are :mod:`vpi_marl.world` and :mod:`vpi_marl.percepts`.

Shapes: ``t`` and ``k`` are ``(B,)``; pedestrian fields ``(B, n_ped)``; vehicle fields
``(B, n_veh)``; an estimate of the vehicle seen by each pedestrian ``(B, n_ped)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from vpi_marl.params import Params
from vpi_marl.percepts import VehicleEstimate
from vpi_marl.world import World

if TYPE_CHECKING:
    from vpi_marl.batched.track import BatchedTrack


def set_rows(array: np.ndarray, rows: np.ndarray, values: Any) -> None:
    """``array[rows] = values``, by ``put`` for a ``(B, 1)`` array (a few times cheaper).

    A ``(B, 1)`` array's row numbers are its flat indices; ``values`` is then a number or
    one per row.
    """
    if array.shape[1:] == (1,):
        array.put(rows, values)
    else:
        array[rows] = values


#: The fields of :class:`BatchedWorld` per pedestrian and per vehicle.
PEDESTRIAN_FIELDS = ("ped_x", "ped_y", "ped_vx", "ped_vy", "ped_desired_speed", "gap_threshold")
VEHICLE_FIELDS = ("veh_s", "veh_v", "veh_u", "veh_desired_speed")


@dataclass(slots=True)
class BatchedWorld:
    """The truth of B episodes (:class:`vpi_marl.world.World` with arrays)."""

    params: Params
    t: np.ndarray  #: (B,) time [s]
    k: np.ndarray  #: (B,) step index
    ped_x: np.ndarray  #: (B, n_ped) position x [m]
    ped_y: np.ndarray  #: (B, n_ped) position y [m]
    ped_vx: np.ndarray  #: (B, n_ped) velocity x [m/s]
    ped_vy: np.ndarray  #: (B, n_ped) velocity y [m/s]
    ped_desired_speed: np.ndarray  #: (B, n_ped) v0 [m/s]
    gap_threshold: np.ndarray  #: (B, n_ped) tau_gap [s]
    veh_s: np.ndarray  #: (B, n_veh) reference position s [m]
    veh_v: np.ndarray  #: (B, n_veh) speed [m/s]
    veh_u: np.ndarray  #: (B, n_veh) command applied in the previous step [m/s^2]
    veh_desired_speed: np.ndarray  #: (B, n_veh) desired speed [m/s]

    @classmethod
    def zeros(cls, params: Params, num_envs: int, n_ped: int = 1, n_veh: int = 1) -> BatchedWorld:
        """A world of ``num_envs`` episodes, every field zero."""
        ped = {name: np.zeros((num_envs, n_ped)) for name in PEDESTRIAN_FIELDS}
        veh = {name: np.zeros((num_envs, n_veh)) for name in VEHICLE_FIELDS}
        return cls(params, np.zeros(num_envs), np.zeros(num_envs, dtype=np.int64), **ped, **veh)

    @property
    def num_envs(self) -> int:
        """B, the number of episodes."""
        return len(self.t)

    def vehicle_box(self) -> tuple[np.ndarray, np.ndarray, float, float]:
        """The vehicle rectangles ``(x_min, x_max, y_min, y_max)`` [m]; x ``(B, n_veh)``."""
        p = self.params
        half = 0.5 * p.vehicle_width
        s = self.veh_s
        return (
            s - p.rear_overhang,
            s + p.front_overhang,
            p.lane_centre_y - half,
            p.lane_centre_y + half,
        )

    def take(self, rows: np.ndarray) -> BatchedWorld:
        """The episodes ``rows`` as a world of their own (copies; episode n is ``rows[n]``)."""
        fields = ("t", "k", *PEDESTRIAN_FIELDS, *VEHICLE_FIELDS)
        return BatchedWorld(
            self.params, **{name: getattr(self, name).take(rows, 0) for name in fields}
        )

    def row(self, i: int, world: World) -> World:
        """Write episode ``i`` (agent 0 of each role) into the per-episode ``world``."""
        world.t = float(self.t[i])
        world.k = int(self.k[i])
        for name in PEDESTRIAN_FIELDS + VEHICLE_FIELDS:
            setattr(world, name, float(getattr(self, name)[i, 0]))
        return world

    def set_row(self, i: int, world: World) -> None:
        """Copy the per-episode ``world``'s agent states into episode ``i``."""
        for name in PEDESTRIAN_FIELDS + VEHICLE_FIELDS:
            getattr(self, name)[i, 0] = getattr(world, name)


class VehicleEstimates(NamedTuple):
    """What each pedestrian perceives of the vehicle (:class:`VehicleEstimate`), ``(B, n_ped)``."""

    front: np.ndarray  #: front bumper x [m]
    rear: np.ndarray  #: rear bumper x [m]
    y_min: np.ndarray  #: near side of the vehicle's body, y [m]
    y_max: np.ndarray  #: far side of the vehicle's body, y [m]
    speed: np.ndarray  #: speed [m/s]
    accel: np.ndarray  #: the command applied in the last step [m/s^2]
    gap: np.ndarray  #: time gap t_gap [s] (eq. 1); inf when stopped

    def box(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The vehicle rectangles ``(x_min, x_max, y_min, y_max)`` [m]."""
        return self.rear, self.front, self.y_min, self.y_max

    def row(self, i: int) -> VehicleEstimate:
        """Episode ``i``'s estimate (pedestrian 0)."""
        return VehicleEstimate(*(float(values[i, 0]) for values in self))

    @classmethod
    def stack(cls, estimates: list[VehicleEstimate]) -> VehicleEstimates:
        """The batched estimate of one per-episode estimate per row."""
        columns = zip(*estimates, strict=True)
        return cls(*(np.array(column, dtype=float)[:, None] for column in columns))


@dataclass(slots=True)
class PedestrianPercepts:
    """Each pedestrian's own state and estimate of the vehicle (``(B, n_ped)`` each)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    desired_speed: np.ndarray
    gap_threshold: np.ndarray
    vehicle: VehicleEstimates


@dataclass(slots=True)
class VehiclePercepts:
    """Each vehicle's own state and view of the pedestrians (``(B, n_veh)`` each)."""

    pedestrian: BatchedTrack
    t: np.ndarray
    s: np.ndarray
    front: np.ndarray
    v: np.ndarray
    u: np.ndarray
    desired_speed: np.ndarray
    #: bumper-to-bumper gap [m] to the vehicle ahead in the same lane (inf: none)
    leader_gap: np.ndarray | float = math.inf
    leader_speed: np.ndarray | float = 0.0  #: that vehicle's speed [m/s]
