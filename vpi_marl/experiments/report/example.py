"""The verdict table's rows on the paper's example episode (Sec. VI-A, Figs. 3-4).

The example is one deterministic episode: MPC from d_front,0 = 16.5 m at 10 m/s, the
pedestrian's tau_gap = 4.27 s and v0 = 1.59 m/s
(:data:`vpi_marl.scenario.QUALITATIVE_SCENARIO`), the episode the qualitative figures
draw (:func:`vpi_marl.experiments.figures.simulate_qualitative`, seed 0). The report
simulates it with the run's preset and parameter overrides (its stored configuration)
and the layers of the condition that plays MPC. Two claims are checked on it, without an
interval (there is one episode):

* the pedestrian switches from waiting to crossing within :data:`START_TOLERANCE` of
  :data:`PAPER_CROSSING_START` (the paper's "around t = 2.2 s, t_gap > tau_gap, which
  made the pedestrian switch"): the time of the switch is the start of the first step
  the pedestrian spends crossing, when the gap it judges by exceeds tau_gap (one step
  before the metric ``crossing_start_time``, the end of that step);
* while the pedestrian's body overlaps the vehicle's lane (-R_p < y < W_lane + R_p) the
  vehicle's speed stays at or below :data:`STOPPED_SPEED` (the paper's "fully
  stopped"; the authors' code stays at about 0.15 m/s).
"""

from __future__ import annotations

import functools
import json
from collections.abc import Mapping, Sequence
from typing import Any

from vpi_marl.experiments.crowds import runs_crowds
from vpi_marl.experiments.report.verdicts import Check, combine, undecided, value_estimate
from vpi_marl.failures import layer_failure
from vpi_marl.params import Params, make_params
from vpi_marl.runner import run_episode
from vpi_marl.scenario import QUALITATIVE_SCENARIO

#: The paper's crossing start in the example [s] (Sec. VI-A).
PAPER_CROSSING_START = 2.2
#: Largest distance from it that counts as "around" [s].
START_TOLERANCE = 0.2
#: Largest vehicle speed that counts as "fully stopped" [m/s].
STOPPED_SPEED = 0.2

CROSSING_START = "example_crossing_start"
VEHICLE_STOPPED = "example_vehicle_stopped"
#: The example's claims, in the paper's order.
EXAMPLE_CLAIMS: tuple[str, ...] = (CROSSING_START, VEHICLE_STOPPED)


def judge_example(trajectory: Sequence[Mapping[str, Any]], params: Params) -> list[Check]:
    """The example's two rows from its episode's trajectory (``run_episode(record=True)``)."""
    crossing_steps = [row["t"] for row in trajectory if row["ped_state"] == "cross"]
    if not crossing_steps:
        why = "the pedestrian never crossed"
        crossing = value_estimate("switch to crossing", None, False, why, "s")
    else:
        start = float(crossing_steps[0]) - params.dt  # the row's t is the step's end
        off = abs(start - PAPER_CROSSING_START)
        ok = off <= START_TOLERANCE + 1e-9  # the switch is a multiple of dt
        why = f"{off:.2f} s from {PAPER_CROSSING_START:g} s (at most {START_TOLERANCE:g})"
        crossing = value_estimate("switch to crossing", start, ok, why, "s")
    low, high = -params.ped_radius, params.lane_width + params.ped_radius
    in_lane = [row["veh"][1] for row in trajectory if low < row["ped"][1] < high]
    if in_lane:
        fastest = float(max(in_lane))
        ok = fastest <= STOPPED_SPEED
        why = (
            f"{'at most' if ok else 'above'} {STOPPED_SPEED:g} m/s over the {len(in_lane)} "
            "steps the pedestrian is in the lane"
        )
        stopped = value_estimate("max vehicle speed", fastest, ok, why, "m/s")
    else:
        why = "the pedestrian never entered the vehicle's lane"
        stopped = value_estimate("max vehicle speed", None, False, why, "m/s")
    return [
        combine(CROSSING_START, "example", [crossing]),
        combine(VEHICLE_STOPPED, "example", [stopped]),
    ]


@functools.lru_cache(maxsize=8)
def _simulated(preset: str, overrides: str, layers: str) -> list[Check]:
    params = make_params(preset, **json.loads(overrides))
    result = run_episode(
        params, seed=0, options=dict(QUALITATIVE_SCENARIO), record=True, **json.loads(layers)
    )
    assert result.trajectory is not None
    return judge_example(result.trajectory, params)


def check_example(
    preset: str | None,
    overrides: Mapping[str, Any] | None,
    layers: Mapping[str, Any] | None,
) -> list[Check]:
    """The example's rows, simulated with ``preset``, ``overrides`` and MPC's ``layers``.

    Cannot tell (with the reason) when the configuration names no preset, no condition
    plays MPC (``layers`` is None), that condition runs crowds, or the episode fails;
    the result is cached per configuration, so the report and its comparison simulate
    it once.
    """
    if layers is None:
        return [undecided(name, "example", "no condition plays MPC") for name in EXAMPLE_CLAIMS]
    if not isinstance(preset, str):
        reason = "the store's configuration names no preset to simulate the example with"
        return [undecided(name, "example", reason) for name in EXAMPLE_CLAIMS]
    try:
        if runs_crowds(layers, make_params(preset, **dict(overrides or {}))):
            reason = (
                f"the condition that plays MPC runs crowds (scenario "
                f"{layers.get('scenario')!r}); the paper's example is one pedestrian and one "
                "vehicle"
            )
            return [undecided(name, "example", reason) for name in EXAMPLE_CLAIMS]
        checks = _simulated(
            preset,
            json.dumps(dict(overrides or {}), sort_keys=True),
            json.dumps(dict(layers), sort_keys=True),
        )
    except Exception as error:
        # a layer that raises, or a configuration that cannot be simulated any more (a
        # preset file gone), must not cost the report; any other error is a bug
        failure = layer_failure(error)
        if failure is None and not isinstance(error, ValueError | TypeError | OSError):
            raise
        reason = f"the example episode failed: {failure or f'{type(error).__name__}: {error}'}"
        return [undecided(name, "example", reason) for name in EXAMPLE_CLAIMS]
    return list(checks)
