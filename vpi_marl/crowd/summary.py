"""Crowd metrics aggregated over episodes and road users (``vpi-marl crowd``, the report).

The inputs are :meth:`vpi_marl.crowd.engine.CrowdSimulation.metrics`' per-agent entries
(or the experiment store's ``agents`` rows, which hold the same keys): every pedestrian
and every vehicle counts once, whichever episode it was in.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

#: A road user's metrics: a pedestrian's or a vehicle's entry of an episode's metrics.
Agent = Mapping[str, Any]


def summarise(episodes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The episodes' count and collisions, then :func:`summarise_agents` over them."""
    return {
        "episodes": len(episodes),
        "episodes with a collision": sum(bool(e["collided"]) for e in episodes),
        **summarise_agents(
            [p for e in episodes for p in e["pedestrians"]],
            [v for e in episodes for v in e["vehicles"]],
        ),
    }


def summarise_agents(pedestrians: Sequence[Agent], vehicles: Sequence[Agent]) -> dict[str, Any]:
    """Each metric over every pedestrian and vehicle given (None where none has it).

    The share across (a finish time), the mean waiting time and the share that waited on
    a lane line, the median accepted gap per lane from the kerb, the median PET over
    every pedestrian-vehicle pair and the share under 1 s, the median minimum distance,
    the vehicles' mean speed and efficiency (means) and their largest |a|.
    """
    lanes = max((len(p["accepted_gaps"]) for p in pedestrians), default=0)
    pets = [t for p in pedestrians for t in p["post_encroachment_times"] if t is not None]
    summary: dict[str, Any] = {
        "pedestrians": len(pedestrians),
        "pedestrians across [%]": _percent([p["finish_time"] is not None for p in pedestrians]),
        "waiting time, mean [s]": _mean(_values(pedestrians, "waiting_time")),
        "waited on a lane line [%]": _percent(
            [p["lane_line_waiting_time"] > 0 for p in pedestrians]
        ),
    }
    for lane in range(lanes):
        gaps = [
            p["accepted_gaps"][lane]
            for p in pedestrians
            if lane < len(p["accepted_gaps"]) and p["accepted_gaps"][lane] is not None
        ]
        summary[f"accepted gap, lane {lane + 1} from the kerb, median [s]"] = _median(gaps)
    summary["PET, median [s]"] = _median(pets)
    summary["PET under 1 s [%]"] = _percent([t < 1.0 for t in pets])
    summary["pedestrian min distance, median [m]"] = _median(_values(pedestrians, "min_distance"))
    summary["vehicles"] = len(vehicles)
    summary["vehicle mean speed, mean [m/s]"] = _mean(_values(vehicles, "mean_speed"))
    summary["vehicle efficiency, mean"] = _mean(_values(vehicles, "efficiency"))
    summary["vehicle max |a|, max [m/s^2]"] = max(_values(vehicles, "max_abs_accel"), default=None)
    return summary


def _values(agents: Iterable[Agent], key: str) -> list[float]:
    return [agent[key] for agent in agents if agent.get(key) is not None]


def _median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def _mean(values: list[float]) -> float | None:
    return statistics.fmean(values) if values else None


def _percent(flags: list[bool]) -> float | None:
    return 100.0 * sum(flags) / len(flags) if flags else None
