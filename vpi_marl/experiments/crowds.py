"""The experiment on crowd scenarios: which layers run there, the engine, and the rows.

A condition whose scenario is a crowd scenario (``crowd_crossing``, docs/crowds.md)
runs on the crowd engine (:class:`~vpi_marl.crowd.engine.CrowdSimulation`): its
``vehicle`` layer drives every vehicle (any controller with a batched form; or a list,
one per vehicle: mixed traffic), its ``predictor`` is every vehicle's prediction of each
pedestrian (one with a crowd form: ``constant_velocity``, ``kalman``), its
:data:`CAR_FOLLOWING` layer (IDM unless it says otherwise, ``"none"`` for none) caps a
vehicle behind a leader, and its ``pedestrian`` layer is every pedestrian's model (the
crowd's social force model, ``social_force``, or a layer with a crowd form such as a
policy trained in crowds, ``crowd_policy``). The other kinds are the crowd engine's own
models, so a condition must leave them at their defaults (:data:`CROWD_MODELS`);
:func:`check_crowd_condition` says which one it did not. Each episode is one row of
the ``episodes`` table, its columns aggregated over the road users (:func:`crowd_row`,
documented in docs/experiments.md), and one row per road user in the ``agents`` table
(:data:`vpi_marl.experiments.store.AGENT_COLUMNS`).
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping
from typing import Any

from vpi_marl.crowd.engine import (
    CrowdSimulation,
    batched_vehicle_layer,
    car_following_spec,
    crowd_pedestrian_layer,
)
from vpi_marl.crowd.scenario import is_crowd
from vpi_marl.crowd.vehicles import crowd_filters
from vpi_marl.kinds import DEFAULT_LAYERS
from vpi_marl.metrics import crossing_duration
from vpi_marl.params import Params
from vpi_marl.protocols import CrowdScenarioSampler
from vpi_marl.specs import LayerSpec

#: The kinds whose model the crowd engine has built in: each must be this default.
CROWD_MODELS: dict[str, str] = {
    "gap_estimator": "time_gap",
    "pedestrian_dynamics": "point_mass",
    "vehicle_dynamics": "longitudinal",
}
#: A crowd condition's key beside the kinds: the vehicle layer that caps a vehicle behind
#: a leader in its lane (a car-following law), or ``"none"``.
CAR_FOLLOWING = "car_following"
#: The car-following layer of a crowd condition that gives none.
DEFAULT_CAR_FOLLOWING = "idm"


def check_crowd_condition(
    name: str, specs: Mapping[str, Any], params: Params, scenario: CrowdScenarioSampler
) -> None:
    """Raise ValueError unless the crowd engine can run condition ``name``'s ``specs``.

    ``specs`` are :meth:`~vpi_marl.experiments.config.Condition.specs`' (a ``vehicle``
    list has one spec per vehicle of ``scenario``, the condition's scenario layer).
    """
    for kind, model in CROWD_MODELS.items():
        spec = specs[kind]
        if spec.type != model:
            raise ValueError(
                f"condition {name!r}: {kind} = {spec.label!r} cannot run with scenario "
                f"{specs['scenario'].label!r}: the crowd engine's {kind} is its own "
                f"{model!r} (allowed: {model!r})"
            )
    try:
        crowd_filters(specs["predictor"], params, (1, 1, 1))
        crowd_pedestrian_layer(specs["pedestrian"], params, 1)
    except ValueError as error:
        raise ValueError(f"condition {name!r}: {error}") from None
    vehicle = specs["vehicle"]
    if isinstance(vehicle, tuple):
        if len(vehicle) != scenario.n_veh:
            raise ValueError(
                f"condition {name!r}: vehicle = [{', '.join(s.label for s in vehicle)}]: "
                f"{len(vehicle)} specs for the {scenario.n_veh} vehicles of scenario "
                f"{specs['scenario'].label!r}; give one spec, or one per vehicle"
            )
        layers = [(f"vehicle[{j}]", spec) for j, spec in enumerate(vehicle)]
    else:
        layers = [("vehicle", vehicle)]
    following = specs.get(CAR_FOLLOWING)
    if following is not None:
        layers.append((CAR_FOLLOWING, following))
    for what, spec in layers:
        try:
            batched_vehicle_layer(spec, params, 1, what, following=what == CAR_FOLLOWING)
        except ValueError as error:
            raise ValueError(f"condition {name!r}: {error}") from None
        except Exception as error:  # any failure of a plugin's batched form: say whose
            raise ValueError(
                f"condition {name!r}: {what} = {spec.label!r}'s batched form could not be "
                f"built: {type(error).__name__}: {error}"
            ) from error


def runs_crowds(layers: Mapping[str, Any], params: Params) -> bool:
    """Whether a condition's ``layers`` (by kind; the default scenario if none) run crowds."""
    spec = LayerSpec.of("scenario", layers.get("scenario", DEFAULT_LAYERS["scenario"]))
    return is_crowd(spec.build(params))


def crowd_simulation(
    params: Params, sampler: Any, layers: Mapping[str, Any], num_envs: int
) -> CrowdSimulation:
    """The crowd engine of ``sampler`` (a crowd scenario) for a condition's ``layers``."""
    return CrowdSimulation.of_scenario(
        params,
        sampler,
        num_envs,
        vehicle=layers["vehicle"],
        car_following=car_following_spec(layers.get(CAR_FOLLOWING, DEFAULT_CAR_FOLLOWING)),
        predictor=layers["predictor"],
        pedestrian=layers["pedestrian"],
    )


def crowd_row(row: dict[str, Any], metrics: Mapping[str, Any]) -> dict[str, Any]:
    """``row`` (the key) completed from a crowd episode's metrics, with its ``agents``.

    The episode's columns: ``collided`` (any road user), ``min_distance`` and
    ``post_encroachment_time`` (the least over pedestrian-vehicle pairs),
    ``min_vehicle_speed`` (the least of any vehicle) and ``max_abs_accel`` (the largest);
    ``mean_speed``, ``efficiency`` and ``time_over_speed`` (means over the vehicles);
    ``waiting_time`` (mean over the pedestrians), ``accepted_gap`` (the median over the
    pedestrians of the gap accepted at their kerb: a creeping vehicle offers gaps of
    thousands of seconds) and ``crossing_duration`` (mean over those who finished). The
    columns of one-on-one encounters (``gap_threshold``, ``ped_desired_speed``,
    ``crossing_start_time``, ``yielded``, ``first_through``, ``final_ped_state``,
    ``mpc_infeasible_steps``) and ``extra`` stay NULL: each road user's draws and
    metrics are its ``agents`` row.
    """
    pedestrians, vehicles = metrics["pedestrians"], metrics["vehicles"]
    durations = [crossing_duration(p["crossing_start_time"], p["finish_time"]) for p in pedestrians]
    row.update(
        collided=int(metrics["collided"]),
        min_distance=metrics["min_distance"],
        mean_speed=_mean([v["mean_speed"] for v in vehicles]),
        efficiency=_mean([v["efficiency"] for v in vehicles]),
        time_over_speed=_mean([v["time_over_speed"] for v in vehicles]),
        max_abs_accel=max((v["max_abs_accel"] for v in vehicles), default=None),
        min_vehicle_speed=min(
            (v["min_speed"] for v in vehicles if v["min_speed"] is not None), default=None
        ),
        waiting_time=metrics["mean_waiting_time"],
        accepted_gap=_median([p["accepted_gaps"][0] for p in pedestrians if p["accepted_gaps"]]),
        crossing_duration=_mean(durations),
        post_encroachment_time=metrics["min_post_encroachment_time"],
        steps=metrics["steps"],
        duration=metrics["duration"],
    )
    row["agents"] = [
        {"agent": f"{role}_{i}", "role": role, **agent}
        for role, agents in (("pedestrian", pedestrians), ("vehicle", vehicles))
        for i, agent in enumerate(agents)
    ]
    return row


def _mean(values: list[float | None]) -> float | None:
    """The mean of the values that are not None (None if there are none)."""
    found = [value for value in values if value is not None]
    return statistics.fmean(found) if found else None


def _median(values: list[float | None]) -> float | None:
    """The median of the values that are not None (None if there are none)."""
    found = [value for value in values if value is not None]
    return statistics.median(found) if found else None
