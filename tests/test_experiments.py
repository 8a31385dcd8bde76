"""The baseline experiment: grid, common random numbers, store, resume, backends."""

import os
import signal
import sqlite3
import subprocess
import sys
import time
import types

import pytest

from vpi_marl import hookimpl, plugins
from vpi_marl.experiments import baseline, store
from vpi_marl.experiments.baseline import ExperimentConfig, run_experiment, tasks

SMALL = ExperimentConfig(episodes=2, d_fronts=(11.5, 21.5), speeds=(2.0, 10.0))


def _rows(directory):
    connection = store.connect(directory)
    try:
        return list(store.read_rows(connection))
    finally:
        connection.close()


def test_a_small_grid_stores_one_complete_row_per_episode(tmp_path):
    summary = run_experiment(SMALL, tmp_path)
    rows = _rows(tmp_path)
    assert summary.ran == len(rows) == 2 * 2 * 2 * 3 and summary.failed == 0
    keys = {(r["controller"], r["d_front"], r["speed"], r["replicate"]) for r in rows}
    assert keys == set(tasks(SMALL.resolved()))
    may_be_null = {
        "error",
        "crossing_start_time",
        "accepted_gap",
        "crossing_duration",
        "post_encroachment_time",
        "first_through",
    }
    for row in rows:
        assert row["error"] is None
        for name in set(store.COLUMN_NAMES) - may_be_null:
            assert row[name] is not None, name
        assert row["mpc_infeasible_steps"] >= 0
        assert row["yielded"] in ("pedestrian", "vehicle", "collision", "none")
    assert any(row["crossing_start_time"] is not None for row in rows)


def test_pedestrian_draws_are_common_to_the_controllers(tmp_path):
    run_experiment(SMALL, tmp_path)
    draws = {}
    for row in _rows(tmp_path):
        key = (row["d_front"], row["speed"], row["replicate"])
        draws.setdefault(key, set()).add((row["gap_threshold"], row["ped_desired_speed"]))
    assert all(len(values) == 1 for values in draws.values())
    assert len({next(iter(v)) for v in draws.values()}) == len(draws)  # but differ across keys


def test_results_do_not_depend_on_the_number_of_workers(tmp_path, monkeypatch):
    monkeypatch.setattr(baseline, "CHUNK", 3)  # 8 chunks: both workers get some
    run_experiment(SMALL, tmp_path / "one", workers=1)
    run_experiment(SMALL, tmp_path / "two", workers=2)
    assert _rows(tmp_path / "one") == _rows(tmp_path / "two")


def test_ray_backend_gives_the_process_backends_results(tmp_path, monkeypatch):
    pytest.importorskip("ray", reason="the ray extra")
    monkeypatch.setattr(baseline, "CHUNK", 2)
    config = ExperimentConfig(episodes=2, d_fronts=(16.5,), speeds=(2.0, 10.0))
    run_experiment(config, tmp_path / "process", workers=2)
    run_experiment(config, tmp_path / "ray", workers=2, backend="ray")
    assert _rows(tmp_path / "process") == _rows(tmp_path / "ray")


def test_rerunning_needs_resume_and_the_same_configuration(tmp_path):
    run_experiment(SMALL, tmp_path)
    with pytest.raises(ValueError, match="already holds 24 episodes"):
        run_experiment(SMALL, tmp_path)
    again = run_experiment(SMALL, tmp_path, resume=True)
    assert (again.ran, again.skipped) == (0, 24)
    with pytest.raises(ValueError, match="different configuration") as error:
        run_experiment(ExperimentConfig(episodes=3, d_fronts=(11.5,)), tmp_path, resume=True)
    assert "d_fronts: stored [11.5, 21.5], requested [11.5]" in str(error.value)
    assert "episodes: stored 2, requested 3" in str(error.value)


KILLED_RUN = """
import sys
from vpi_marl.experiments.baseline import ExperimentConfig, run_experiment
config = ExperimentConfig(episodes=6, controllers=("vkc", "oac"))
run_experiment(config, sys.argv[1], workers=2, resume=True)
"""


def test_a_killed_run_resumes_without_losing_or_duplicating_episodes(tmp_path):
    killed, clean = tmp_path / "killed", tmp_path / "clean"
    process = subprocess.Popen([sys.executable, "-c", KILLED_RUN, str(killed)])
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # wait until some chunks are stored, then SIGKILL
        time.sleep(0.05)
        if (killed / store.DATABASE).exists():
            try:
                count = (
                    sqlite3.connect(killed / store.DATABASE)
                    .execute("SELECT COUNT(*) FROM episodes")
                    .fetchone()[0]
                )
            except sqlite3.OperationalError:
                continue
            if count >= 120:
                break
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    partial = len(_rows(killed))
    config = ExperimentConfig(episodes=6, controllers=("vkc", "oac"))
    summary = run_experiment(config, killed, resume=True)
    assert 0 < partial < 360 and summary.skipped == partial
    run_experiment(config, clean)
    assert _rows(killed) == _rows(clean)  # same episodes, none lost or duplicated


class ExplodingController:
    def __init__(self, params):
        pass

    def reset(self, world):
        pass

    def command(self, world, perception):
        raise RuntimeError("boom")


def test_a_failing_episode_is_recorded_and_the_run_goes_on(tmp_path, monkeypatch):
    @hookimpl
    def register_vehicle_controllers(register):
        register("exploding", ExplodingController)

    name = plugins.register_plugin(
        types.SimpleNamespace(register_vehicle_controllers=register_vehicle_controllers),
        name="exploding-plugin",
    )
    try:
        config = ExperimentConfig(
            episodes=1, d_fronts=(21.5,), speeds=(8.0,), controllers=("vkc", "exploding")
        )
        summary = run_experiment(config, tmp_path)
    finally:
        plugins.unregister_plugin(name)
    rows = {row["controller"]: row for row in _rows(tmp_path)}
    assert summary.failed == summary.failed_in_store == 1 and summary.ran == 2
    assert rows["exploding"]["error"] == "RuntimeError: boom"
    assert rows["vkc"]["error"] is None
    # Resuming alone keeps the failure (and says so); --retry-failed runs it again.
    monkeypatch.setattr(ExplodingController, "command", lambda self, world, perception: 0.0)
    monkeypatch.setattr(baseline, "_simulations", {})  # as a new process would start
    try:
        name = plugins.register_plugin(
            types.SimpleNamespace(register_vehicle_controllers=register_vehicle_controllers),
            name="exploding-plugin",
        )
        again = run_experiment(config, tmp_path, resume=True)
        assert (again.ran, again.failed_in_store) == (0, 1)
        retried = run_experiment(config, tmp_path, resume=True, retry_failed=True)
        assert (retried.ran, retried.failed, retried.failed_in_store) == (1, 0, 0)
    finally:
        plugins.unregister_plugin(name)


@pytest.mark.parametrize(
    ("config", "message"),
    [
        (ExperimentConfig(episodes=0), "episodes = 0"),
        (ExperimentConfig(controllers=("warp",)), "vehicle = 'warp' is not registered"),
        (ExperimentConfig(predictor="oracle"), "predictor = 'oracle' is not registered"),
        (ExperimentConfig(speeds=(50.0,)), "speeds"),
        (ExperimentConfig(preset="papers"), "preset = 'papers'"),
        (ExperimentConfig(controllers=("vkc", "vkc")), "a name is repeated"),
        (ExperimentConfig(controllers=("learned",)), "takes RL actions"),
        (ExperimentConfig(seed=-1), "seed = -1"),
        (ExperimentConfig(speeds=(2.0, 2.0)), "values must differ"),
    ],
)
def test_invalid_configurations_are_rejected(config, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        run_experiment(config, tmp_path)


def test_invalid_runner_arguments_are_rejected(tmp_path):
    with pytest.raises(ValueError, match="backend = 'slurm'"):
        run_experiment(SMALL, tmp_path, backend="slurm")
    with pytest.raises(ValueError, match="workers = 0"):
        run_experiment(SMALL, tmp_path, workers=0)


def test_cli_runs_a_small_grid_end_to_end_and_compares_presets(tmp_path, capsys):
    from vpi_marl.cli import main

    paper, reference = tmp_path / "paper", tmp_path / "reference"
    grid = ["--episodes", "1", "--d-front", "21.5", "--speeds", "2,10", "--workers", "1"]
    assert main(["baseline", *grid, "--out", str(paper)]) == 0
    assert main(["baseline", "--preset", "reference", *grid, "--out", str(reference)]) == 0
    out = capsys.readouterr().out
    assert "6 episodes in" in out and "0 failed" in out
    for directory in (paper, reference):
        assert (directory / "results.csv").read_text().count("\n") == 7
        assert (directory / "report.md").exists()
        pngs = sorted(p.name for p in (directory / "figures").glob("*.png"))
        assert "quantitative_dfront_21.5.png" in pngs and len(pngs) == 1 + 2 * 3
        assert all((directory / "figures" / name).stat().st_size > 10_000 for name in pngs)
    assert main(["report", str(paper), "--compare", str(reference)]) == 0
    report = (paper / "report.md").read_text()
    assert "## Compared with" in report and "(reference)" in report
    assert main(["report", str(tmp_path / "nothing")]) == 2
