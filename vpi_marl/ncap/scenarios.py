"""The Euro NCAP pedestrian tests as scenario layers: ``ncap_cpna_25`` and the others.

Each draws its test's run (:func:`vpi_marl.ncap.protocol.scenario_of`) at the vehicle
speed fixed by ``options={"vehicle_speed": v}`` [m/s], any in ``(0, v_max]``, on the
protocol's grid or off it (to train or study a vehicle between the test speeds), or
else at one of its protocol's test speeds drawn uniformly. Settings: ``impact`` (the
impact location [% of the vehicle width], default the test's) and ``protocol`` (whose
speeds are drawn; by default the first protocol with the test). The target itself is
the pedestrian layer ``ncap_target``, with the test's path and acceleration distance:
the scenario's timing assumes them, and :func:`vpi_marl.ncap.env_kwargs` gives a
test's scenario, target and time limit together.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.ncap.protocol import KMH, PROTOCOLS, TESTS, NcapTest, scenario_of
from vpi_marl.params import Params
from vpi_marl.scenario import Scenario, check_option_keys, finite_option
from vpi_marl.settings import Settings, setting


@dataclass(frozen=True)
class NcapSettings(Settings):
    """A test's variant: where it is timed to hit, and which protocol's speeds it draws."""

    impact: float | None = setting(
        None,
        "%",
        "impact location, share of the vehicle width (None: the test's)",
        ge=0.0,
        le=100.0,
    )
    protocol: str | None = setting(
        None,
        "-",
        "the protocol whose speeds are drawn (None: the first with the test)",
        choices=PROTOCOLS,
    )


class NcapScenario:
    """One test's runs (see the module)."""

    option_keys: tuple[str, ...] = ("vehicle_speed",)

    def __init__(self, test: NcapTest, params: Params, settings: NcapSettings | None = None):
        self.test = test
        self.params = params
        self.settings = settings or NcapSettings()
        self.impact = test.impact if self.settings.impact is None else self.settings.impact
        protocol = self.settings.protocol or next(p for p in PROTOCOLS if test.speeds(p))
        self.speeds = test.speeds_in(protocol)
        scenario_of(test, params, self.speeds[0] * KMH, self.impact)  # bad settings raise

    def sample(self, rng: np.random.Generator, options: Mapping[str, Any]) -> Scenario:
        """The run at ``options["vehicle_speed"]`` [m/s], else at a drawn test speed."""
        check_option_keys(options, self.option_keys)
        speed = self.speeds[int(rng.integers(len(self.speeds)))] * KMH
        if "vehicle_speed" in options:
            speed = finite_option("vehicle_speed", options["vehicle_speed"])
        return scenario_of(self.test, self.params, speed, self.impact)


def _factory(test: NcapTest) -> Any:
    def build(params: Params, settings: NcapSettings | None = None) -> NcapScenario:
        return NcapScenario(test, params, settings)

    build.__qualname__ = build.__name__ = f"ncap_{test.name}"
    return build


@hookimpl
def register_scenarios(register: Register) -> None:
    """Register one scenario per test: ``ncap_cpna_25``, ``ncap_cpna_50``, ..."""
    for test in TESTS.values():
        register(test.scenario_name, _factory(test), NcapSettings)
