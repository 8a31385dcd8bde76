"""Which layer an exception came from: the name, kind and distribution of a failing plugin.

A layer that raises (while it is built, or during an episode) must be reported with
what a user can act on: the layer's kind, its label and the distribution that provides
it. :func:`layer_failure` reads that from the exception's traceback, so that neither
the step loop nor any layer pays for it: the command line prints it, the experiment
stores it with the failed episode.
"""

from __future__ import annotations

import traceback

from vpi_marl import registry
from vpi_marl.outputs import Checked
from vpi_marl.simulation import Simulation
from vpi_marl.specs import LayerSpec
from vpi_marl.track import ObservedTrack


def describe_layer(kind: str, label: str, type_name: str) -> str:
    """A layer for messages: ``vehicle 'mpc' (distribution 'vpi-marl')``.

    ``label`` is what the layer is called, ``type_name`` its registered name.
    """
    distribution = registry.resolve(kind, type_name).distribution
    return f"{kind} {label!r} (distribution {distribution!r})"


def layer_failure(error: BaseException) -> str | None:
    """What ``error`` says about the layer it was raised in, for an error message; or None.

    Read from its traceback: raised while a layer was built (:meth:`LayerSpec.build`),
    or in a method of a layer a :class:`~vpi_marl.simulation.Simulation` was running
    (the innermost one: a predictor asked by the controller is the one that raised, and
    so is a layer whose output the core refuses, :mod:`vpi_marl.outputs`). The text
    names the layer's kind, label and distribution, the error, and where it was raised:
    ``"vehicle 'x' (distribution 'x-dist') raised RuntimeError: boom (at x.py:12, in
    command)"``; a ValueError while a layer is built (its settings refused) without the
    place. None when no layer is in the traceback (the core raised).
    """
    layers = None
    found = None
    located = True
    for frame, _ in traceback.walk_tb(error.__traceback__):
        owner = frame.f_locals.get("self")
        if isinstance(owner, ObservedTrack) and frame.f_code is ObservedTrack.predicted.__code__:
            owner = owner.predictor
        elif isinstance(owner, Checked):  # the output refused is the layer's
            owner = owner.layer
        if isinstance(owner, LayerSpec) and frame.f_code is LayerSpec.build.__code__:
            found = f"{describe_layer(owner.kind, owner.label, owner.type)} could not be built:"
            located = not isinstance(error, ValueError)
        elif isinstance(owner, Simulation):
            layers = owner.layers
        elif layers is not None and owner is not None:
            kind = next((k for k, built in layers.built.items() if built is owner), None)
            if kind is not None:
                name, type_name = layers.names[kind], layers.specs[kind].type
                found = f"{describe_layer(kind, name, type_name)} raised"
                located = True
    if found is None:
        return None
    if not located:
        return f"{found} {type(error).__name__}: {error}"
    where = traceback.extract_tb(error.__traceback__)[-1]
    return (
        f"{found} {type(error).__name__}: {error} "
        f"(at {where.filename}:{where.lineno}, in {where.name})"
    )
