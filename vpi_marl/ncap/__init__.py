"""The Euro NCAP pedestrian tests: scenarios, the target, the grid, the report.

``vpi-marl ncap --vehicle oac`` runs them (docs/ncap.md); from Python::

    from vpi_marl import ncap

    points = ncap.run_tests(ncap.tests_of("v4.5.1"), layers={"vehicle": "oac"})
    env = crossing_v0.parallel_env(**ncap.env_kwargs("CPNA-25"), vehicle="learned")
"""

from vpi_marl.ncap.protocol import PROTOCOLS, TESTS, NcapTest, colour, scenario_of, tests_of
from vpi_marl.ncap.run import TestPoint, env_kwargs, run_tests

__all__ = [
    "PROTOCOLS",
    "TESTS",
    "NcapTest",
    "TestPoint",
    "colour",
    "env_kwargs",
    "run_tests",
    "scenario_of",
    "tests_of",
]
