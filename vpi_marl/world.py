"""The shared state of one crossing scenario: the truth, which only perception reads.

A single mutable object with plain float attributes: perception and motion layers read
it, only the motion layers and the simulation write it; interaction layers decide on
their percepts (:mod:`vpi_marl.percepts`) instead. Positions are in metres, speeds in
m/s.
"""

from __future__ import annotations

from dataclasses import dataclass

from vpi_marl.params import Params

#: Lateral position of the crossing line [m]: the pedestrian crosses at x = 0.
CROSSING_X = 0.0


@dataclass(slots=True)
class World:
    """Current state of the road, the pedestrian and the vehicle."""

    params: Params
    t: float = 0.0  #: time [s]
    k: int = 0  #: step index
    ped_x: float = 0.0  #: pedestrian position x [m]
    ped_y: float = 0.0  #: pedestrian position y [m]
    ped_vx: float = 0.0  #: pedestrian velocity x [m/s]
    ped_vy: float = 0.0  #: pedestrian velocity y [m/s]
    ped_desired_speed: float = 1.4  #: the pedestrian's comfortable walking speed v0 [m/s]
    gap_threshold: float = 4.0  #: the pedestrian's accepted gap tau_gap [s]
    veh_s: float = 0.0  #: vehicle reference position s [m] (rear bumper + rear_overhang)
    veh_v: float = 0.0  #: vehicle speed [m/s]
    veh_u: float = 0.0  #: control action applied in the previous step [m/s^2]
    veh_desired_speed: float = 0.0  #: vehicle desired speed v_0,veh [m/s]

    @property
    def vehicle_front(self) -> float:
        """Front bumper position [m]."""
        return self.veh_s + self.params.front_overhang

    @property
    def vehicle_rear(self) -> float:
        """Rear bumper position [m]."""
        return self.veh_s - self.params.rear_overhang

    def vehicle_box(self) -> tuple[float, float, float, float]:
        """The vehicle rectangle ``(x_min, x_max, y_min, y_max)`` [m]."""
        p = self.params
        half = 0.5 * p.vehicle_width
        centre = p.lane_centre_y
        return (
            self.veh_s - p.rear_overhang,
            self.veh_s + p.front_overhang,
            centre - half,
            centre + half,
        )
