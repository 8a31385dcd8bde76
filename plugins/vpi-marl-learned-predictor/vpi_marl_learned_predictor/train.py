"""Train the learned predictor: ``python -m vpi_marl_learned_predictor.train --out DIR``.

Simulates the training tracks (:mod:`vpi_marl_learned_predictor.data`), holds out a
tenth of the tracks for validation, fits a tanh MLP to the normalised residuals with
Adam (mean squared error, cosine learning-rate decay), and writes ``DIR/mlp.npz`` (the
weights, for :class:`~vpi_marl_learned_predictor.LearnedPredictor`) and
``DIR/mlp.json`` (the command, seed, data sizes, losses and the validation errors
against constant velocity). Needs torch (``pip install
"vpi-marl-learned-predictor[train]"``). One seed drives everything: the scenarios, the
split, the initial weights and the batches.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vpi_marl_learned_predictor import data, mlp
from vpi_marl_learned_predictor import features as feat


@dataclass(frozen=True)
class TrainConfig:
    """The settings of one training run."""

    episodes: int = 150  #: episodes per (preset, vehicle) pair (30 cover the grid once)
    epochs: int = 40
    hidden: int = 64  #: units per hidden layer
    layers: int = 2  #: hidden layers
    batch: int = 256
    lr: float = 2e-3  #: initial Adam learning rate
    validation: float = 0.1  #: fraction of the tracks held out
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("episodes", "epochs", "hidden", "layers", "batch"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} = {value!r}: expected an integer >= 1")
        if not 0.0 < self.lr < 1.0:
            raise ValueError(f"lr = {self.lr!r}: expected a number in (0, 1)")
        if not 0.0 < self.validation < 1.0:
            raise ValueError(f"validation = {self.validation!r}: expected a number in (0, 1)")


def build_network(config: TrainConfig) -> torch.nn.Sequential:
    """The torch MLP that :class:`vpi_marl_learned_predictor.mlp.MLP` evaluates."""
    modules: list[torch.nn.Module] = []
    width = feat.N_FEATURES
    for _ in range(config.layers):
        modules += [torch.nn.Linear(width, config.hidden), torch.nn.Tanh()]
        width = config.hidden
    modules.append(torch.nn.Linear(width, feat.N_OUTPUTS))
    return torch.nn.Sequential(*modules)


def _std(values: np.ndarray) -> np.ndarray:
    # A constant input (e.g. x of a pedestrian who never leaves x = 0) keeps a unit scale.
    std = values.std(axis=0)
    return np.where(std > 1e-6, std, 1.0)


def export(network: torch.nn.Sequential, normalisation: dict[str, np.ndarray]) -> dict[str, Any]:
    """The arrays of a weights file (see :mod:`vpi_marl_learned_predictor.mlp`)."""
    linear = [m for m in network if isinstance(m, torch.nn.Linear)]
    arrays = dict(normalisation)
    for i, layer in enumerate(linear):
        arrays[f"w{i}"] = layer.weight.detach().numpy().T.copy()
        arrays[f"b{i}"] = layer.bias.detach().numpy().copy()
    return arrays


def errors(predicted: np.ndarray, futures: np.ndarray) -> dict[str, float]:
    """ADE and FDE [m] over the whole model horizon and over its first 15 steps."""
    distance = np.hypot(*(predicted[..., 0:2] - futures[..., 0:2]).transpose(2, 0, 1))
    return {
        "ade_30": float(distance.mean()),
        "fde_30": float(distance[:, -1].mean()),
        "ade_15": float(distance[:, :15].mean()),
        "fde_15": float(distance[:, 14].mean()),
    }


def train(config: TrainConfig, out: Path, command: str = "") -> dict[str, Any]:
    """Simulate, fit, write ``out/mlp.npz`` and ``out/mlp.json``; returns the record."""
    started = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    tracks = data.simulate_tracks(config.episodes, rng)
    order = rng.permutation(len(tracks))
    n_val = max(1, round(config.validation * len(tracks)))
    held_out = np.zeros(len(tracks), dtype=bool)
    held_out[order[:n_val]] = True
    dataset = data.pairs(tracks)
    is_val = held_out[dataset.track]
    x, y = dataset.inputs[~is_val], dataset.targets[~is_val]
    normalisation = {
        "in_mean": x.mean(axis=0),
        "in_std": _std(x),
        "out_mean": y.mean(axis=0),
        "out_std": _std(y),
    }
    torch.manual_seed(int(rng.integers(2**62)))
    generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
    network = build_network(config).double()
    xt = torch.from_numpy((x - normalisation["in_mean"]) / normalisation["in_std"])
    yt = torch.from_numpy((y - normalisation["out_mean"]) / normalisation["out_std"])
    optimiser = torch.optim.Adam(network.parameters(), lr=config.lr)
    batches = -(-len(xt) // config.batch)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, config.epochs * batches)
    losses = []
    for _ in range(config.epochs):
        total = 0.0
        for index in torch.split(torch.randperm(len(xt), generator=generator), config.batch):
            optimiser.zero_grad()
            loss = torch.nn.functional.mse_loss(network(xt[index]), yt[index])
            torch.autograd.backward(loss)
            optimiser.step()
            schedule.step()
            total += loss.item() * len(index)
        losses.append(total / len(xt))
    arrays = export(network, normalisation)
    out.mkdir(parents=True, exist_ok=True)
    weights = out / "mlp.npz"
    mlp.save(weights, arrays)
    mlp.load.cache_clear()
    network_np = mlp.load(weights)
    val_windows, val_futures = dataset.windows[is_val], dataset.futures[is_val]
    cv = feat.constant_velocity(val_windows[:, -1])
    residual = network_np(dataset.inputs[is_val]).reshape(cv.shape)
    record = {
        "command": command,
        "config": asdict(config),
        "tracks": {"train": int(len(tracks) - n_val), "validation": n_val},
        "pairs": {"train": len(x), "validation": int(is_val.sum())},
        "presets": list(data.PRESETS),
        "vehicles": list(data.VEHICLES),
        "model": {
            "dt": feat.MODEL_DT,
            "history": feat.HISTORY,
            "horizon": feat.HORIZON,
            "inputs": feat.N_FEATURES,
            "outputs": feat.N_OUTPUTS,
            "parameters": int(sum(a.size for k, a in arrays.items() if k[0] in "wb")),
        },
        "train_loss": {"first_epoch": losses[0], "last_epoch": losses[-1]},
        "validation_errors_m": {
            "learned_mlp": errors(cv + residual, val_futures),
            "constant_velocity": errors(cv, val_futures),
        },
        "versions": {name: metadata.version(name) for name in ("vpi-marl", "numpy", "torch")},
        "seconds": round(time.perf_counter() - started, 1),
    }
    (out / "mlp.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


def main(argv: list[str] | None = None) -> int:
    """The command line: train and print the validation errors."""
    defaults = TrainConfig()
    parser = argparse.ArgumentParser(
        prog="python -m vpi_marl_learned_predictor.train", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--out", type=Path, required=True, help="directory for mlp.npz/.json")
    for name, value in asdict(defaults).items():
        parser.add_argument(f"--{name}", type=type(value), default=value)
    args = parser.parse_args(argv)
    config_args = {name: getattr(args, name) for name in asdict(defaults)}
    try:
        config = TrainConfig(**config_args)
    except ValueError as error:
        parser.error(str(error))
    argv_used = sys.argv[1:] if argv is None else argv
    command = shlex.join(["python", "-m", "vpi_marl_learned_predictor.train", *argv_used])
    torch.set_num_threads(1)
    record = train(config, args.out, command)
    print(json.dumps(record["validation_errors_m"], indent=2))
    print(f"wrote {args.out / 'mlp.npz'} and {args.out / 'mlp.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
