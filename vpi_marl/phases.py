"""The pedestrian's crossing phases: part of the layer contract, not of one model.

Every pedestrian interaction layer reports its :class:`Phase`; the core uses it to end
episodes (the pedestrian is done in :attr:`Phase.FINISH`; see
:meth:`vpi_marl.simulation.Simulation.status`), to test collisions where a
preset limits them to crossing, and for the episode metrics. The integer codes are what
the environment's infos carry (``ped_phase``). A model without a state machine can
report the phase of its position with :class:`PhaseOfPosition`.
"""

from __future__ import annotations

import enum
from typing import Any

import numpy as np

from vpi_marl.ops import select
from vpi_marl.params import Params


class Phase(enum.IntEnum):
    """A crossing phase and its integer code (paper Sec. III-B; Fig. 2's states).

    The codes are stable; later versions may add phases with new codes, so code that
    reads them should not assume the list is closed.
    """

    #: Walking from the sidewalk to the waiting area at the kerb.
    APPROACH = 0
    #: At the waiting area, judging the gap.
    WAIT = 1
    #: On the road.
    CROSS = 2
    #: The crossing is over (the body has left the vehicle's lane, or reached the far
    #: road edge): the pedestrian is done.
    FINISH = 3

    @property
    def label(self) -> str:
        """The phase's name in lower case, as in trajectories and the results store."""
        return self.name.lower()


# Looked up once: reading an enum member off its class costs more than a global.
_APPROACH, _WAIT, _CROSS, _FINISH = Phase.APPROACH, Phase.WAIT, Phase.CROSS, Phase.FINISH
#: The phases by number.
_PHASES = (_APPROACH, _WAIT, _CROSS, _FINISH)


class PhaseOfPosition:
    """The phase of a pedestrian at lateral position ``y``, without a state machine.

    ``APPROACH`` before the waiting area, ``WAIT`` from it to the road edge, ``CROSS``
    on the road, ``FINISH`` once the crossing is over by ``finish_rule`` (past W_lane +
    R_p, or within ``finish_tolerance`` of the far road edge).
    """

    def __init__(self, params: Params) -> None:
        if params.finish_rule == "vehicle_lane":
            self.finish_from = params.lane_width + params.ped_radius
        else:
            self.finish_from = params.road_width - params.finish_tolerance
        self.wait_from = params.wait_y - params.wait_tolerance

    def __call__(self, y: Any) -> Any:
        """The phase at lateral position ``y`` [m] (a float; or an array, of phase numbers)."""
        code = select(
            y >= self.finish_from, 3, select(y >= 0.0, 2, select(y > self.wait_from, 1, 0))
        )
        return code if isinstance(code, np.ndarray) else _PHASES[code]
