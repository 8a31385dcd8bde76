"""The experiment on the batched engine: the single engine's store, row for row, bit for bit."""

import json
import warnings

import pytest

from tests.broken_plugins import registered
from tests.experiments.helpers import config_of, rows_of
from vpi_marl.batched.adapter import PerEpisodeAdapterWarning
from vpi_marl.batched.engine import BatchedSimulation
from vpi_marl.experiments import baseline, store
from vpi_marl.experiments.baseline import run_experiment
from vpi_marl.experiments.config import Condition, ExperimentConfig, controller_conditions
from vpi_marl.layers.controllers import VelocityKeepingControl
from vpi_marl.simulation import Simulation, build_layers

#: VKC, OAC and MPC with the constant-velocity and the Kalman predictor.
CONDITIONS = (
    *controller_conditions(["vkc", "oac", "mpc"]),
    *(Condition(f"{c}-kalman", {"vehicle": c, "predictor": "kalman"}) for c in ("vkc", "oac")),
    Condition("mpc-kalman", {"vehicle": "mpc", "predictor": "kalman"}),
)


def small(preset):
    return ExperimentConfig(
        preset=preset,
        episodes=3,
        d_fronts=(11.5, 21.5),
        speeds=(2.0, 10.0),
        conditions=CONDITIONS,
    )  # 72 episodes


def stored(directory):
    config = config_of(directory)
    for key in store.RUN_KEYS:  # the runs', not the experiment's
        config.pop(key)
    return config, rows_of(directory)


@pytest.fixture(scope="module", params=["paper", "reference"])
def single(request, tmp_path_factory):
    """The single engine's store of the small experiment, for each preset."""
    out = tmp_path_factory.mktemp(f"single-{request.param}")
    run_experiment(small(request.param), out, engine="single")
    return request.param, stored(out)


@pytest.mark.parametrize(
    ("chunk", "batch", "sizes"),
    [(1, baseline.BATCH, [1]), (5, baseline.BATCH, [2, 5]), (baseline.CHUNK, 5, [5])],
)
def test_the_batched_engine_stores_the_single_engines_rows(
    single, tmp_path, monkeypatch, chunk, batch, sizes
):
    # 12 episodes per condition in chunks of 1; of 5, 5 and 2; in one of 12 run in 5 rows
    # (``sizes``: the rows of the batched engines)
    preset, expected = single
    monkeypatch.setattr(baseline, "CHUNK", chunk)
    monkeypatch.setattr(baseline, "BATCH", batch)
    monkeypatch.setattr(baseline, "_simulations", {})
    run_experiment(small(preset), tmp_path)  # batched: the default
    config, rows = stored(tmp_path)
    assert len(rows) == 6 * 2 * 2 * 3
    if preset == "paper":  # collisions: batches of episodes that end at different steps
        assert len({row["steps"] for row in rows}) > 1 and any(row["collided"] for row in rows)
        assert any(row["mpc_infeasible_steps"] for row in rows)
    assert config == expected[0]
    for got, want in zip(rows, expected[1], strict=True):
        assert got == want  # every column, exactly (NULLs included)
    # and the batched engine ran every condition whose layers can run batched
    params = small(preset).params()
    engines = {}
    for (*_, layers, num_envs), engine in baseline._simulations.items():
        engines.setdefault(layers, {})[num_envs] = engine
    assert len(engines) == len(CONDITIONS)
    for layers, by_rows in engines.items():
        if batchable(params, json.loads(layers), sizes[-1]):
            assert sorted(by_rows) == sizes
            assert all(isinstance(engine, BatchedSimulation) for engine in by_rows.values())
        else:  # its episodes ran one by one
            assert by_rows[sizes[-1]] is None and isinstance(by_rows[None], Simulation)
    assert batchable(params, {"vehicle": "oac", "predictor": "kalman"}, sizes[-1])


def batchable(params, layers, num_envs):
    """Whether a condition's layers run in a batched engine of ``num_envs`` rows."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PerEpisodeAdapterWarning)
        try:
            BatchedSimulation(params, build_layers(params, **layers), num_envs)
        except ValueError:
            return False
    return True


def test_rows_refilled_from_a_chunks_queue_give_the_single_engines_rows(single, monkeypatch):
    # one chunk of every episode, 12 per condition in 5 rows: each row runs 2 or 3 episodes
    preset, expected = single
    monkeypatch.setattr(baseline, "BATCH", 5)
    config = small(preset).resolved()
    chunk = list(baseline.tasks(config))
    rows = baseline.run_chunk(config.as_dict(), chunk, "refill")
    expected_rows = {tuple(row[k] for k in store.KEY_COLUMNS): row for row in expected[1]}
    assert len(rows) == len(chunk) == len(expected_rows)
    for task, row in zip(chunk, rows, strict=True):  # in the chunk's order
        want = expected_rows[task]
        assert {name: row.get(name) for name in want} == want


def test_two_workers_store_the_single_engines_rows(single, tmp_path, monkeypatch):
    preset, expected = single
    monkeypatch.setattr(baseline, "CHUNK", 7)  # 12 chunks of 7 or 5, on both workers
    run_experiment(small(preset), tmp_path, workers=2)
    assert stored(tmp_path) == expected


class FailingAtSpeed(VelocityKeepingControl):
    """VKC that raises half a second into every episode whose desired speed is over 5 m/s."""

    batched = None  # a third-party layer: only the per-episode protocol

    def command(self, percept):
        if percept.t > 0.5 and percept.desired_speed > 5.0:
            raise RuntimeError("lost its map at speed")
        return super().command(percept)


class NanAtSpeed(VelocityKeepingControl):
    """VKC whose command is NaN half a second into every episode over 5 m/s."""

    batched = None

    def command(self, percept):
        if percept.t > 0.5 and percept.desired_speed > 5.0:
            return float("nan")
        return super().command(percept)


class ReportingBadly(VelocityKeepingControl):
    """VKC whose episode report raises for the episodes of a desired speed over 5 m/s."""

    batched = None

    def reset(self, percept):
        super().reset(percept)
        self.fast = percept.desired_speed > 5.0

    def episode_metrics(self):
        if self.fast:
            raise KeyError("no report at speed")
        return {"calm": True}


@pytest.mark.parametrize(
    ("layer", "message"),
    [
        (FailingAtSpeed, "raised RuntimeError: lost its map at speed (at "),
        (ReportingBadly, "raised KeyError: 'no report at speed' (at "),
        (NanAtSpeed, "raised ValueError: vehicle 'bad' returned float nan; expected a finite "),
    ],
)
def test_a_failing_layers_episodes_are_stored_as_failed_and_the_others_run(
    tmp_path, monkeypatch, layer, message
):
    config = ExperimentConfig(
        episodes=3,
        d_fronts=(11.5, 21.5),
        speeds=(2.0, 10.0),
        conditions=(*controller_conditions(["oac"]), Condition("bad", {"vehicle": "bad"})),
    )
    monkeypatch.setattr(baseline, "CHUNK", 4)  # the failure hits a batch mixing both speeds
    with registered("failing-vehicle", ("vehicle", "bad", layer)):
        batched = run_experiment(config, tmp_path / "batched")
        single = run_experiment(config, tmp_path / "single", engine="single")
        assert batchable(config.params(), {"vehicle": "bad"}, 4)  # it fails while stepping
    assert (batched.ran, batched.failed) == (single.ran, single.failed) == (24, 6)
    rows = rows_of(tmp_path / "batched")
    assert rows == rows_of(tmp_path / "single")
    for row in rows:
        if row["condition"] == "bad" and row["speed"] == 10.0:
            assert row["error"].startswith(f"vehicle 'bad' (distribution '<runtime>') {message}")
            assert row["collided"] is None
        else:
            assert row["error"] is None and row["collided"] is not None


def test_an_unknown_engine_is_refused_before_the_store_is_made(tmp_path):
    with pytest.raises(
        ValueError, match=r"engine = 'gpu': expected one of \['batched', 'single'\]"
    ):
        run_experiment(small("paper"), tmp_path / "out", engine="gpu")
    assert not (tmp_path / "out").exists()
