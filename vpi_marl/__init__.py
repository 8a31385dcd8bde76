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

__all__ = [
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
