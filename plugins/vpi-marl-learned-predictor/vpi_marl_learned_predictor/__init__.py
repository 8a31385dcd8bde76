"""A vpi_marl plugin: a learned pedestrian trajectory predictor, ``learned_mlp``.

A small MLP, trained on pedestrian tracks simulated with vpi_marl itself, corrects the
constant-velocity prediction (:mod:`vpi_marl_learned_predictor.predictor`). Inference
needs only numpy; training (``python -m vpi_marl_learned_predictor.train``) needs the
``train`` extra (torch). After ``pip install``, select it by name::

    vpi_marl.run_episode(predictor="learned_mlp", vehicle="mpc")
"""

from __future__ import annotations

from vpi_marl import hookimpl
from vpi_marl.hookspecs import Register
from vpi_marl_learned_predictor.predictor import RECORD, WEIGHTS, LearnedPredictor

#: The name this plugin registers its predictor under.
NAME = "learned_mlp"

__all__ = ["NAME", "RECORD", "WEIGHTS", "LearnedPredictor", "register_predictors"]


@hookimpl
def register_predictors(register: Register) -> None:
    """Register ``learned_mlp``."""
    register(NAME, LearnedPredictor)
