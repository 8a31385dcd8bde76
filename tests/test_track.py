"""The observed pedestrian track: what the vehicle has seen, and its predictor's output."""

import warnings

import numpy as np
import pytest

from tests.helpers import make_world
from vpi_marl.params import make_params
from vpi_marl.scenario import Scenario
from vpi_marl.simulation import Simulation, build_layers
from vpi_marl.track import ObservedTrack, check_prediction


class Recorder:
    """A predictor that records its calls and predicts the last state, held still."""

    def __init__(self):
        self.calls = []
        self.resets = 0

    def reset(self):
        self.resets += 1

    def predict(self, history, horizon, dt):
        self.calls.append((history.copy(), horizon, dt))
        return np.repeat(history[-1:], horizon, axis=0)


class Returns:
    """A predictor that returns a fixed object."""

    def __init__(self, out):
        self.out = out

    def reset(self):
        pass

    def predict(self, history, horizon, dt):
        return self.out


def _walk(track, params, states):
    for x, y, vx, vy in states:
        track.observe(make_world(params, ped_x=x, ped_y=y, ped_vx=vx, ped_vy=vy))


STATES = [(0.0, -2.0, 0.0, 1.4), (0.01, -1.86, 0.1, 1.4), (0.02, -1.72, 0.1, 1.3)]


def test_the_track_keeps_every_observed_state_oldest_first_the_last_one_current():
    params = make_params()
    track = ObservedTrack(Recorder(), "recorder", params)
    for k in range(1, len(STATES) + 1):
        _walk(track, params, STATES[k - 1 : k])
        assert track.observed().shape == (k, 4)
        np.testing.assert_array_equal(track.observed(), STATES[:k])
        np.testing.assert_array_equal(track.current(), STATES[k - 1])
        assert (track.x, track.y, track.vx, track.vy) == STATES[k - 1]


def test_the_predictor_gets_the_whole_track_the_horizon_and_dt():
    params = make_params(prediction_steps=12, dt=0.05)
    predictor = Recorder()
    track = ObservedTrack(predictor, "recorder", params)
    _walk(track, params, STATES)
    predicted = track.predicted()
    ((history, horizon, dt),) = predictor.calls
    np.testing.assert_array_equal(history, STATES)
    assert (horizon, dt) == (12, 0.05)
    assert predicted.shape == (12, 4)
    np.testing.assert_array_equal(predicted[-1], STATES[-1])


def test_the_prediction_is_computed_only_when_asked_and_once_per_step():
    params = make_params()
    predictor = Recorder()
    track = ObservedTrack(predictor, "recorder", params)
    _walk(track, params, STATES[:1])
    assert predictor.calls == []  # nobody asked
    first = track.predicted()
    assert track.predicted() is first and len(predictor.calls) == 1
    track.refresh()  # an action changed the predictor's output
    track.predicted()
    assert len(predictor.calls) == 2
    _walk(track, params, STATES[1:2])  # a new step
    track.predicted()
    assert len(predictor.calls) == 3 and len(predictor.calls[-1][0]) == 2


def test_the_track_holds_one_state_per_step_of_a_whole_episode():
    params = make_params(time_limit=0.5)
    sim = Simulation(params, build_layers(params, vehicle="vkc"))
    sim.reset(Scenario(d_front=36.5, vehicle_speed=2.0, gap_threshold=1.0, ped_desired_speed=1.4))
    assert sim.run() is False
    observed = sim.track.observed()
    assert observed.shape == (params.n_steps + 1, 4) == sim.track.history.shape
    assert observed[0].tolist() == [0.0, params.ped_start_y, 0.0, 1.4]
    w = sim.world
    assert observed[-1].tolist() == [w.ped_x, w.ped_y, w.ped_vx, w.ped_vy]
    assert np.all(np.diff(observed[:, 1]) > 0.0)  # walking toward the road, oldest first


def test_reset_forgets_the_track_and_resets_the_predictor():
    params = make_params()
    predictor = Recorder()
    track = ObservedTrack(predictor, "recorder", params)
    _walk(track, params, STATES)
    stale = track.predicted()
    track.reset()
    assert predictor.resets == 1 and track.observed().shape == (0, 4)
    _walk(track, params, [(5.0, 0.5, 0.0, 0.0)])
    np.testing.assert_array_equal(track.observed(), [[5.0, 0.5, 0.0, 0.0]])
    fresh = track.predicted()
    assert fresh is not stale and fresh[0].tolist() == [5.0, 0.5, 0.0, 0.0]
    np.testing.assert_array_equal(predictor.calls[-1][0], [[5.0, 0.5, 0.0, 0.0]])


@pytest.mark.parametrize(
    ("out", "described"),
    [
        (np.zeros((15, 2)), "a float64 array of shape (15, 2) with finite values"),
        (np.zeros((15, 4), dtype=np.int64), "a int64 array of shape (15, 4) with finite values"),
        (np.full((15, 4), np.nan), "a float64 array of shape (15, 4) with non-finite values"),
        ([[0.0] * 4] * 15, "list [[0.0, 0.0, 0.0, 0.0]"),
        (None, "NoneType None"),
    ],
)
def test_a_malformed_prediction_is_refused_naming_the_predictor(out, described):
    params = make_params()
    track = ObservedTrack(Returns(out), "bad", params)
    _walk(track, params, STATES[:1])
    expected = "expected a finite float array of shape (15, 4)"
    for _ in range(2):  # refused every time it is asked: a refused output is not kept
        with pytest.raises(ValueError) as info:
            track.predicted()
        assert str(info.value).startswith(f"predictor 'bad' returned {described}")
        assert str(info.value).endswith(expected)


def test_a_finite_float32_prediction_of_the_right_shape_is_accepted():
    check_prediction("p", np.zeros((30, 4), dtype=np.float32), (30, 4))
    with pytest.raises(
        ValueError, match=r"predictor 'p' returned a float64 array of shape \(4, 30\)"
    ):
        check_prediction("p", np.zeros((4, 30)), (30, 4))
    inf = np.zeros((30, 4))
    inf[29, 3] = -np.inf
    with pytest.raises(ValueError, match="non-finite values"):
        check_prediction("p", inf, (30, 4))


@pytest.mark.xfail(
    strict=True,
    reason="check_prediction sums without np.errstate: values whose sum overflows (refused "
    "by design, > 1e300 m) emit a numpy RuntimeWarning, which under -W error replaces the "
    "ValueError naming the predictor",
)
def test_an_absurdly_large_prediction_is_refused_without_a_numpy_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match="predictor 'p' returned"):
            check_prediction("p", np.full((30, 4), 1e308), (30, 4))
