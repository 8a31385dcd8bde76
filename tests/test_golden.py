"""The reference preset reproduces episodes recorded from the published reference code."""

import json
from pathlib import Path

import pytest

from vpi_marl import run_episode

GOLDEN = json.loads((Path(__file__).parent / "data" / "reference_vkc_oac.json").read_text())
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


def test_golden_file_covers_both_controllers_and_a_collision():
    assert {e["method"] for e in GOLDEN} == {"vkc", "oac"}
    assert any(e["collided"] for e in GOLDEN)


@pytest.mark.parametrize("episode", GOLDEN, ids=_id)
def test_reference_preset_reproduces_every_step(episode):
    result = run_episode(
        "reference", vehicle=episode["method"], options=_options(episode), record=True
    )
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


def test_trajectory_file_has_the_golden_fields(tmp_path):
    episode = GOLDEN[0]
    result = run_episode("reference", vehicle="vkc", options=_options(episode), record=True)
    path = tmp_path / "out.json"
    result.write_trajectory(path)
    rows = json.loads(path.read_text())
    assert set(rows[0]) == set(episode["steps"][0])
    assert rows == result.trajectory
