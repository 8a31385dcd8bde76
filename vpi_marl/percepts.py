"""What each role knows: the percepts its interaction layer decides on.

Information flows only through perception. The pedestrian's gap estimator turns the
world into a :class:`VehicleEstimate`; the vehicle's observed pedestrian track and its
predictor's output are its view of the pedestrian (:class:`~vpi_marl.protocols.PredictionFeed`).
The host keeps one :class:`PedestrianPercept` and one :class:`VehiclePercept` per
simulation, updated in place after every step: the role's own state (which it knows
exactly) and its latest perception of the other. Interaction layers read them and never
the :class:`~vpi_marl.world.World`, and must not write them; a layer may keep the
percept it was given at reset, which always shows the present (the ``learned``
pedestrian reads its phase off it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from vpi_marl.protocols import PredictionFeed


class VehicleEstimate(NamedTuple):
    """What the pedestrian perceives of the vehicle: a gap estimator's output.

    Positions are in the road frame (x along the road, y across it) [m].
    """

    front: float  #: front bumper x [m]
    rear: float  #: rear bumper x [m]
    y_min: float  #: near side of the vehicle's body, y [m]
    y_max: float  #: far side of the vehicle's body, y [m]
    speed: float  #: speed [m/s]
    accel: float  #: the command applied in the last step [m/s^2]
    gap: float  #: time gap t_gap [s] (paper eq. 1); ``math.inf`` when stopped

    def box(self) -> tuple[float, float, float, float]:
        """The vehicle rectangle ``(x_min, x_max, y_min, y_max)`` [m]."""
        return self.rear, self.front, self.y_min, self.y_max


#: An estimate before anything is perceived (NaN geometry, no gap); replaced at reset.
NO_VEHICLE = VehicleEstimate(*(float("nan"),) * 6, gap=float("inf"))


@dataclass(slots=True)
class PedestrianPercept:
    """The pedestrian's own state and its estimate of the vehicle, now."""

    t: float = 0.0  #: time [s]
    x: float = 0.0  #: own position x [m]
    y: float = 0.0  #: own position y [m]
    vx: float = 0.0  #: own velocity x [m/s]
    vy: float = 0.0  #: own velocity y [m/s]
    desired_speed: float = 0.0  #: own comfortable walking speed v0 [m/s]
    gap_threshold: float = 0.0  #: own accepted gap tau_gap [s]
    vehicle: VehicleEstimate = NO_VEHICLE  #: the gap estimator's latest output


@dataclass(slots=True)
class VehiclePercept:
    """The vehicle's own state and its view of the pedestrian, now."""

    pedestrian: PredictionFeed  #: the observed pedestrian track and its prediction
    t: float = 0.0  #: time [s]
    s: float = 0.0  #: own reference position s [m]
    front: float = 0.0  #: own front bumper x [m]
    v: float = 0.0  #: own speed [m/s]
    u: float = 0.0  #: own command applied in the last step [m/s^2]
    desired_speed: float = 0.0  #: own desired speed v_0,veh [m/s]
    #: bumper-to-bumper gap [m] to the vehicle ahead in the same lane (inf: none)
    leader_gap: float = math.inf
    leader_speed: float = 0.0  #: that vehicle's speed [m/s] (0 when there is none)
