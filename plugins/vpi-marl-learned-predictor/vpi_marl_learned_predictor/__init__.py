"""A vpi_marl plugin: a learned pedestrian trajectory predictor, ``learned_mlp``.

A small MLP, trained on pedestrian tracks simulated with vpi_marl itself, corrects the
constant-velocity prediction (:mod:`vpi_marl_learned_predictor.predictor`). Inference
needs only numpy; training (``python -m vpi_marl_learned_predictor.train``) needs the
``train`` extra (torch). After ``pip install``, select it by name, with other weights
as its setting::

    vpi_marl.run_episode(predictor="learned_mlp", vehicle="mpc")
    vpi_marl.run_episode(predictor={"type": "learned_mlp", "weights": "my/mlp.npz"})
"""

from __future__ import annotations

from vpi_marl import hookimpl
from vpi_marl.hookspecs import Register
from vpi_marl_learned_predictor.predictor import (
    RECORD,
    WEIGHTS,
    LearnedPredictor,
    LearnedPredictorSettings,
)

#: The name this plugin registers its predictor under.
NAME = "learned_mlp"

__all__ = [
    "NAME",
    "RECORD",
    "WEIGHTS",
    "LearnedPredictor",
    "LearnedPredictorSettings",
    "register_predictors",
]


@hookimpl
def register_predictors(register: Register) -> None:
    """Register ``learned_mlp`` with its settings class."""
    register(NAME, LearnedPredictor, settings=LearnedPredictorSettings)
