"""The MPC's settings: cost weights other than the preset's (vpi_marl.layers.mpc)."""

from __future__ import annotations

import re

import pytest

from vpi_marl import make_params, run_episode
from vpi_marl.layers.mpc import ModelPredictiveControl, MPCSettings
from vpi_marl.testing import check_batched_form


def test_the_weights_given_as_settings_replace_the_presets():
    tuned = run_episode("paper", seed=3, vehicle={"type": "mpc", "w_u": 0.3}, record=True)
    by_params = run_episode("paper", seed=3, vehicle="mpc", w_u=0.3, record=True)
    paper = run_episode("paper", seed=3, vehicle="mpc", record=True)
    assert tuned.metrics["vehicle_layer"] == "mpc(w_u=0.3)"
    assert [s["u"] for s in tuned.trajectory] == [s["u"] for s in by_params.trajectory]
    assert [s["u"] for s in tuned.trajectory] != [s["u"] for s in paper.trajectory]
    unset = ModelPredictiveControl(make_params("paper", w_v=2.0), MPCSettings(w_u=0.5))
    assert (unset.params.w_v, unset.params.w_u) == (2.0, 0.5)  # w_v stays the preset's


def test_the_batched_form_takes_the_tuned_weights():
    check_batched_form("vehicle", {"type": "mpc", "w_v": 3.0}, num_envs=3, atol=0.0)


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"w_u": -0.1}, "w_u = -0.1: must be >= 0"),
        ({"w_x": 1.0}, "unknown setting(s) ['w_x']"),
        ({"w_u": 0.0, "w_v": 0.0}, "w_v = 0.0 and w_u = 0.0: the MPC's cost needs one of them > 0"),
    ],
)
def test_bad_weights_are_refused_naming_them(settings, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        run_episode("paper", seed=0, vehicle={"type": "mpc", **settings})


def test_zero_weights_from_the_settings_and_the_preset_together_are_refused():
    with pytest.raises(ValueError, match=re.escape("w_v = 0.0 and w_u = 0.0")):
        run_episode("paper", seed=0, vehicle={"type": "mpc", "w_u": 0.0}, w_v=0.0)
    with pytest.raises(ValueError, match=re.escape("w_v = 0.0 and w_u = 0.0")):
        make_params("paper", w_v=0.0, w_u=0.0)
    assert run_episode("paper", seed=0, vehicle={"type": "mpc", "w_u": 0.0}).metrics["steps"] > 0
