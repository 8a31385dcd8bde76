"""Predictor comparison: open-loop ADE/FDE, the closed-loop effect, and failed predictors."""

import math
from dataclasses import dataclass

import numpy as np
import pytest

from tests.broken_plugins import registered
from vpi_marl import hookimpl, plugins
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.layers.learned import LearnedPredictor
from vpi_marl.params import make_params
from vpi_marl.predictor_eval import (
    comparable_predictors,
    displacement_errors,
    evaluate_predictors,
    scenarios,
)
from vpi_marl.settings import REQUIRED, Settings, setting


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


def test_evaluation_is_deterministic_and_covers_every_comparable_predictor():
    first = evaluate_predictors("paper", episodes=4, seed=1)
    again = evaluate_predictors("paper", episodes=4, seed=1)
    assert first == again
    assert [s.predictor for s in first] == comparable_predictors()[0]
    for score in first:
        assert score.status == "ok" and score.error is None
        assert score.distribution == plugins.BUILTIN_DISTRIBUTION
        assert np.isfinite(score.ade) and np.isfinite(score.fde)
        assert score.ade > 0.0 and score.fde > 0.0  # social force tracks are not straight
        assert 0.0 <= score.collision_rate <= 1.0
        assert score.predictions == 4 * (101 - 15)
        assert 0.0 < score.mean_speed <= 10.0


def test_predictors_given_by_name_or_spec_are_scored_in_that_order():
    by_name = evaluate_predictors("paper", episodes=2, seed=0, predictors=["kalman"])
    specs = [{"type": "kalman", "sigma_a": 0.5}, "kalman", "constant_velocity"]
    scores = evaluate_predictors("paper", episodes=2, seed=0, predictors=specs)
    assert [s.predictor for s in scores] == ["kalman(sigma_a=0.5)", "kalman", "constant_velocity"]
    assert scores[1] == by_name[0]
    assert scores[0].ade != scores[1].ade


def test_the_closed_loop_layers_are_given_by_kind():
    mpc = evaluate_predictors("paper", episodes=2, seed=0, predictors=["constant_velocity"])[0]
    oac = evaluate_predictors(
        "paper", episodes=2, seed=0, predictors=["constant_velocity"], vehicle="oac"
    )[0]
    assert oac.mpc_infeasible_steps == 0.0
    assert (oac.mean_speed, oac.ade) != (mpc.mean_speed, mpc.ade)  # the tracks change too


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"predictors": ["kalman", "kalman"]}, r"\['kalman'\] given twice"),
        ({"predictors": ["nope"]}, "predictor = 'nope' is not registered"),
        ({"predictors": [{"type": "kalman", "sigma_a": 0}]}, "sigma_a = 0: must be > 0"),
        ({"predictor": "kalman"}, "predictors=\\[...\\]"),
        ({"vehicle": "learned"}, "vehicle = 'learned' takes RL actions"),
        ({"pedestrain": "social_force"}, "unknown layer kind"),
    ],
)
def test_bad_specs_are_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        evaluate_predictors("paper", episodes=1, seed=0, **kwargs)


# -- failed predictors -----------------------------------------------------------------------
class RaisingInReplay(ConstantVelocityPredictor):
    def predict(self, history, horizon, dt):
        if len(history) > 5:
            raise KeyError("track_buffer")
        return super().predict(history, horizon, dt)


class Malformed(ConstantVelocityPredictor):
    def predict(self, history, horizon, dt):
        return super().predict(history, horizon, dt)[:, :2]


def refuse(params):
    raise RuntimeError("no weights file")


def fine_then_raising():
    """Built first for the open loop (fine), then for the closed loop (raises)."""
    built = []

    def factory(params):
        built.append(1)
        return ConstantVelocityPredictor() if len(built) == 1 else RaisingInReplay()

    return factory


@pytest.fixture
def broken_predictors():
    with registered(
        "broken_predictors",
        ("predictor", "refusing", refuse),
        ("predictor", "raising", RaisingInReplay),
        ("predictor", "malformed", Malformed),
        ("predictor", "late", fine_then_raising()),
    ):
        yield


def test_a_failed_predictor_is_reported_in_its_row_and_the_others_still_run(broken_predictors):
    names = ["refusing", "kalman", "raising", "malformed", "late"]
    scores = {s.predictor: s for s in evaluate_predictors(episodes=2, seed=0, predictors=names)}
    assert list(scores) == names
    errors = {name: score.error for name, score in scores.items() if score.status == "failed"}
    assert errors == {
        "refusing": "factory: RuntimeError: no weights file",
        "raising": "open loop: KeyError: 'track_buffer'",
        "malformed": "open loop: ValueError: predictor 'malformed' returned a float64 array of "
        "shape (15, 2) with finite values; expected a finite float array of shape (15, 4)",
        "late": "closed loop, episode 1: KeyError: 'track_buffer'",
    }
    for name in errors:
        score = scores[name]
        assert score.predictions == 0 and math.isnan(score.ade) and math.isnan(score.mean_speed)
    assert {scores[name].distribution for name in errors} == {"<runtime>"}
    assert scores["kalman"] == evaluate_predictors(episodes=2, seed=0, predictors=["kalman"])[0]


def test_a_predictor_that_takes_rl_actions_is_refused_before_anything_runs(broken_predictors):
    with pytest.raises(ValueError, match=r"predictor\(s\) \['learned'\] take RL actions"):
        evaluate_predictors(episodes=2, seed=0, predictors=["refusing", "kalman", "learned"])


def test_comparable_predictors_leave_out_what_cannot_be_built_by_name(broken_predictors):
    @dataclass(frozen=True)
    class WeightsSettings(Settings):
        weights: str = setting(REQUIRED, "-", "weights file")

    @hookimpl
    def register_predictors(register):
        register(
            "needs_weights", lambda params, settings: LearnedPredictor(params), WeightsSettings
        )

    plugin = type(
        "NeedsWeightsPlugin", (), {"register_predictors": staticmethod(register_predictors)}
    )
    plugins.register_plugin(plugin, name="needs_weights_plugin")
    try:
        names, left_out = comparable_predictors()
    finally:
        plugins.unregister_plugin("needs_weights_plugin")
    # a broken factory is kept: its row reports it
    assert names == ["constant_velocity", "kalman", "late", "malformed", "raising", "refusing"]
    assert left_out == {
        "learned": "takes RL actions (compare it in an env)",
        "needs_weights": "needs its setting(s) weights",
    }


class NoisyPredictor(ConstantVelocityPredictor):
    """Constant velocity plus noise drawn from the episode's generator."""

    def __init__(self):
        super().__init__()
        self.rng = None

    def reseed(self, rng):
        self.rng = rng

    def predict(self, history, horizon, dt):
        out = super().predict(history, horizon, dt)
        out[:, :2] += self.rng.normal(0.0, 0.05, (horizon, 2))
        return out


def test_a_stochastic_predictor_is_seeded_from_each_episode_open_and_closed_loop():
    with registered("noisy_plugin", ("predictor", "noisy", lambda params: NoisyPredictor())):
        first, plain = evaluate_predictors(
            episodes=2, seed=5, predictors=["noisy", "constant_velocity"]
        )
        again = evaluate_predictors(episodes=2, seed=5, predictors=["noisy"])[0]
    assert first.status == "ok", first.error
    assert first == again  # seeded from (seed, episode), the same every time
    assert first.ade > plain.ade  # the noise is drawn
    track, params = np.zeros((30, 4)), make_params()
    with pytest.raises(ValueError, match="predictor 'noisy' draws random numbers"):
        displacement_errors(params, "noisy", NoisyPredictor(), track)
    errors = displacement_errors(params, "noisy", NoisyPredictor(), track, np.random.default_rng(0))
    assert errors.shape == (30 - params.mpc_horizon, params.mpc_horizon)


def test_a_broken_predictor_is_named():
    class Broken:
        def reset(self):
            pass

        def predict(self, history, horizon, dt):
            return np.zeros((horizon, 3))

    params = make_params("paper")
    with pytest.raises(
        ValueError, match=r"predictor 'broken' returned a float64 array of shape \(15, 3\)"
    ):
        displacement_errors(params, "broken", Broken(), np.zeros((30, 4)))
