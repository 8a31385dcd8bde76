"""vpi-marl predictors: open-loop ADE/FDE and the closed-loop effect on the MPC."""

import numpy as np
import pytest

from vpi_marl import registry
from vpi_marl.cli import main
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.params import make_params
from vpi_marl.predictor_eval import displacement_errors, evaluate_predictors, scenarios


def test_scenarios_cycle_through_the_paper_grid_with_seeded_draws():
    params = make_params("paper")
    cases = scenarios(params, 31, seed=3)
    cells = {(c.d_front, c.vehicle_speed) for c in cases[:30]}
    assert len(cells) == 30
    assert (cases[30].d_front, cases[30].vehicle_speed) == (
        cases[0].d_front,
        cases[0].vehicle_speed,
    )
    assert cases == scenarios(params, 31, seed=3)
    assert len({c.d_front for c in cases[:6]}) >= 3  # a short run still spreads out
    assert cases[0].gap_threshold != scenarios(params, 1, seed=4)[0].gap_threshold
    with pytest.raises(ValueError, match="episodes = 0"):
        scenarios(params, 0, seed=0)


def test_displacement_errors_are_zero_on_a_constant_velocity_track():
    params = make_params("paper")
    t = np.arange(40) * params.dt
    track = np.column_stack([0.1 * t, -2.0 + 1.3 * t, np.full(40, 0.1), np.full(40, 1.3)])
    errors = displacement_errors(params, "constant_velocity", ConstantVelocityPredictor(), track)
    assert errors.shape == (40 - params.mpc_horizon, params.mpc_horizon)
    assert np.abs(errors).max() < 1e-12


def test_displacement_errors_by_hand_for_a_stop():
    """The pedestrian stops dead after the first sample: CV keeps walking at 1 m/s."""
    params = make_params("paper", mpc_horizon=2)
    track = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.1, 0.0, 0.0], [0.0, 0.1, 0.0, 0.0]])
    errors = displacement_errors(params, "constant_velocity", ConstantVelocityPredictor(), track)
    # from k = 0: predicted y = 0.1, 0.2 against 0.1, 0.1
    assert errors == pytest.approx(np.array([[0.0, 0.1]]))


def test_evaluation_is_deterministic_and_covers_every_predictor():
    first = evaluate_predictors("paper", episodes=4, seed=1)
    again = evaluate_predictors("paper", episodes=4, seed=1)
    assert first == again
    assert [s.predictor for s in first] == registry.names("predictor")
    for score in first:
        assert np.isfinite(score.ade) and np.isfinite(score.fde)
        assert score.ade > 0.0 and score.fde > 0.0  # social force tracks are not straight
        assert 0.0 <= score.collision_rate <= 1.0
        assert score.predictions == 4 * (101 - 15)
        assert 0.0 < score.mean_speed <= 10.0


def test_a_broken_predictor_is_named():
    class Broken:
        def reset(self):
            pass

        def predict(self, history, horizon, dt):
            return np.zeros((horizon, 3))

    params = make_params("paper")
    with pytest.raises(
        ValueError, match=r"predictor 'broken' returned a float64 array of shape \(30, 3\)"
    ):
        displacement_errors(params, "broken", Broken(), np.zeros((30, 4)))


def test_cli_prints_one_row_per_predictor(capsys):
    assert main(["predictors", "--episodes", "2", "--seed", "0"]) == 0
    out = capsys.readouterr().out
    assert "ADE [m]" in out and "collision rate" in out
    for name in registry.names("predictor"):
        assert name in out
