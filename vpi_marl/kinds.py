"""The one table of layer kinds: each role's perception, interaction and motion layer.

And the world's set-up, the ``scenario`` kind (role ``"world"``, stage ``"setup"``): the
layer that draws each episode's initial conditions.

:data:`KINDS` drives everything that lists the kinds: the registration hooks
(:mod:`vpi_marl.hookspecs`), the layer keyword arguments of the environments, the runner
and the experiment, the command line's ``--layer KIND=...`` and per-kind flags, the
contract checks of :mod:`vpi_marl.testing` and the documentation. Adding a kind is one
entry here (and its protocol, default layer and check).
"""

from __future__ import annotations

from dataclasses import dataclass

from vpi_marl import protocols

#: The two roles, in the order of their agents.
ROLES: tuple[str, str] = ("pedestrian", "vehicle")
#: The three stages of a role's stack (paper Fig. 2), in the order of a step.
STAGES: tuple[str, str, str] = ("perception", "interaction", "motion")
#: The role and stage of the kinds that are no road user's: the world's set-up.
WORLD, SETUP = "world", "setup"


@dataclass(frozen=True)
class LayerKind:
    """One layer kind: who has it, how it is registered, its contract and its default."""

    name: str  #: the kind, also its keyword argument and its ``--layer`` name
    role: str  #: "pedestrian", "vehicle", or "world" (the set-up of an episode)
    stage: str  #: "perception", "interaction" or "motion"; "setup" for the world
    hook: str  #: the registration hook a plugin implements
    protocol: type  #: the contract its layers satisfy (:mod:`vpi_marl.protocols`)
    default: str  #: the layer used when none is named
    check: str  #: its contract check in :mod:`vpi_marl.testing`
    summary: str  #: what its layers do, in one line

    @property
    def flag(self) -> str:
        """The command line's per-kind flag: ``--gap-estimator`` for ``gap_estimator``."""
        return "--" + self.name.replace("_", "-")


KINDS: tuple[LayerKind, ...] = (
    LayerKind(
        "gap_estimator",
        "pedestrian",
        "perception",
        "register_gap_estimators",
        protocols.GapEstimator,
        "time_gap",
        "check_gap_estimator",
        "what the pedestrian sees of the vehicle: its contour, speed and time gap",
    ),
    LayerKind(
        "pedestrian",
        "pedestrian",
        "interaction",
        "register_pedestrian_models",
        protocols.PedestrianModel,
        "social_force",
        "check_pedestrian_model",
        "the force on the pedestrian and its crossing phase",
    ),
    LayerKind(
        "pedestrian_dynamics",
        "pedestrian",
        "motion",
        "register_pedestrian_dynamics",
        protocols.PedestrianDynamics,
        "point_mass",
        "check_pedestrian_dynamics",
        "the pedestrian's motion under its speed and acceleration limits",
    ),
    LayerKind(
        "predictor",
        "vehicle",
        "perception",
        "register_predictors",
        protocols.Predictor,
        "constant_velocity",
        "check_predictor",
        "the pedestrian's future states, predicted from its observed track",
    ),
    LayerKind(
        "vehicle",
        "vehicle",
        "interaction",
        "register_vehicle_controllers",
        protocols.VehicleController,
        "oac",
        "check_vehicle_controller",
        "the vehicle's longitudinal acceleration command",
    ),
    LayerKind(
        "vehicle_dynamics",
        "vehicle",
        "motion",
        "register_vehicle_dynamics",
        protocols.VehicleDynamics,
        "longitudinal",
        "check_vehicle_dynamics",
        "the vehicle's actuator limits and longitudinal dynamics",
    ),
    LayerKind(
        "scenario",
        WORLD,
        SETUP,
        "register_scenarios",
        protocols.ScenarioSampler,
        "paper_crossing",
        "check_scenario",
        "each episode's initial conditions: who starts where, how fast, with which gap",
    ),
)

#: The kinds by name.
KIND: dict[str, LayerKind] = {kind.name: kind for kind in KINDS}
#: Every kind's name, in the table's order.
KIND_NAMES: tuple[str, ...] = tuple(KIND)
#: The kinds of the road users' stacks, stepped every step (all but the world's set-up).
STEP_KINDS: tuple[LayerKind, ...] = tuple(kind for kind in KINDS if kind.role in ROLES)
#: The default layer of every kind.
DEFAULT_LAYERS: dict[str, str] = {kind.name: kind.default for kind in KINDS}
