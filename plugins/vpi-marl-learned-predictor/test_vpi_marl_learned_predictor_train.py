"""Tests of the training command: a tiny run in seconds (skipped without torch)."""

from __future__ import annotations

import json
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip(
    "torch",
    reason="training needs torch: pip install -e 'plugins/vpi-marl-learned-predictor[train]'",
)

from vpi_marl_learned_predictor import features as feat  # noqa: E402
from vpi_marl_learned_predictor import mlp, train  # noqa: E402
from vpi_marl_learned_predictor.predictor import (  # noqa: E402
    RECORD,
    WEIGHTS,
    LearnedPredictor,
    LearnedPredictorSettings,
)

TINY = train.TrainConfig(episodes=1, epochs=3, hidden=8, batch=64, seed=5)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    out = tmp_path_factory.mktemp("tiny")
    return out, train.train(TINY, out, command="tiny")


def test_tiny_run_writes_loadable_weights(tiny_run: tuple[Path, dict[str, object]]) -> None:
    out, record = tiny_run
    assert json.loads((out / "mlp.json").read_text()) == record
    assert record["command"] == "tiny"
    tracks, pairs = record["tracks"], record["pairs"]
    assert isinstance(tracks, dict) and isinstance(pairs, dict)
    assert tracks["train"] + tracks["validation"] == 6  # 2 presets x 3 vehicles x 1
    assert pairs["train"] > 0 and pairs["validation"] > 0
    losses = record["train_loss"]
    assert isinstance(losses, dict)
    assert losses["last_epoch"] < losses["first_epoch"]
    predictor = LearnedPredictor(settings=LearnedPredictorSettings(weights=str(out / "mlp.npz")))
    out_states = predictor.predict(np.array([[0.0, -2.0, 0.0, 1.4]]), 30, 0.1)
    assert out_states.shape == (30, 4) and np.isfinite(out_states).all()


def test_training_is_deterministic(
    tiny_run: tuple[Path, dict[str, object]], tmp_path: Path
) -> None:
    out, record = tiny_run
    again = train.train(TINY, tmp_path, command="tiny")
    assert again["validation_errors_m"] == record["validation_errors_m"]
    with np.load(out / "mlp.npz") as first, np.load(tmp_path / "mlp.npz") as second:
        assert first.files == second.files
        for name in first.files:
            np.testing.assert_array_equal(first[name], second[name])


def test_numpy_network_matches_torch() -> None:
    torch.manual_seed(0)
    network = train.build_network(TINY).double()
    rng = np.random.default_rng(0)
    normalisation = {
        "in_mean": rng.normal(size=feat.N_FEATURES),
        "in_std": rng.uniform(0.5, 2.0, size=feat.N_FEATURES),
        "out_mean": rng.normal(size=feat.N_OUTPUTS),
        "out_std": rng.uniform(0.5, 2.0, size=feat.N_OUTPUTS),
    }
    x = rng.normal(size=(5, feat.N_FEATURES))
    with torch.no_grad():
        scaled = (x - normalisation["in_mean"]) / normalisation["in_std"]
        expected = network(torch.from_numpy(scaled)).numpy()
    expected = expected * normalisation["out_std"] + normalisation["out_mean"]
    numpy_network = mlp.MLP(train.export(network, normalisation))
    np.testing.assert_allclose(numpy_network(x), expected, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize(
    ("field", "value"),
    [("episodes", 0), ("epochs", 1.5), ("hidden", True), ("lr", 0.0), ("validation", 1.0)],
)
def test_config_is_checked(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=f"{field} = "):
        train.TrainConfig(**{field: value})  # type: ignore[arg-type]


def test_command_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    threads: list[int] = []
    monkeypatch.setattr(torch, "set_num_threads", threads.append)
    argv = ["--out", str(tmp_path), "--episodes", "1", "--epochs", "1", "--hidden", "4"]
    assert train.main(argv) == 0
    assert threads == [1]
    record = json.loads((tmp_path / "mlp.json").read_text())
    assert record["command"] == "python -m vpi_marl_learned_predictor.train " + " ".join(argv)
    assert record["config"]["hidden"] == 4
    assert "wrote" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        train.main(["--out", str(tmp_path), "--epochs", "0"])
    assert "epochs = 0" in capsys.readouterr().err


def test_the_shipped_weights_are_reproduced(tmp_path: Path) -> None:
    # The documented command (its record's configuration) on the versions it was run
    # with: the same simulated tracks and the same fit. Bit for bit (the same SHA-256)
    # on a CPU that computes as the recording machine's; another CPU's float32 kernels
    # (AVX2 against AVX-512) and numpy's summation round differently, seen up to 6e-5 in
    # a weight, far below what any change of data, seed or configuration moves. ~25 s.
    record = json.loads(RECORD.read_text())
    versions = {name: metadata.version(name) for name in ("numpy", "torch")}
    if versions != {name: record["versions"][name] for name in versions}:
        pytest.skip(f"reproduced only on the record's versions {record['versions']}")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the command runs
    try:
        again = train.train(train.TrainConfig(**record["config"]), tmp_path)
    finally:
        torch.set_num_threads(threads)
    assert again["pairs"] == record["pairs"]
    for model, errors in record["validation_errors_m"].items():
        assert again["validation_errors_m"][model] == pytest.approx(errors, rel=1e-5)
    fitted, shipped = np.load(tmp_path / "mlp.npz"), np.load(WEIGHTS)
    assert sorted(fitted.files) == sorted(shipped.files)
    for name in shipped.files:
        np.testing.assert_allclose(fitted[name], shipped[name], rtol=0, atol=1e-3, err_msg=name)
