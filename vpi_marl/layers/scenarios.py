"""The built-in scenario: the paper's crossing (Sec. VI), one pedestrian and one vehicle.

``paper_crossing`` draws each episode as :func:`vpi_marl.scenario.sample_scenario` does:
the vehicle's start from the grid of d_front,0 and speeds, tau_gap and v0 from the
preset's normal distributions, in that order from the episode's generator.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.params import Params
from vpi_marl.scenario import OPTION_KEYS, Scenario, sample_scenario


class PaperCrossing:
    """The paper's crossing: the near kerb, the near lane, the grid of vehicle starts."""

    option_keys: tuple[str, ...] = OPTION_KEYS

    def __init__(self, params: Params) -> None:
        self.params = params

    def sample(self, rng: np.random.Generator, options: Mapping[str, Any]) -> Scenario:
        """One episode's draw (:func:`~vpi_marl.scenario.sample_scenario`)."""
        return sample_scenario(self.params, rng, dict(options) if options else None)


@hookimpl
def register_scenarios(register: Register) -> None:
    """Register ``paper_crossing``."""
    register("paper_crossing", PaperCrossing)
