"""Test plugins for the experiment: a reporting predictor, a noisy gap estimator, failures."""

from __future__ import annotations

import contextlib
import math
import shutil
import sqlite3
import types
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vpi_marl import hookimpl, plugins
from vpi_marl.experiments import store
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.layers.time_gap import TimeGapEstimator
from vpi_marl.settings import Settings, setting

#: The store written by vpi_marl 0.1.0 (``vpi-marl baseline --episodes 2 --d-front 21.5
#: --speeds 2,10 --workers 1``). Never opened in place: copy it with :func:`old_store`.
STORE_010 = Path(__file__).parent.parent / "data" / "store-0.1.0"


def old_store(directory: Path) -> Path:
    """A copy of the 0.1.0 store in ``directory`` (a run directory); returns it."""
    directory.mkdir(parents=True, exist_ok=True)
    shutil.copy(STORE_010 / store.DATABASE, directory / store.DATABASE)
    return directory


def rows_of(directory: Path) -> list[dict]:
    """Every stored row of a run directory."""
    return store.read_run(directory)[1]


def config_of(directory: Path) -> dict:
    """The stored configuration of a run directory."""
    return store.read_run(directory)[0]


def count_rows(directory: Path) -> int:
    """Rows in the store, read while another process may write it."""
    connection = sqlite3.connect(directory / store.DATABASE)
    try:
        return int(connection.execute("SELECT COUNT(*) FROM episodes").fetchone()[0])
    finally:
        connection.close()


class CountingPredictor(ConstantVelocityPredictor):
    """Constant velocity, reporting how often it predicted (and a few other kinds of value)."""

    def __init__(self, params):
        super().__init__(params)
        self.calls = 0

    def reset(self):
        self.calls = 0

    def predict(self, history, horizon, dt):
        self.calls += 1
        return super().predict(history, horizon, dt)

    def episode_metrics(self):
        return {
            "predict_calls": self.calls,
            "busy": self.calls > 20,
            "mood": "busy" if self.calls > 20 else "calm",
            "never": math.inf,
            "speed": np.float64(1.5),  # a name of a key column: kept in extra
        }


@dataclass(frozen=True)
class NoisySettings(Settings):
    sigma: float = setting(0.5, "s", "noise std on the time gap", ge=0.0)


class NoisyGapEstimator(TimeGapEstimator):
    """The time gap with Gaussian noise: draws from the generator the host gives it."""

    def __init__(self, params, settings):
        super().__init__(params)
        self.sigma = settings.sigma
        self.rng = None

    def reseed(self, rng):
        self.rng = rng

    def estimate(self, world):
        estimate = super().estimate(world)
        if math.isfinite(estimate.gap):
            estimate = estimate._replace(gap=estimate.gap + self.sigma * self.rng.normal())
        return estimate


class ExplodingController:
    """A vehicle controller whose every command raises."""

    def __init__(self, params):
        pass

    def reset(self, percept):
        pass

    def command(self, percept):
        raise RuntimeError("boom")


class ShortPredictor(ConstantVelocityPredictor):
    """A predictor whose prediction is one step short of the horizon."""

    def predict(self, history, horizon, dt):
        return super().predict(history, horizon - 1, dt)


def unbuildable(params):
    """A vehicle controller factory that always fails."""
    raise RuntimeError("no weights file")


@hookimpl
def register_predictors(register):
    register("counting", CountingPredictor)
    register("short", ShortPredictor)


@hookimpl
def register_gap_estimators(register):
    register("noisy_gap", NoisyGapEstimator, settings=NoisySettings)


@hookimpl
def register_vehicle_controllers(register):
    register("exploding", ExplodingController)
    register("unbuildable", unbuildable)


TEST_PLUGIN = types.SimpleNamespace(
    register_predictors=register_predictors,
    register_gap_estimators=register_gap_estimators,
    register_vehicle_controllers=register_vehicle_controllers,
)


@contextlib.contextmanager
def plugin_layers() -> Iterator[None]:
    """The test plugin's layers registered for the duration (fork-started workers too)."""
    name = plugins.register_plugin(TEST_PLUGIN, name="experiment-test-layers")
    try:
        yield
    finally:
        plugins.unregister_plugin(name)
