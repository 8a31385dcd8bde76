"""The experiment runner: grid, common random numbers, settings, extra metrics, resume."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from tests.experiments.helpers import (
    ExplodingController,
    config_of,
    count_rows,
    old_store,
    plugin_layers,
    rows_of,
)
from tests.helpers import PAPER_010
from vpi_marl.experiments import baseline, store
from vpi_marl.experiments.baseline import run_experiment, tasks
from vpi_marl.experiments.config import (
    Condition,
    ExperimentConfig,
    controller_conditions,
    parameters_record,
    read_experiment_file,
)
from vpi_marl.params import make_params

SMALL = ExperimentConfig(episodes=2, d_fronts=(11.5, 21.5), speeds=(2.0, 10.0))
#: The configuration of the 0.1.0 store in tests/data/store-0.1.0.
# 0.1.0's store, written with 0.1.0's paper preset: reproduced with its settings
CONFIG_010 = ExperimentConfig(episodes=2, d_fronts=(21.5,), speeds=(2.0, 10.0), overrides=PAPER_010)
KALMAN_05 = {"type": "kalman", "sigma_a": 0.5}


@pytest.fixture
def layers():
    with plugin_layers():
        yield


def test_a_small_grid_stores_one_complete_row_per_episode(tmp_path):
    summary = run_experiment(SMALL, tmp_path)
    rows = rows_of(tmp_path)
    assert summary.ran == len(rows) == 2 * 2 * 2 * 3 and summary.failed == 0
    keys = {(r["condition"], r["d_front"], r["speed"], r["replicate"]) for r in rows}
    assert keys == set(tasks(SMALL.resolved()))
    may_be_null = {
        "error",
        "crossing_start_time",
        "accepted_gap",
        "crossing_duration",
        "post_encroachment_time",
        "first_through",
        "extra",
    }
    for row in rows:
        assert row["error"] is None and row["extra"] is None
        for name in set(store.COLUMN_NAMES) - may_be_null:
            assert row[name] is not None, name
        assert row["mpc_infeasible_steps"] >= 0
        assert row["yielded"] in ("pedestrian", "vehicle", "collision", "none")
    assert any(row["crossing_start_time"] is not None for row in rows)
    assert any(row["mpc_infeasible_steps"] > 0 for row in rows if row["condition"] == "mpc")


def test_the_rows_of_the_010_store_are_reproduced_exactly(tmp_path):
    run_experiment(CONFIG_010, tmp_path / "new")
    old = rows_of(old_store(tmp_path / "old"))
    assert len(old) == 12
    new = rows_of(tmp_path / "new")
    added = ("efficiency", "time_over_speed")  # columns 0.1.0 did not have
    assert all(row[name] is None for row in old for name in added)
    assert all(row[name] is not None for row in new for name in added)
    trimmed = [{k: v for k, v in row.items() if k not in added} for row in new]
    expected = [{k: v for k, v in row.items() if k not in added} for row in old]
    # Since 0.2 both engines share numpy's exp and sqrt(dx^2 + dy^2) for distances, which
    # differ from the standard library's exp and hypot in the last bit: every text, flag
    # and count is the same, and every number to 1e-12 (the largest difference is 1.4e-15).
    # The MPC's steps whose unconstrained optimum is feasible take it exactly instead of
    # PIQP's solution to its tolerances: its rows differ by up to 5.5e-9 (1.4e-9 relative).
    assert [set(row) for row in trimmed] == [set(row) for row in expected]
    for got, want in zip(trimmed, expected, strict=True):
        tolerance = 1e-8 if want["condition"] == "mpc" else 1e-12
        for name, value in want.items():
            if isinstance(value, float):
                assert got[name] == pytest.approx(value, rel=tolerance, abs=tolerance), name
            else:
                assert got[name] == value, name


def test_pedestrian_draws_are_common_to_the_conditions(tmp_path):
    run_experiment(SMALL, tmp_path)
    draws = {}
    for row in rows_of(tmp_path):
        key = (row["d_front"], row["speed"], row["replicate"])
        draws.setdefault(key, set()).add((row["gap_threshold"], row["ped_desired_speed"]))
    assert all(len(values) == 1 for values in draws.values())
    assert len({next(iter(v)) for v in draws.values()}) == len(draws)  # but differ across keys


def test_a_layers_settings_reach_it(tmp_path):
    config = ExperimentConfig(
        episodes=2,
        d_fronts=(16.5,),
        speeds=(8.0, 10.0),
        conditions=(
            Condition("kalman", {"vehicle": "mpc", "predictor": "kalman"}),
            Condition("kalman-05", {"vehicle": "mpc", "predictor": KALMAN_05}),
        ),
    )
    run_experiment(config, tmp_path)
    stored = config_of(tmp_path)["conditions"]
    assert stored["kalman-05"]["predictor"] == KALMAN_05
    assert stored["kalman"]["predictor"] == "kalman"
    rows = {}
    for row in rows_of(tmp_path):
        rows.setdefault(row["condition"], []).append(row)
    metrics = ("min_distance", "mean_speed", "max_abs_accel")
    first = [[r[m] for m in metrics] for r in rows["kalman"]]
    second = [[r[m] for m in metrics] for r in rows["kalman-05"]]
    assert first != second


def test_the_layers_extra_metrics_are_stored_as_json(tmp_path, layers):
    config = ExperimentConfig(
        episodes=1,
        d_fronts=(21.5,),
        speeds=(10.0,),
        conditions=(
            Condition("counting", {"vehicle": "mpc", "predictor": "counting"}),
            Condition("mpc", {"vehicle": "mpc"}),
        ),
    )
    run_experiment(config, tmp_path)
    counting, mpc = sorted(rows_of(tmp_path), key=lambda r: r["condition"] != "counting")
    extra = json.loads(counting["extra"])
    assert extra == {
        "predict_calls": extra["predict_calls"],
        "busy": True,
        "mood": "busy",
        "never": None,  # JSON has no infinity
        "speed": 1.5,
    }
    assert extra["predict_calls"] > 20
    assert store.extra_metrics(counting) == extra
    assert counting["speed"] == 10.0  # the key column is not the layer's metric
    assert counting["mpc_infeasible_steps"] == mpc["mpc_infeasible_steps"]  # a fixed column
    assert mpc["extra"] is None and store.extra_metrics(mpc) == {}


def test_layers_that_draw_random_numbers_are_seeded_by_the_episode(tmp_path, layers, monkeypatch):
    # Seeded by the episode, not by a stream of the process: the same rows whatever the
    # order the episodes run in (conditions reversed) and the chunks (resumed midway).
    # (In one process: a plugin registered at run time reaches pool workers only when
    # they are forked, and importing torchrl makes the start method "spawn".)
    monkeypatch.setattr(baseline, "CHUNK", 3)
    noisy = {"vehicle": "vkc", "gap_estimator": {"type": "noisy_gap", "sigma": 2.0}}
    exact = {"vehicle": "vkc", "gap_estimator": {"type": "noisy_gap", "sigma": 0.0}}
    conditions = (Condition("exact", {"vehicle": "vkc"}), Condition("noise-0", exact))
    conditions += (Condition("noisy", noisy),)
    grid = {"episodes": 2, "d_fronts": (16.5, 21.5), "speeds": (2.0,)}
    run_experiment(ExperimentConfig(**grid, conditions=conditions), tmp_path / "one")
    reversed_ = ExperimentConfig(**grid, conditions=conditions[::-1])
    progress = []

    def stop_midway(done, total):
        progress.append(done)
        if done >= 6:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_experiment(reversed_, tmp_path / "two", progress=stop_midway)
    assert run_experiment(reversed_, tmp_path / "two", resume=True).skipped == 6
    rows = rows_of(tmp_path / "one")
    assert rows == rows_of(tmp_path / "two")

    def metrics(name):
        drop = ("condition", "extra")
        return [
            {k: v for k, v in r.items() if k not in drop} for r in rows if r["condition"] == name
        ]

    assert metrics("noise-0") == metrics("exact")
    assert metrics("noisy") != metrics("exact")


def test_results_do_not_depend_on_the_number_of_workers(tmp_path, monkeypatch):
    monkeypatch.setattr(baseline, "CHUNK", 3)  # 8 chunks: both workers get some
    run_experiment(SMALL, tmp_path / "one", workers=1)
    run_experiment(SMALL, tmp_path / "two", workers=2)
    assert rows_of(tmp_path / "one") == rows_of(tmp_path / "two")


def test_ray_backend_gives_the_process_backends_results(tmp_path, monkeypatch):
    pytest.importorskip("ray", reason="the ray extra")
    monkeypatch.setattr(baseline, "CHUNK", 2)
    config = ExperimentConfig(
        episodes=2,
        d_fronts=(16.5,),
        speeds=(2.0, 10.0),
        conditions=(*controller_conditions(["oac"]), Condition("k", {"predictor": KALMAN_05})),
    )
    run_experiment(config, tmp_path / "process", workers=2)
    run_experiment(config, tmp_path / "ray", workers=2, backend="ray")
    assert rows_of(tmp_path / "process") == rows_of(tmp_path / "ray")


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
    kalman = ExperimentConfig(
        episodes=2, d_fronts=(11.5, 21.5), speeds=(2.0, 10.0), layers={"predictor": "kalman"}
    )
    with pytest.raises(ValueError, match=r"condition 'vkc': stored .*'constant_velocity'.*'kalm"):
        run_experiment(kalman, tmp_path, resume=True)
    fewer = ExperimentConfig(
        episodes=2,
        d_fronts=(11.5, 21.5),
        speeds=(2.0, 10.0),
        conditions=controller_conditions(["vkc"]),
    )
    with pytest.raises(
        ValueError, match=r"conditions: stored \['vkc', 'oac', 'mpc'\], requested \['vkc'\]"
    ):
        run_experiment(fewer, tmp_path, resume=True)


def test_an_empty_store_takes_another_configuration_and_the_workers_are_recorded(tmp_path):
    # a run that stored nothing (it failed to start) does not hold its directory
    connection = store.connect(tmp_path)
    store.save_config(connection, ExperimentConfig(episodes=5).resolved().as_dict())
    connection.close()
    run_experiment(SMALL, tmp_path, workers=2)
    connection = store.open_readonly(tmp_path)
    assert store.load_config(connection)["workers"] == 2
    connection.close()
    run_experiment(SMALL, tmp_path, workers=1, resume=True)  # any number goes on with it
    connection = store.open_readonly(tmp_path)
    assert store.load_config(connection)["workers"] == 1
    connection.close()


def test_a_file_where_the_run_directory_goes_is_refused(tmp_path):
    (tmp_path / "f").write_text("")
    for out in (tmp_path / "f", tmp_path / "f" / "run"):
        with pytest.raises(ValueError, match=r"is a file; the run directory must be a directory"):
            run_experiment(SMALL, out)


def test_an_empty_grid_in_an_experiment_file_is_refused(tmp_path):
    path = tmp_path / "e.toml"
    path.write_text("d_fronts = []\n")
    with pytest.raises(ValueError, match=r"d_fronts.*expected at least one number"):
        read_experiment_file(path)


def _edit_stored_config(directory, **values):
    connection = store.connect(directory)
    try:
        if values.get("parameters") is None:
            with connection:
                connection.execute("DELETE FROM config WHERE key = 'parameters'")
            values.pop("parameters", None)
        store.save_config(connection, values)
    finally:
        connection.close()


def test_a_store_whose_preset_meant_other_parameters_is_not_resumed(tmp_path):
    # a store written when 'paper' meant eq. 10 without dt (as 0.2.0's did): the same
    # preset's name and overrides, other parameters
    config = ExperimentConfig(episodes=1, d_fronts=(21.5,), speeds=(10.0,))
    run_experiment(config, tmp_path)
    stored = store.load_config(store.open_readonly(tmp_path))["parameters"]
    assert stored == parameters_record(make_params("paper"))
    _edit_stored_config(tmp_path, parameters={**stored, "integral_includes_dt": False})
    with pytest.raises(ValueError, match="different configuration") as error:
        run_experiment(config, tmp_path, resume=True)
    assert str(error.value).count("stored") == 1  # only the parameter that differs
    assert "integral_includes_dt: stored False, requested True" in str(error.value)
    recorded = store.load_config(store.open_readonly(tmp_path))
    for key in store.RUN_KEYS:  # the runs', not the experiment's
        recorded.pop(key)
    with pytest.raises(ValueError, match="integral_includes_dt: stored False, requested True"):
        ExperimentConfig.from_dict(recorded)  # as a worker reads it
    _edit_stored_config(tmp_path, parameters=None)  # a store written before they were
    with pytest.raises(ValueError, match="parameters: not recorded"):
        run_experiment(config, tmp_path, resume=True)


def test_the_same_experiment_written_two_ways_resumes(tmp_path):
    base = ExperimentConfig(
        episodes=1, d_fronts=(21.5,), speeds=(10.0,), layers={"predictor": KALMAN_05}
    )
    run_experiment(base, tmp_path)
    explicit = ExperimentConfig(
        episodes=1,
        d_fronts=(21.5,),
        speeds=(10.0,),
        conditions=tuple(
            Condition(c, {"vehicle": c, "predictor": KALMAN_05}) for c in ("vkc", "oac", "mpc")
        ),
    )
    assert run_experiment(explicit, tmp_path, resume=True).skipped == 3


def _bytes(directory):
    return (directory / store.DATABASE).read_bytes()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"conditions": (Condition("x", {"predictor": "oracle"}),)}, "'oracle' is not registered"),
        ({"layers": {"predictor": {"type": "kalman", "sigma": 1}}}, r"unknown setting\(s\)"),
        ({"layers": {"predictor": {"type": "kalman", "sigma_a": 0.0}}}, "sigma_a"),
        ({"conditions": controller_conditions(["vkc", "unbuildable"])}, "could not be built"),
        ({"episodes": 3}, "different configuration"),
        ({"overrides": {"d_safe": 2.5}}, "different configuration"),
        ({"speeds": (99.0,)}, "speeds"),
    ],
)
def test_bad_input_leaves_the_store_untouched(tmp_path, layers, change, message):
    config = ExperimentConfig(
        episodes=1,
        d_fronts=(21.5,),
        speeds=(10.0,),
        conditions=controller_conditions(["vkc", "exploding"]),
    )
    assert run_experiment(config, tmp_path / "run").failed_in_store == 1
    before = _bytes(tmp_path / "run")
    bad = ExperimentConfig(**{**vars(config), **change})
    for retry_failed in (False, True):  # not even the failed episodes are deleted
        with pytest.raises(ValueError, match=message):
            run_experiment(bad, tmp_path / "run", resume=True, retry_failed=retry_failed)
        assert _bytes(tmp_path / "run") == before
    assert sorted(os.listdir(tmp_path / "run")) == [store.DATABASE]


def test_a_010_store_is_not_resumed_and_stays_as_it_is(tmp_path):
    directory = old_store(tmp_path / "old")
    before = _bytes(directory)
    for resume in (False, True):
        with pytest.raises(ValueError) as error:
            run_experiment(CONFIG_010, directory, resume=resume, retry_failed=resume)
        message = str(error.value)
        assert "written by vpi_marl 0.1.0" in message
        assert f"vpi-marl report {directory}" in message and "new directory (--out)" in message
    with pytest.raises(ValueError, match=r"written by vpi_marl 0\.1\.0"):
        store.connect(directory)
    assert _bytes(directory) == before
    assert sorted(os.listdir(directory)) == [store.DATABASE]


KILLED_RUN = """
import sys
from vpi_marl.experiments.baseline import run_experiment
from vpi_marl.experiments.config import ExperimentConfig, controller_conditions
config = ExperimentConfig(episodes=6, conditions=controller_conditions(["vkc", "oac"]))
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
                if count_rows(killed) >= 120:
                    break
            except Exception:  # the table is not there yet
                continue
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    partial = len(rows_of(killed))
    config = ExperimentConfig(episodes=6, conditions=controller_conditions(["vkc", "oac"]))
    summary = run_experiment(config, killed, resume=True)
    assert 0 < partial < 360 and summary.skipped == partial
    run_experiment(config, clean)
    assert rows_of(killed) == rows_of(clean)  # same episodes, none lost or duplicated


def test_a_failing_episode_is_recorded_and_the_run_goes_on(tmp_path, monkeypatch):
    config = ExperimentConfig(
        episodes=1,
        d_fronts=(21.5,),
        speeds=(8.0,),
        conditions=controller_conditions(["vkc", "exploding"]),
    )
    with plugin_layers():
        summary = run_experiment(config, tmp_path)
    rows = {row["condition"]: row for row in rows_of(tmp_path)}
    assert summary.failed == summary.failed_in_store == 1 and summary.ran == 2
    error = rows["exploding"]["error"]
    assert error.startswith(
        "vehicle 'exploding' (distribution '<runtime>') raised RuntimeError: boom"
    )
    assert "helpers.py" in error  # where it was raised
    assert rows["vkc"]["error"] is None
    # Resuming alone keeps the failure (and says so); --retry-failed runs it again.
    monkeypatch.setattr(ExplodingController, "command", lambda self, percept: 0.0)
    monkeypatch.setattr(baseline, "_simulations", {})  # as a new process would start
    with plugin_layers():
        again = run_experiment(config, tmp_path, resume=True)
        assert (again.ran, again.failed_in_store) == (0, 1)
        retried = run_experiment(config, tmp_path, resume=True, retry_failed=True)
        assert (retried.ran, retried.failed, retried.failed_in_store) == (1, 0, 0)


def test_a_prediction_of_the_wrong_shape_is_stored_as_the_predictors_failure(tmp_path):
    conditions = (Condition("short", {"vehicle": "oac", "predictor": "short"}),)
    config = ExperimentConfig(episodes=1, d_fronts=(21.5,), speeds=(8.0,), conditions=conditions)
    with plugin_layers():
        summary = run_experiment(config, tmp_path)
    (row,) = rows_of(tmp_path)
    assert summary.failed == 1
    assert row["error"].startswith(
        "predictor 'short' (distribution '<runtime>') raised ValueError: predictor 'short' "
        "returned a float64 array of shape (14, 4)"
    )


def test_invalid_runner_arguments_are_rejected(tmp_path):
    with pytest.raises(ValueError, match="backend = 'slurm'"):
        run_experiment(SMALL, tmp_path / "a", backend="slurm")
    with pytest.raises(ValueError, match="workers = 0"):
        run_experiment(SMALL, tmp_path / "a", workers=0)
    assert not (tmp_path / "a").exists()


class _Braking:
    """A vehicle controller that always brakes as hard as it can."""

    def __init__(self, params):
        self.u_min = params.u_min

    def reset(self, percept):
        pass

    def command(self, percept):
        return self.u_min


def test_a_layer_registered_again_is_the_one_the_next_run_uses(tmp_path):
    import types

    from vpi_marl import hookimpl, plugins
    from vpi_marl.layers.controllers import VelocityKeepingControl

    def run_with(factory, out):
        @hookimpl
        def register_vehicle_controllers(register):
            register("test_swapped", factory)

        name = plugins.register_plugin(
            types.SimpleNamespace(register_vehicle_controllers=register_vehicle_controllers),
            name="swapped",
        )
        try:
            config = ExperimentConfig(
                episodes=1,
                d_fronts=(36.5,),
                speeds=(10.0,),
                conditions=controller_conditions(["test_swapped"]),
            )
            run_experiment(config, out)
        finally:
            plugins.unregister_plugin(name)
        return rows_of(out)[0]

    keeping = run_with(VelocityKeepingControl, tmp_path / "a")
    braking = run_with(_Braking, tmp_path / "b")  # same name, same process: rebuilt
    assert keeping["mean_speed"] > 9.0 > 2.0 > braking["mean_speed"]
    assert len(baseline._simulations) == 1  # only the last run's simulations are kept


def test_a_missing_ray_is_refused_before_the_store_is_made(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    config = ExperimentConfig(episodes=1, d_fronts=(21.5,), speeds=(8.0,))
    with pytest.raises(ValueError, match=r"backend = 'ray' needs Ray: pip install"):
        run_experiment(config, tmp_path / "out", backend="ray")
    assert not (tmp_path / "out").exists()
