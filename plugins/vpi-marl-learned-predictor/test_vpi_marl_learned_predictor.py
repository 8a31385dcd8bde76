"""Tests of the learned predictor, its shipped weights and its entry point (numpy only)."""

from __future__ import annotations

import importlib.metadata
import json
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import vpi_marl_learned_predictor as plugin
from vpi_marl_learned_predictor import analysis, data, mlp
from vpi_marl_learned_predictor import features as feat
from vpi_marl_learned_predictor.predictor import LearnedPredictor, LearnedPredictorSettings

import vpi_marl
from vpi_marl import cli, crossing_v0, plugins, registry
from vpi_marl.params import make_params
from vpi_marl.predictor_eval import evaluate_predictors, scenarios
from vpi_marl.simulation import Simulation
from vpi_marl.specs import LayerSpec
from vpi_marl.testing import check_predictor

DISTRIBUTION = "vpi-marl-learned-predictor"
ENTRY_POINT = "learned_predictor"


@pytest.fixture(scope="module")
def predictor() -> LearnedPredictor:
    return LearnedPredictor(make_params("paper"), LearnedPredictorSettings())


@pytest.fixture(scope="module")
def track() -> np.ndarray:
    """A 101-state pedestrian track: approach, wait, cross (MPC, paper preset)."""
    (track, *_) = data.simulate_tracks(1, np.random.default_rng(7))
    return track


def _walker(k: int) -> np.ndarray:
    """``k`` states of a pedestrian slowing down toward the kerb, 0.1 s apart."""
    t = np.arange(k) * 0.1
    vy = 1.4 - 0.3 * t
    return np.stack([0.01 * t, -2.0 + 1.4 * t - 0.15 * t**2, np.full(k, 0.01), vy], axis=1)


# -- the Predictor contract ------------------------------------------------------------
@pytest.mark.parametrize("preset", ["paper", "reference"])
def test_keeps_the_predictor_contract(preset: str) -> None:
    check_predictor(LearnedPredictor, preset, settings=LearnedPredictorSettings, episodes=2)


@pytest.mark.parametrize("dt", [0.1, 0.05, 0.25])
@pytest.mark.parametrize("horizon", [1, 15, 30, 31, 75])
@pytest.mark.parametrize("k", [1, 2, 10, 11, 60])
def test_shape_dtype_and_finite(
    predictor: LearnedPredictor, k: int, horizon: int, dt: float
) -> None:
    history = _walker(k)
    before = history.copy()
    out = predictor.predict(history, horizon, dt)
    assert type(out) is np.ndarray
    assert out.shape == (horizon, 4)
    assert out.dtype == np.float64
    assert np.isfinite(out).all()
    np.testing.assert_array_equal(history, before)  # read only
    assert not np.shares_memory(out, history)


def test_deterministic_across_calls_instances_and_reset(
    predictor: LearnedPredictor, track: np.ndarray
) -> None:
    history = track[:40]
    first = predictor.predict(history, 30, 0.1)
    predictor.reset()
    np.testing.assert_array_equal(predictor.predict(history, 30, 0.1), first)
    np.testing.assert_array_equal(LearnedPredictor().predict(history, 30, 0.1), first)
    # Stateless: what was predicted before does not matter.
    predictor.predict(track[:90], 30, 0.1)
    np.testing.assert_array_equal(predictor.predict(history, 30, 0.1), first)


def test_first_step_is_near_the_constant_velocity_one(predictor: LearnedPredictor) -> None:
    history = np.array([[0.0, -2.0, 0.0, 1.4]])
    out = predictor.predict(history, 1, 0.1)
    np.testing.assert_allclose(out[0, :2], [0.0, -1.86], atol=0.02)


# -- horizon: truncation and autoregressive roll-out -----------------------------------
def test_shorter_horizon_is_a_truncation(predictor: LearnedPredictor, track: np.ndarray) -> None:
    full = predictor.predict(track[:30], 30, 0.1)
    np.testing.assert_array_equal(predictor.predict(track[:30], 15, 0.1), full[:15])
    np.testing.assert_array_equal(predictor.predict(track[:30], 1, 0.1), full[:1])


def test_longer_horizon_rolls_out_from_the_predicted_states(
    predictor: LearnedPredictor, track: np.ndarray
) -> None:
    history = track[:25]
    first = predictor.predict(history, 30, 0.1)
    out = predictor.predict(history, 75, 0.1)
    np.testing.assert_array_equal(out[:30], first)
    second = predictor.predict(np.concatenate([history, first]), 30, 0.1)
    np.testing.assert_array_equal(out[30:60], second)
    third = predictor.predict(np.concatenate([history, first, second]), 15, 0.1)
    np.testing.assert_array_equal(out[60:], third)


# -- other dt: linear interpolation to and from the model grid -------------------------
def test_half_dt_matches_the_model_grid(predictor: LearnedPredictor, track: np.ndarray) -> None:
    coarse = track[:40]
    fine = np.empty((2 * len(coarse) - 1, 4))
    fine[0::2] = coarse
    fine[1::2] = 0.5 * (coarse[:-1] + coarse[1:])
    reference = predictor.predict(coarse, 30, 0.1)
    out = predictor.predict(fine, 60, 0.05)
    np.testing.assert_allclose(out[1::2], reference, rtol=0, atol=1e-12)
    midpoints = 0.5 * (np.concatenate([coarse[-1:], reference[:-1]]) + reference)
    np.testing.assert_allclose(out[0::2], midpoints, rtol=0, atol=1e-12)


def test_double_dt_reads_every_other_model_step(
    predictor: LearnedPredictor, track: np.ndarray
) -> None:
    coarse = track[:41]
    # Spaced 0.2 s: the window's odd rows are interpolated, the prediction's rows are
    # the model's even steps.
    out = predictor.predict(coarse[::2], 20, 0.2)
    window = feat.window(coarse[::2], 0.2)
    np.testing.assert_allclose(window[1::2], coarse[::2][-5:], atol=1e-12)
    np.testing.assert_allclose(out[:15], predictor.rollout(window, 40)[1::2][:15], atol=1e-12)


# -- the start of an episode and missing observations ----------------------------------
@pytest.mark.parametrize("k", [1, 4, 9])
def test_short_history_is_extended_backwards_at_the_first_velocity(
    predictor: LearnedPredictor, k: int
) -> None:
    history = _walker(20)[10 : 10 + k]
    first = history[0]
    back = np.arange(feat.HISTORY - k, 0, -1)[:, np.newaxis] * 0.1
    extended = np.concatenate(
        [np.hstack([first[:2] - back * first[2:], np.tile(first[2:], (len(back), 1))]), history]
    )
    assert extended.shape == (feat.HISTORY, 4)
    np.testing.assert_allclose(feat.window(history, 0.1), extended, atol=1e-15)
    np.testing.assert_allclose(
        predictor.predict(history, 30, 0.1), predictor.predict(extended, 30, 0.1), atol=1e-12
    )


def test_short_history_at_another_dt_is_extended_the_same_way() -> None:
    history = _walker(20)[10:12]  # two states 0.1 s apart, read as 0.05 s apart
    out = feat.window(history, 0.05)
    np.testing.assert_allclose(out[-1], history[-1])
    # 0.1 s before now is 0.05 s before the first state: extended at its velocity.
    expected = history[0].copy()
    expected[:2] -= 0.05 * history[0, 2:]
    np.testing.assert_allclose(out[-2], expected, atol=1e-15)
    np.testing.assert_allclose(np.diff(out[:-1, :2], axis=0), 0.1 * np.tile(history[0, 2:], (8, 1)))


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_lost_observation_starts_the_track_after_it(
    predictor: LearnedPredictor, track: np.ndarray, bad: float
) -> None:
    history = track[:30].copy()
    history[12, 1] = bad
    np.testing.assert_array_equal(
        predictor.predict(history, 30, 0.1), predictor.predict(track[13:30], 30, 0.1)
    )
    history[28] = bad  # inside the window: only the current state is left
    np.testing.assert_array_equal(
        predictor.predict(history, 30, 0.1), predictor.predict(track[29:30], 30, 0.1)
    )


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_current_state_is_an_error(predictor: LearnedPredictor, bad: float) -> None:
    history = _walker(5)
    history[-1, 2] = bad
    with pytest.raises(ValueError, match=r"history\[-1\] = .*current state must be finite"):
        predictor.predict(history, 30, 0.1)


@pytest.mark.parametrize("history", [np.zeros((0, 4)), np.zeros((5, 3)), np.zeros(4)])
def test_history_shape_is_checked(predictor: LearnedPredictor, history: np.ndarray) -> None:
    with pytest.raises(ValueError, match=r"history of shape .*expected \(k, 4\)"):
        predictor.predict(history, 30, 0.1)


@pytest.mark.parametrize("horizon", [0, -3, 1.5, True, "30"])
def test_horizon_is_checked(predictor: LearnedPredictor, horizon: object) -> None:
    with pytest.raises(ValueError, match=r"horizon = .*integer >= 1"):
        predictor.predict(_walker(3), horizon, 0.1)  # type: ignore[arg-type]


@pytest.mark.parametrize("dt", [0.0, -0.1, math.nan, math.inf, True])
def test_dt_is_checked(predictor: LearnedPredictor, dt: float) -> None:
    with pytest.raises(ValueError, match=r"dt = .*finite number > 0 \[s\]"):
        predictor.predict(_walker(3), 30, dt)


# -- the shipped weights ---------------------------------------------------------------
def test_shipped_weights_and_their_record() -> None:
    assert plugin.WEIGHTS.is_file()
    assert plugin.WEIGHTS.stat().st_size < 500_000
    record = json.loads(plugin.RECORD.read_text())
    assert record["command"].startswith("python -m vpi_marl_learned_predictor.train --out")
    assert isinstance(record["config"]["seed"], int)
    assert record["pairs"]["train"] > 10_000
    network = mlp.load(plugin.WEIGHTS)
    assert (network.n_inputs, network.n_outputs) == (feat.N_FEATURES, feat.N_OUTPUTS)
    model = record["model"]
    assert (model["dt"], model["history"], model["horizon"]) == (
        feat.MODEL_DT,
        feat.HISTORY,
        feat.HORIZON,
    )
    sizes = sum(w.size + b.size for w, b in zip(network.weights, network.biases, strict=True))
    assert model["parameters"] == sizes
    errors = record["validation_errors_m"]
    assert errors["learned_mlp"]["ade_30"] < errors["constant_velocity"]["ade_30"]


def test_beats_constant_velocity_on_fresh_tracks(predictor: LearnedPredictor) -> None:
    # Tracks the weights have not seen (another seed), one per preset and vehicle.
    dataset = data.pairs(data.simulate_tracks(1, np.random.default_rng(2026)))
    cv = feat.constant_velocity(dataset.windows[:, -1])
    learned = cv + predictor.network(dataset.inputs).reshape(cv.shape)

    def ade(predicted: np.ndarray) -> float:
        return float(np.hypot(*(predicted - dataset.futures)[..., :2].transpose(2, 0, 1)).mean())

    assert ade(learned) < 0.9 * ade(cv)


def test_predict_uses_the_network_as_the_dataset_does(
    predictor: LearnedPredictor, track: np.ndarray
) -> None:
    dataset = data.pairs([track])
    k = 33
    expected = dataset.futures[k] - dataset.targets[k].reshape(feat.HORIZON, 4)  # = cv
    np.testing.assert_allclose(feat.constant_velocity(track[k]), expected, atol=1e-12)
    residual = predictor.network(dataset.inputs[k]).reshape(feat.HORIZON, 4)
    np.testing.assert_allclose(
        predictor.predict(track[: k + 1], 30, 0.1), expected + residual, atol=1e-12
    )


def _with(weights: Path) -> LearnedPredictor:
    return LearnedPredictor(make_params("paper"), LearnedPredictorSettings(weights=str(weights)))


def test_other_weights_by_path(tmp_path: Path, predictor: LearnedPredictor) -> None:
    with np.load(plugin.WEIGHTS) as shipped:
        arrays = {name: shipped[name] for name in shipped.files}
    path = tmp_path / "copy.npz"
    mlp.save(path, arrays)
    np.testing.assert_array_equal(
        _with(path).predict(_walker(12), 30, 0.1), predictor.predict(_walker(12), 30, 0.1)
    )
    assert _with(path).weights == path.resolve()
    assert predictor.weights == plugin.WEIGHTS


def test_wrong_weights_are_clear_errors(tmp_path: Path) -> None:
    small = tmp_path / "small.npz"
    mlp.save(small, {**_tiny_network(3, 5), "in_mean": np.zeros(3), "in_std": np.ones(3)})
    with pytest.raises(ValueError, match=r"weights = '.*small.npz': a network with 3 inputs "):
        _with(small)
    with pytest.raises(ValueError, match=r"weights = '.*missing.npz': no such file"):
        _with(tmp_path / "missing.npz")
    text = tmp_path / "notes.npz"
    text.write_text("not a network")
    with pytest.raises(ValueError, match=r"weights = '.*notes.npz': "):
        _with(text)
    broken = tmp_path / "broken.npz"
    mlp.save(broken, _tiny_network(22, 120))
    broken.write_bytes(broken.read_bytes()[:100])  # a truncated zip
    with pytest.raises(ValueError, match=r"weights = '.*broken.npz': not a weights file"):
        _with(broken)
    incomplete = tmp_path / "incomplete.npz"
    np.savez(incomplete, w0=np.zeros((22, 4)))
    with pytest.raises(ValueError, match=r"weights = '.*incomplete.npz': missing arrays"):
        _with(incomplete)
    with pytest.raises(ValueError, match=r"weights = 3: expected text"):
        LearnedPredictorSettings(weights=3)  # type: ignore[arg-type]


def _tiny_network(n_in: int, n_out: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "w0": rng.normal(size=(n_in, 4)),
        "b0": rng.normal(size=4),
        "w1": rng.normal(size=(4, n_out)),
        "b1": rng.normal(size=n_out),
        "in_mean": rng.normal(size=n_in),
        "in_std": rng.uniform(0.5, 2.0, size=n_in),
        "out_mean": rng.normal(size=n_out),
        "out_std": rng.uniform(0.5, 2.0, size=n_out),
    }


def test_mlp_folds_the_normalisation_exactly() -> None:
    arrays = _tiny_network(3, 2)
    x = np.random.default_rng(1).normal(size=(6, 3))
    h = np.tanh((x - arrays["in_mean"]) / arrays["in_std"] @ arrays["w0"] + arrays["b0"])
    expected = (h @ arrays["w1"] + arrays["b1"]) * arrays["out_std"] + arrays["out_mean"]
    network = mlp.MLP(arrays)
    np.testing.assert_allclose(network(x), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(network(x[0]), expected[0], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"w1": None}, r"missing arrays \['w1'\]"),
        ({"b0": np.zeros(5)}, "layer 0 has w0"),
        ({"in_std": np.zeros(3)}, "standard deviation <= 0"),
        ({"out_mean": np.zeros(3)}, "normalisation shapes"),
        ({"b1": np.array([np.nan, 0.0])}, "non-finite"),
    ],
)
def test_invalid_weights_are_refused(change: dict[str, np.ndarray | None], message: str) -> None:
    changed = {**_tiny_network(3, 2), **change}
    arrays = {k: v for k, v in changed.items() if v is not None}
    with pytest.raises(ValueError, match=message):
        mlp.MLP(arrays)


# -- installation: the entry point and the host ----------------------------------------
@pytest.fixture
def autoloaded() -> Iterator[None]:
    """The host as in a user's process: installed entry points autoloaded."""
    try:
        with pytest.MonkeyPatch.context() as mp:
            mp.delenv(plugins.DISABLE_AUTOLOAD_ENV, raising=False)
            plugins.reset_plugins()
            yield
    finally:
        plugins.reset_plugins()


def test_entry_point_is_installed() -> None:
    found = [
        ep
        for ep in importlib.metadata.entry_points(group=plugins.ENTRY_POINT_GROUP)
        if ep.name == ENTRY_POINT
    ]
    assert found, f"not installed: pip install -e plugins/{DISTRIBUTION}"
    (entry_point,) = found
    assert entry_point.value == "vpi_marl_learned_predictor"
    assert entry_point.dist is not None
    assert entry_point.dist.name == DISTRIBUTION
    assert entry_point.load() is plugin


def test_registered_by_name(autoloaded: None, capsys: pytest.CaptureFixture[str]) -> None:
    entry = registry.resolve("predictor", plugin.NAME)
    assert entry.factory is LearnedPredictor
    assert entry.settings is LearnedPredictorSettings
    assert (entry.plugin, entry.distribution) == (ENTRY_POINT, DISTRIBUTION)
    assert not [f for f in registry.failed_plugins() if f.distribution == DISTRIBUTION]
    assert cli.main(["plugins"]) == 0
    out = capsys.readouterr().out
    line = next(row for row in out.splitlines() if f" {plugin.NAME} " in row)
    assert line.split()[:4] == ["predictor", plugin.NAME, ENTRY_POINT, DISTRIBUTION]
    assert "weights" in line


def test_other_weights_through_a_spec(autoloaded: None, tmp_path: Path) -> None:
    with np.load(plugin.WEIGHTS) as shipped:
        arrays = {name: shipped[name] for name in shipped.files}
    arrays["b2"] = arrays["b2"] + 0.01  # a slightly different network
    path = tmp_path / "other.npz"
    mlp.save(path, arrays)
    spec = {"type": plugin.NAME, "weights": str(path)}
    built = LayerSpec.of("predictor", spec).build(make_params("paper"))
    assert built.weights == path.resolve()
    predictions: dict[str, list[np.ndarray]] = {"shipped": [], "other": []}

    def episode(name: str, predictor: object) -> dict[str, object]:
        def seen(sim: Simulation) -> None:
            predictions[name].append(sim.track.predicted().copy())

        result = vpi_marl.run_episode(predictor=predictor, vehicle="mpc", seed=3, on_step=seen)
        return result.metrics

    episode("shipped", plugin.NAME)
    other_run = episode("other", spec)
    assert other_run["predictor_layer"] == f"{plugin.NAME}(weights={str(path)!r})"
    # The episode predicts with the other network (the MPC's trajectory may still be the
    # same: where no constraint binds, the prediction does not change its optimum).
    assert not np.array_equal(predictions["other"][1], predictions["shipped"][1])
    with pytest.raises(ValueError, match="no such file"):
        vpi_marl.run_episode(predictor={"type": plugin.NAME, "weights": "missing.npz"})
    with pytest.raises(ValueError, match=r"unknown setting\(s\) \['weight'\]"):
        LayerSpec.of("predictor", {"type": plugin.NAME, "weight": str(path)})


def test_run_episode_with_the_mpc(autoloaded: None) -> None:
    result = vpi_marl.run_episode(predictor=plugin.NAME, vehicle="mpc", seed=3)
    assert result.metrics["predictor_layer"] == plugin.NAME
    assert result.metrics["steps"] > 0
    assert math.isfinite(result.metrics["min_distance"])
    again = vpi_marl.run_episode(predictor=plugin.NAME, vehicle="mpc", seed=3)
    assert again.metrics == result.metrics


def test_parallel_env(autoloaded: None) -> None:
    env = crossing_v0.parallel_env(predictor=plugin.NAME)
    try:
        assert isinstance(env.layers.predictor, LearnedPredictor)
        observations, _ = env.reset(seed=0)
        for _ in range(15):
            if not env.agents:
                break
            spaces = {agent: env.action_space(agent) for agent in env.agents}
            actions = {agent: (s.low + s.high) / 2 for agent, s in spaces.items()}
            observations, *_ = env.step(actions)
        assert all(np.isfinite(obs).all() for obs in observations.values())
    finally:
        env.close()


def test_in_the_predictor_comparison(autoloaded: None) -> None:
    scores = {s.predictor: s for s in evaluate_predictors("paper", episodes=2, seed=0)}
    assert {"constant_velocity", "kalman", plugin.NAME} <= set(scores)
    learned = scores[plugin.NAME]
    assert learned.predictions == scores["constant_velocity"].predictions > 0
    assert math.isfinite(learned.ade) and math.isfinite(learned.fde)
    assert learned.ade != scores["constant_velocity"].ade


def test_analysis_by_phase_and_closed_loop(
    autoloaded: None, capsys: pytest.CaptureFixture[str]
) -> None:
    params = make_params("paper")
    cases = scenarios(params, 2, 0)
    table = analysis.by_phase(params, cases)
    assert set(table) == set(analysis.PREDICTORS)
    assert {"approach", "cross"} <= set(table[plugin.NAME])
    for ade, fde in table[plugin.NAME].values():
        assert 0.0 <= ade < 1.0 and 0.0 <= fde < 2.0
    rows = analysis.closed_loop(params, cases)
    shares = ("pedestrian", "vehicle", "none", "collision")
    assert sum(rows[plugin.NAME][key] for key in shares) == pytest.approx(1.0)
    assert analysis.main(["--episodes", "1"]) == 0
    assert "learned_mlp" in capsys.readouterr().out
