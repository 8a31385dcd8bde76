"""vpi_marl: vehicle-pedestrian interaction at uncontrolled crossings.

The multi-state social force framework (Yang, Redmill and Özgüner, IV 2020) as a
PettingZoo parallel environment whose perception, interaction and motion layers are
plugins.
"""

from vpi_marl.hookspecs import hookimpl
from vpi_marl.kinds import KINDS, LayerKind
from vpi_marl.params import PRESETS, Params, make_params
from vpi_marl.percepts import PedestrianPercept, VehicleEstimate, VehiclePercept
from vpi_marl.phases import Phase
from vpi_marl.protocols import (
    ActionDriven,
    EpisodeReporter,
    GapEstimator,
    PedestrianDynamics,
    PedestrianModel,
    PredictionFeed,
    Predictor,
    ScenarioSampler,
    Stochastic,
    VehicleController,
    VehicleDynamics,
)
from vpi_marl.runner import EpisodeResult, run_episode
from vpi_marl.settings import REQUIRED, Settings, setting
from vpi_marl.specs import LayerSpec

__version__ = "0.2.0"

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

#: The single-role Gymnasium envs: ``gymnasium.make(VEHICLE_ENV_ID)`` after ``import
#: vpi_marl``, or ``gymnasium.make("vpi_marl:" + VEHICLE_ENV_ID)`` without it (Gymnasium
#: 1.x imports the module named before the colon; it has no entry-point plugins).
#: ``gymnasium.make_vec`` of either id gives its native vector env (:mod:`vpi_marl.vector`).
VEHICLE_ENV_ID = "vpi_marl/Vehicle-v0"
#: The pedestrian's single-role Gymnasium env (see ``VEHICLE_ENV_ID``).
PEDESTRIAN_ENV_ID = "vpi_marl/Pedestrian-v0"
#: ``vehicle_0`` of a crowd learned, the rest simulated (:mod:`vpi_marl.crowd.gym`).
CROWD_VEHICLE_ENV_ID = "vpi_marl/CrowdVehicle-v0"
#: ``pedestrian_0`` of a crowd learned, the rest simulated (:mod:`vpi_marl.crowd.gym`).
CROWD_PEDESTRIAN_ENV_ID = "vpi_marl/CrowdPedestrian-v0"


def _register_with_gymnasium() -> None:
    import gymnasium

    for env_id, entry_point, vector_entry_point in (
        (VEHICLE_ENV_ID, "vpi_marl.vehicle_v0:VehicleEnv", "vpi_marl.vector:VehicleVectorEnv"),
        (
            PEDESTRIAN_ENV_ID,
            "vpi_marl.pedestrian_v0:PedestrianEnv",
            "vpi_marl.vector:PedestrianVectorEnv",
        ),
    ):
        if env_id not in gymnasium.registry:
            gymnasium.register(
                env_id, entry_point=entry_point, vector_entry_point=vector_entry_point
            )
    for env_id, agent in (
        (CROWD_VEHICLE_ENV_ID, "vehicle_0"),
        (CROWD_PEDESTRIAN_ENV_ID, "pedestrian_0"),
    ):
        if env_id not in gymnasium.registry:
            gymnasium.register(
                env_id,
                entry_point="vpi_marl.crowd.gym:CrowdAgentEnv",
                vector_entry_point="vpi_marl.crowd.gym:CrowdAgentVectorEnv",
                kwargs={"agent": agent},
            )


_register_with_gymnasium()

__all__ = [
    "CROWD_PEDESTRIAN_ENV_ID",
    "CROWD_VEHICLE_ENV_ID",
    "ENV_ID",
    "KINDS",
    "PEDESTRIAN_ENV_ID",
    "PRESETS",
    "REQUIRED",
    "VEHICLE_ENV_ID",
    "ActionDriven",
    "EpisodeReporter",
    "EpisodeResult",
    "GapEstimator",
    "LayerKind",
    "LayerSpec",
    "Params",
    "PedestrianDynamics",
    "PedestrianModel",
    "PedestrianPercept",
    "Phase",
    "PredictionFeed",
    "Predictor",
    "ScenarioSampler",
    "Settings",
    "Stochastic",
    "VehicleController",
    "VehicleDynamics",
    "VehicleEstimate",
    "VehiclePercept",
    "__version__",
    "hookimpl",
    "make_params",
    "run_episode",
    "setting",
]
