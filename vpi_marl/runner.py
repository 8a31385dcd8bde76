"""Plain simulation, no RL: :func:`run_episode`."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vpi_marl.params import Params, make_params
from vpi_marl.scenario import checked_seed
from vpi_marl.simulation import Simulation, build_layers
from vpi_marl.specs import own_arguments, split_layer_kwargs


@dataclass
class EpisodeResult:
    """The outcome of one episode."""

    #: Flat dict: collided, min_distance [m] (pedestrian centre to the vehicle contour),
    #: mean_speed [m/s] (distance driven / time), efficiency (mean of min(v, v_0,veh) /
    #: v_0,veh over the moved steps; None for v_0,veh = 0), time_over_speed [s] (time more
    #: than 0.1 m/s above v_0,veh), max_abs_accel [m/s^2] (max |u| applied),
    #: crossing_start_time [s] (None if it never crossed), min_vehicle_speed [m/s],
    #: final_ped_state (the phase's label), steps, duration [s]; waiting_time [s] (steps
    #: spent in the wait phase times dt), accepted_gap [s] (the gap estimate in the step
    #: the phase became cross, inf for a stopped vehicle; None if it never crossed),
    #: crossing_duration [s] (crossing start to the first finish; None if it did not
    #: finish); the
    #: conflict area (the vehicle's lane at the crossing line) times [s], None if never:
    #: ped_conflict_entry_time / ped_conflict_exit_time (body first in the lane,
    #: y + R_p > 0 / first past its far side, y - R_p > W_lane),
    #: vehicle_conflict_entry_time / vehicle_conflict_exit_time (front bumper first at
    #: x >= -R_p / rear bumper first past x = +R_p); post_encroachment_time [s] (first
    #: road user's exit to the second one's entry; None if the second never entered or
    #: on a collision); yielded ("collision", "vehicle": the pedestrian went first,
    #: "pedestrian": the vehicle went first, or "none"); what the layers report
    #: (mpc_infeasible_steps for the MPC); the initial conditions and the layers'
    #: ``<kind>_layer`` labels. See docs/models.md, "Metrics".
    metrics: dict[str, Any]
    #: Per-step rows in the golden files' format, when recorded, else None.
    trajectory: list[dict[str, Any]] | None = field(default=None, repr=False)

    def write_trajectory(self, path: str | Path) -> None:
        """Write the trajectory as JSON (the golden files' ``steps`` format)."""
        if self.trajectory is None:
            raise ValueError("this episode was run with record=False: no trajectory to write")
        Path(path).write_text(json.dumps(self.trajectory, indent=1) + "\n")


def run_episode(
    preset: str | Params = "paper",
    *,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    record: bool = False,
    on_step: Callable[[Simulation], None] | None = None,
    **kwargs: Any,
) -> EpisodeResult:
    """Simulate one episode to the time limit (or a collision), with built-in layers.

    Args:
        preset: "paper", "reference", a preset file (``.toml``) or a
            :class:`~vpi_marl.params.Params`.
        seed: seeds the one generator that draws the scenario.
        options: fix draws of the scenario layer (the paper's crossing: any of
            d_front [m], vehicle_speed [m/s], gap_threshold [s], ped_desired_speed [m/s]).
        record: keep the per-step trajectory.
        on_step: called with the simulation after the reset and after every step (the
            step that detects a collision included), e.g. to draw frames
            (:class:`vpi_marl.rendering.Renderer`); it must not change the simulation.
        **kwargs: the layers by kind (:data:`vpi_marl.kinds.KINDS`: ``pedestrian``,
            ``vehicle``, ``predictor``, ``gap_estimator``, ``pedestrian_dynamics``,
            ``vehicle_dynamics``), each a registered name or ``{"type": name,
            **settings}`` (defaults: the social force pedestrian, OAC and the paper's
            perception and motion); and parameter overrides by name (``d_safe=2.5``).

    Raises:
        ValueError: for unknown names, bad settings or invalid values; also for a layer
            that takes RL actions, which needs an env (use :mod:`vpi_marl.crossing_v0`).
    """
    specs, params = split_layer_kwargs(kwargs, own_arguments(run_episode))
    resolved = make_params(preset, **params)
    layers = build_layers(resolved, **specs)
    layers.refuse_learned(
        "",
        "run_episode needs layers that do not (use vpi_marl.crossing_v0.parallel_env for "
        "learned layers)",
    )
    sim = Simulation(resolved, layers, record=record)
    rng = np.random.default_rng(checked_seed(seed))
    sim.reset(layers.scenario.sample(rng, options or {}), rng)
    if on_step is not None:
        on_step(sim)
    sim.run(on_step)
    return EpisodeResult(sim.metrics(), sim.trajectory if record else None)
