"""Episode metrics (paper Sec. VI-B: safety, efficiency, smoothness) and the encounter.

:class:`EpisodeStats` is updated by the simulation's step loop; :func:`episode_metrics`
turns it into the flat dict of :attr:`vpi_marl.EpisodeResult.metrics`, with whatever
the layers report about the episode (:class:`~vpi_marl.protocols.EpisodeReporter`).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from vpi_marl.kinds import KIND_NAMES
from vpi_marl.ops import minimum
from vpi_marl.phases import Phase
from vpi_marl.protocols import EpisodeReporter

if TYPE_CHECKING:
    from vpi_marl.scenario import Scenario
    from vpi_marl.simulation import Simulation

#: The vehicle yielded only if it slowed below this fraction of its initial speed (or
#: below YIELD_STOPPED) before the pedestrian was through.
YIELD_SLOWDOWN = 0.9
YIELD_STOPPED = 0.1  # [m/s]
#: ``time_over_speed`` counts the time the vehicle is more than this above its desired
#: speed [m/s] (a controller's overshoot, not the rounding of a speed held at it).
OVER_SPEED_MARGIN = 0.1

#: The metrics the core computes, in the order of :func:`episode_metrics`; a layer's
#: reported metrics and the ``<kind>_layer`` names follow them.
CORE_METRICS: tuple[str, ...] = (
    "collided",
    "min_distance",
    "mean_speed",
    "efficiency",
    "time_over_speed",
    "max_abs_accel",
    "crossing_start_time",
    "min_vehicle_speed",
    "final_ped_state",
    "steps",
    "duration",
    "waiting_time",
    "accepted_gap",
    "crossing_duration",
    "ped_conflict_entry_time",
    "ped_conflict_exit_time",
    "vehicle_conflict_entry_time",
    "vehicle_conflict_exit_time",
    "post_encroachment_time",
    "first_through",
    "yielded",
    "d_front",
    "vehicle_speed",
    "gap_threshold",
    "ped_desired_speed",
)


#: The names a layer may not report: the core metrics and the layers' labels.
RESERVED_METRICS: frozenset[str] = frozenset(CORE_METRICS) | {
    f"{kind}_layer" for kind in KIND_NAMES
}


@dataclass
class EpisodeStats:
    """Running metrics of one episode.

    Event times are the end of the step in which the event was first seen (the state
    after the step; 0.0 if it already held at reset), None until then. The conflict area
    is the vehicle's lane at the crossing line (see :func:`episode_metrics`).
    """

    min_distance: float = math.inf
    max_abs_accel: float = 0.0
    min_vehicle_speed: float = math.inf
    crossing_start_time: float | None = None
    collided: bool = False
    steps: int = 0
    moves: int = 0
    #: Moved steps spent in the wait phase (the phase during the step).
    wait_steps: int = 0
    #: The gap used in the step in which the phase first became cross [s].
    accepted_gap: float | None = None
    #: The phase first became finish [s].
    finish_time: float | None = None
    #: The pedestrian's body first overlapped the lane / had first left its far side [s].
    ped_entry_time: float | None = None
    ped_exit_time: float | None = None
    #: The vehicle's front first reached / its rear had first passed the crossing line
    #: widened by R_p on each side [s].
    vehicle_entry_time: float | None = None
    vehicle_exit_time: float | None = None
    #: Minimum vehicle speed until the pedestrian has left the conflict area [m/s].
    min_speed_before_ped_exit: float = math.inf
    #: The vehicle's speed after each moved step, capped at the desired one, summed
    #: [m/s]; the moved steps that ended more than OVER_SPEED_MARGIN above it.
    capped_speed_sum: float = 0.0
    over_speed_steps: int = 0


def capped_speed(v: Any, desired: Any) -> Any:
    """min(v, v_0,veh): the speed the efficiency counts (none above the desired one)."""
    return minimum(v, desired)


def over_speed(v: Any, desired: Any) -> Any:
    """Whether the speed is more than :data:`OVER_SPEED_MARGIN` above v_0,veh."""
    return v - desired > OVER_SPEED_MARGIN


def efficiency(capped_speed_sum: float, desired: float, moves: int) -> float | None:
    """The mean of min(v, v_0,veh) / v_0,veh over ``moves`` steps (Sec. VI-B).

    ``capped_speed_sum`` sums :func:`capped_speed` over them; None without a desired
    speed or a step.
    """
    return capped_speed_sum / (desired * moves) if desired > 0 and moves else None


def crossing_duration(start: float | None, finish: float | None) -> float | None:
    """From the crossing start to the finish [s]; None if either is missing."""
    return finish - start if start is not None and finish is not None else None


def encounter(stats: EpisodeStats) -> tuple[str | None, float | None]:
    """``(first_through, post_encroachment_time)`` from the conflict-area event times.

    The order is established once one road user has left the area before (or in the
    same step as) the other entered it, or while the other has not entered yet.
    """
    ped_in, ped_out = stats.ped_entry_time, stats.ped_exit_time
    veh_in, veh_out = stats.vehicle_entry_time, stats.vehicle_exit_time
    if stats.collided:
        return None, None
    if ped_out is not None and (veh_in is None or ped_out <= veh_in):
        return "pedestrian", None if veh_in is None else veh_in - ped_out
    if veh_out is not None and (ped_in is None or veh_out <= ped_in):
        return "vehicle", None if ped_in is None else ped_in - veh_out
    return None, None


def layer_metrics(
    reporters: Iterable[tuple[str, EpisodeReporter]], reserved: Collection[str] = ()
) -> dict[str, Any]:
    """What the layers report about the episode: ``(label, layer)`` -> merged entries.

    Raises:
        ValueError: if a layer reports a name of :data:`RESERVED_METRICS` or of
            ``reserved`` (the env's info keys, say), or one another layer reports too,
            naming both.
    """
    out: dict[str, Any] = {}
    owner: dict[str, str] = {}
    for label, layer in reporters:
        for name, value in layer.episode_metrics().items():
            if name in RESERVED_METRICS or name in reserved or name in owner:
                other = owner.get(name, "the core")
                raise ValueError(
                    f"{label} reports the metric {name!r}, which {other} reports too: "
                    "rename it in episode_metrics()"
                )
            owner[name] = label
            out[name] = value
    return out


def episode_metrics(sim: Simulation) -> dict[str, Any]:
    """The episode's metrics as a flat dict (see :func:`vpi_marl.run_episode`).

    The conflict area is the vehicle's lane (0 <= y <= W_lane) at the crossing line:
    the pedestrian occupies it from its body's first overlap with the lane (y + R_p > 0)
    until its body has left the far side (y - R_p > W_lane); the vehicle from its front
    bumper first reaching x = -R_p until its rear bumper has passed x = +R_p.
    ``first_through`` says who left it before the other entered,
    ``post_encroachment_time`` is the time from the first one's exit to the second one's
    entry (not :func:`vpi_marl.crossings.post_encroachment_times`, measured from tracks
    with the vehicle's width as the conflict area, not the lane: a longer PET), and
    ``yielded`` who gave way: the pedestrian if the vehicle went first while it waited at
    the kerb, the vehicle if the pedestrian went first while the vehicle had slowed below
    YIELD_SLOWDOWN of its initial speed (or was stopped), "none" otherwise
    (docs/models.md, "Metrics").
    """
    assert sim.scenario is not None, "reset() first"
    w = sim.world
    return metrics_of(
        sim.stats,
        sim.scenario,
        sim.params.dt,
        (sim.initial_s, w.veh_s, w.veh_v, w.veh_desired_speed),
        Phase(sim.layers.pedestrian.phase),
        sim.layer_metrics(),
        sim.layers.names,
    )


def metrics_of(
    stats: EpisodeStats,
    scenario: Scenario,
    dt: float,
    vehicle: tuple[float, float, float, float],
    final_phase: Phase,
    reported: dict[str, Any],
    names: dict[str, str],
) -> dict[str, Any]:
    """:func:`episode_metrics` from its parts, for either engine.

    ``vehicle`` is ``(initial s, final s, final v, desired v)``; ``reported`` what the
    layers report (:func:`layer_metrics`), ``names`` the layers' labels by kind.
    """
    initial_s, final_s, final_v, desired = vehicle
    duration = stats.moves * dt
    mean_speed = (final_s - initial_s) / duration if duration > 0 else final_v
    first, pet = encounter(stats)
    if stats.collided:
        yielded = "collision"
    elif first == "vehicle" and stats.wait_steps > 1:  # waited beyond its decision step
        yielded = "pedestrian"
    elif first == "pedestrian" and (
        stats.min_speed_before_ped_exit
        < max(YIELD_SLOWDOWN * scenario.vehicle_speed, YIELD_STOPPED)
    ):
        yielded = "vehicle"
    else:
        yielded = "none"
    return {
        "collided": stats.collided,
        "min_distance": stats.min_distance,
        "mean_speed": mean_speed,
        "efficiency": efficiency(stats.capped_speed_sum, desired, stats.moves),
        "time_over_speed": stats.over_speed_steps * dt,
        "max_abs_accel": stats.max_abs_accel,
        "crossing_start_time": stats.crossing_start_time,
        "min_vehicle_speed": stats.min_vehicle_speed,
        "final_ped_state": final_phase.label,
        "steps": stats.steps,
        "duration": duration,
        "waiting_time": stats.wait_steps * dt,
        "accepted_gap": stats.accepted_gap,
        "crossing_duration": crossing_duration(stats.crossing_start_time, stats.finish_time),
        "ped_conflict_entry_time": stats.ped_entry_time,
        "ped_conflict_exit_time": stats.ped_exit_time,
        "vehicle_conflict_entry_time": stats.vehicle_entry_time,
        "vehicle_conflict_exit_time": stats.vehicle_exit_time,
        "post_encroachment_time": pet,
        "first_through": first,
        "yielded": yielded,
        "d_front": scenario.d_front,
        "vehicle_speed": scenario.vehicle_speed,
        "gap_threshold": scenario.gap_threshold,
        "ped_desired_speed": scenario.ped_desired_speed,
        **reported,
        **{f"{kind}_layer": name for kind, name in names.items()},
    }
