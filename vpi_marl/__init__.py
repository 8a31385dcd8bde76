"""vpi_marl: vehicle-pedestrian interaction at uncontrolled crossings.

The multi-state social force framework (Yang, Redmill and Özgüner, IV 2020) as a
PettingZoo parallel environment whose perception, interaction and motion layers are
plugins.
"""

from vpi_marl.hookspecs import hookimpl
from vpi_marl.params import PRESETS, Params, make_params
from vpi_marl.protocols import (
    GapEstimator,
    PedestrianDynamics,
    PedestrianModel,
    Predictor,
    VehicleController,
    VehicleDynamics,
)
from vpi_marl.runner import EpisodeResult, run_episode

__version__ = "0.1.0"

#: The environment's id in PettingZoo's registry: ``pettingzoo.make("parallel", ENV_ID)``.
ENV_ID = "vpi_marl/crossing_v0"


def _register_with_pettingzoo() -> None:
    try:
        from pettingzoo import register
    except ImportError:  # PettingZoo releases without a registry
        return
    register("parallel", ENV_ID, entry_point="vpi_marl.crossing_v0:parallel_env")
    register("aec", ENV_ID, entry_point="vpi_marl.crossing_v0:env")


_register_with_pettingzoo()

__all__ = [
    "ENV_ID",
    "PRESETS",
    "EpisodeResult",
    "GapEstimator",
    "Params",
    "PedestrianDynamics",
    "PedestrianModel",
    "Predictor",
    "VehicleController",
    "VehicleDynamics",
    "__version__",
    "hookimpl",
    "make_params",
    "run_episode",
]
