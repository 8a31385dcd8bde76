"""Both presets reproduce their recorded episodes to 1e-6, step by step.

* ``reference``: the episodes recorded from the published reference code
  (``data/reference_vkc_oac.json``; its MPC episodes, solved by SCS at a loose
  tolerance, are compared by outcome in ``layers/test_mpc.py``).
* ``paper`` as it was: the same scenarios (every VKC, OAC and MPC golden case) as
  vpi_marl 0.1.0 simulated them with the ``paper`` preset (``data/paper_0.1.0.json``,
  recorded with ``run_episode("paper", vehicle=method, options=..., record=True)`` at
  commit 08e447a), reproduced by ``paper`` with 0.1.0's settings (``PAPER_010``): the
  literal eq. 10 and the 3 s horizon stay available, unchanged.
* ``paper`` as it is: the same scenarios recorded with today's preset
  (``data/paper.json``, written by :func:`record_paper`), so that a change of what the
  preset does is a deliberate re-recording.
"""

import json
from pathlib import Path

import pytest

from tests.helpers import PAPER_010
from vpi_marl import run_episode

DATA = Path(__file__).parent / "data"
GOLDEN = json.loads((DATA / "reference_vkc_oac.json").read_text())
PAPER_0_1_0 = json.loads((DATA / "paper_0.1.0.json").read_text())
PAPER = json.loads((DATA / "paper.json").read_text())
TOLERANCE = 1e-6


def _options(episode):
    return {
        "d_front": -episode["x0"] - 3.5,
        "vehicle_speed": episode["v0"],
        "gap_threshold": episode["thr_gap"],
        "ped_desired_speed": episode["vd"],
    }


def _id(episode):
    return f"{episode['method']}-x0={episode['x0']}-v0={episode['v0']}-gap={episode['thr_gap']}"


def _episode(preset, episode, **overrides):
    return run_episode(
        preset, vehicle=episode["method"], options=_options(episode), record=True, **overrides
    )


def record_paper(path=DATA / "paper.json"):
    """Re-record ``data/paper.json``: 0.1.0's scenarios simulated with today's ``paper``."""
    recorded = []
    for episode in PAPER_0_1_0:
        result = _episode("paper", episode)
        keys = ("x0", "v0", "method", "thr_gap", "vd")
        recorded.append(
            {
                **{key: episode[key] for key in keys},
                "collided": result.metrics["collided"],
                "mpc_infeasible_steps": result.metrics.get("mpc_infeasible_steps", 0),
                "steps": result.trajectory,
            }
        )
    path.write_text(json.dumps(recorded, separators=(",", ":")))


def _assert_reproduces(preset, episode, **overrides):
    result = _episode(preset, episode, **overrides)
    expected, actual = episode["steps"], result.trajectory
    assert len(actual) == len(expected)
    for k, (want, got) in enumerate(zip(expected, actual, strict=True)):
        assert got["ped_state"] == want["ped_state"], f"step {k}"
        for key in ("t", "u", "gap"):
            assert got[key] == pytest.approx(want[key], abs=TOLERANCE), f"step {k} {key}"
        for key in ("ped", "veh"):
            assert got[key] == pytest.approx(want[key], abs=TOLERANCE), f"step {k} {key}"
    assert result.metrics["collided"] == episode["collided"]
    assert result.metrics["steps"] == len(expected)
    return result


def test_golden_file_covers_both_controllers_and_a_collision():
    assert {e["method"] for e in GOLDEN} == {"vkc", "oac"}
    assert any(e["collided"] for e in GOLDEN)
    for recorded in (PAPER_0_1_0, PAPER):
        assert {e["method"] for e in recorded} == {"vkc", "oac", "mpc"}
        assert [_options(e) for e in recorded[: len(GOLDEN)]] == [_options(e) for e in GOLDEN]


@pytest.mark.parametrize("episode", GOLDEN, ids=_id)
def test_reference_preset_reproduces_every_step(episode):
    _assert_reproduces("reference", episode)


@pytest.mark.parametrize("episode", PAPER, ids=_id)
def test_paper_preset_reproduces_its_recorded_episodes(episode):
    result = _assert_reproduces("paper", episode)
    assert result.metrics.get("mpc_infeasible_steps", 0) == episode["mpc_infeasible_steps"]


@pytest.mark.parametrize("episode", PAPER_0_1_0, ids=_id)
def test_paper_preset_with_the_010_settings_reproduces_010s_episodes(episode):
    result = _assert_reproduces("paper", episode, **PAPER_010)
    assert result.metrics.get("mpc_infeasible_steps", 0) == episode["mpc_infeasible_steps"]


def test_trajectory_file_has_the_golden_fields(tmp_path):
    episode = GOLDEN[0]
    result = run_episode("reference", vehicle="vkc", options=_options(episode), record=True)
    path = tmp_path / "out.json"
    result.write_trajectory(path)
    rows = json.loads(path.read_text())
    assert set(rows[0]) == set(episode["steps"][0])
    assert rows == result.trajectory
