"""Contract checks for layer authors: does a layer keep its kind's contract?

One check per layer kind (:data:`vpi_marl.kinds.KINDS` names it; :data:`CHECKS` has
them by kind, :func:`check_layer` picks one). Each takes the layer as a registered
name, a spec ``{"type": name, **settings}``, a factory or an already built object, and
raises ``AssertionError`` naming the layer, the check and what was wrong; it returns
None when every check passes. Use them in a plugin's own tests::

    from vpi_marl.testing import check_predictor

    def test_my_predictor_keeps_the_contract():
        check_predictor(MyPredictor)

A factory is called as the host calls it: ``factory(params)``, or ``factory(params,
settings)`` for a layer with settings. Pass ``settings=`` (a
:class:`~vpi_marl.settings.Settings` instance, or the class for its defaults) to check
an unregistered factory that takes settings; a factory registered with a settings class
gets that class's defaults without it. A layer with required settings needs a spec or
``settings=``.

What every check does (the protocols are in :mod:`vpi_marl.protocols`, the shared rules
in :mod:`vpi_marl.testing.harness`, each kind's in its module):

* **Closed loop**: ``episodes`` episodes of the crossing with the layer in place of the
  default of its kind (:data:`vpi_marl.kinds.DEFAULT_LAYERS`: the social force
  pedestrian, OAC, and so on), through the same simulation core as ``run_episode``. The
  first is the paper's qualitative scenario (:data:`PAPER_EXAMPLE`), the others are
  drawn from a generator seeded by ``seed``. Every layer that takes RL actions
  (:class:`~vpi_marl.protocols.ActionDriven`, any kind) gets random actions from that
  generator every step; every layer that draws random numbers
  (:class:`~vpi_marl.protocols.Stochastic`) gets its generator through
  ``Simulation.reset(scenario, rng)``. Motion layers are also driven by a stress-test
  layer (:class:`FullForcePedestrian`, :class:`BangBangVehicle`) that asks for more than
  their limits allow. Every call is checked: outputs of the right type, finite; the
  percepts and the observed track read only; the shared world changed only by the
  motion layers, and only in their own agent's fields; the motion layers' limits kept
  (up to :data:`LIMIT_RTOL`); interaction layers and predictors unable to reach the
  world; numpy's and Python's global random states untouched.
* **Scenarios** (the world's set-up, :func:`check_scenario`) are checked on their draws
  instead: valid initial conditions, drawn from the given generator only, options
  honoured, and each drawn episode run on both engines (:mod:`vpi_marl.testing.scenario`).
* **Episode metrics**: a layer that reports them
  (:class:`~vpi_marl.protocols.EpisodeReporter`) must return a flat dict of names to
  numbers, text or None, no name the core's (:data:`vpi_marl.metrics.RESERVED_METRICS`,
  :data:`vpi_marl.crossing_v0.INFO_NAMES`).
* **The batched form** (a separate check, :func:`check_batched_form`): the same
  episodes in the single-episode and the batched engine, every state and metric
  compared; a layer without a ``batched`` method is checked through the per-episode
  adapter.
* **Determinism and reset**: after the other episodes, the first is run again on the
  same object (the host calls ``reset`` between episodes) and, given a name, a spec or
  a factory, on a freshly built one; every recorded step and metric must be identical.
"""

from __future__ import annotations

from collections.abc import Callable

from vpi_marl.kinds import KIND, KIND_NAMES, KINDS
from vpi_marl.params import Params
from vpi_marl.testing.batched import check_batched_form
from vpi_marl.testing.gap_estimator import check_gap_estimator
from vpi_marl.testing.harness import (
    LIMIT_RTOL,
    PAPER_EXAMPLE,
    REQUIRED_ATTRIBUTES,
    REQUIRED_METHODS,
    LayerLike,
    SettingsLike,
)
from vpi_marl.testing.pedestrian import check_pedestrian_model
from vpi_marl.testing.pedestrian_dynamics import check_pedestrian_dynamics
from vpi_marl.testing.predictor import check_predictor
from vpi_marl.testing.scenario import check_scenario
from vpi_marl.testing.stress import BangBangVehicle, FullForcePedestrian
from vpi_marl.testing.vehicle import check_vehicle_controller
from vpi_marl.testing.vehicle_dynamics import check_vehicle_dynamics

__all__ = [
    "CHECKS",
    "LIMIT_RTOL",
    "PAPER_EXAMPLE",
    "REQUIRED_ATTRIBUTES",
    "REQUIRED_METHODS",
    "BangBangVehicle",
    "FullForcePedestrian",
    "check_batched_form",
    "check_gap_estimator",
    "check_layer",
    "check_pedestrian_dynamics",
    "check_pedestrian_model",
    "check_predictor",
    "check_scenario",
    "check_vehicle_controller",
    "check_vehicle_dynamics",
]

_BY_NAME: dict[str, Callable[..., None]] = {
    check.__name__: check
    for check in (
        check_gap_estimator,
        check_pedestrian_model,
        check_pedestrian_dynamics,
        check_predictor,
        check_scenario,
        check_vehicle_controller,
        check_vehicle_dynamics,
    )
}

#: The check of each layer kind, in the table's order: ``{kind: check}``, the function
#: each kind's :attr:`~vpi_marl.kinds.LayerKind.check` names.
CHECKS: dict[str, Callable[..., None]] = {kind.name: _BY_NAME[kind.check] for kind in KINDS}


def check_layer(
    kind: str,
    layer: LayerLike,
    params: Params | str = "paper",
    *,
    episodes: int = 3,
    seed: int = 0,
    settings: SettingsLike = None,
) -> None:
    """Run the check of ``kind`` (a key of :data:`CHECKS`) on ``layer``.

    Arguments as :func:`check_predictor`.

    Raises:
        AssertionError: naming the layer and what failed.
        ValueError: for an unknown kind or name, a bad spec, or an invalid ``episodes``.
        TypeError: for something that is not a layer, or bad ``settings``.
    """
    if kind not in KIND:
        raise ValueError(f"kind = {kind!r}: expected one of {list(KIND_NAMES)}")
    CHECKS[kind](layer, params, episodes=episodes, seed=seed, settings=settings)
