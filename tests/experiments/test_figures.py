"""The figures: the quantitative grid per d_front,0 and each condition's example episode."""

import time

import numpy as np
import pytest

from tests.experiments.report.rows import row as store_row
from vpi_marl import run_episode
from vpi_marl.experiments.figures import (
    qualitative_figure_names,
    qualitative_figures,
    quantitative_figure_name,
    quantitative_figures,
    simulate_qualitative,
)
from vpi_marl.params import make_params
from vpi_marl.scenario import QUALITATIVE_SCENARIO

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def row(condition, d_front, speed, replicate, **overrides):
    """A store row whose draws and metrics vary with the replicate (points to plot)."""
    varied = {
        "gap_threshold": 2.0 + 0.7 * replicate,
        "ped_desired_speed": 1.3 + 0.05 * replicate,
        "min_distance": 1.1 + 0.3 * replicate,
        "mean_speed": 0.9 * speed,
        "max_abs_accel": {"vkc": 0.4, "oac": 5.0, "mpc": 2.0}.get(condition, 1.0),
        "yielded": "pedestrian" if replicate % 2 else "vehicle",
    }
    return store_row(condition, d_front, speed, replicate, **{**varied, **overrides})


def tiny_table():
    rows = [
        row(c, d, s, r)
        for d in (21.5, 16.5)
        for s in (2.0, 10.0)
        for c in ("vkc", "oac", "mpc")
        for r in range(3)
    ]
    rows.append(row("vkc", 21.5, 10.0, 3, collided=1, yielded="collision", min_distance=0.0))
    rows.append(row("oac", 21.5, 2.0, 4, gap_threshold=None))  # not plotted
    rows.append(row("mpc", 21.5, 2.0, 5, min_distance=float("inf")))  # not plotted
    rows.append(row("mpc", 21.5, 10.0, 6, error="RuntimeError: boom", min_distance=None))
    rows.append(row("mpc", 36.5, 10.0, 0, error="RuntimeError: boom"))  # only failures
    return rows


def assert_png(path):
    assert path.is_file()
    assert path.stat().st_size > 1000
    assert path.read_bytes()[:8] == PNG_MAGIC


def test_quantitative_figures_one_per_d_front_with_episodes(tmp_path):
    paths = quantitative_figures(tiny_table(), tmp_path / "figures")
    assert [p.name for p in paths] == [
        quantitative_figure_name(16.5),
        quantitative_figure_name(21.5),
    ]
    assert paths[0].name == "quantitative_dfront_16.5.png"
    for path in paths:
        assert path.parent == tmp_path / "figures"
        assert_png(path)


def test_quantitative_figures_handle_a_single_speed_and_condition(tmp_path):
    (path,) = quantitative_figures([row("mpc", 11.5, 6.0, 0)], tmp_path)
    assert path.name == "quantitative_dfront_11.5.png"
    assert_png(path)


def test_quantitative_figures_take_any_condition_in_the_runs_order(tmp_path):
    rows = [row(c, 21.5, 10.0, r) for c in ("mpc-kalman", "oac") for r in range(3)]
    (path,) = quantitative_figures(rows, tmp_path, ["mpc-kalman", "oac"])
    assert_png(path)


def test_quantitative_figures_of_nothing_are_nothing(tmp_path):
    assert quantitative_figures([], tmp_path) == []
    assert quantitative_figures([row("vkc", 21.5, 2.0, 0, error="x")], tmp_path) == []
    assert list(tmp_path.iterdir()) == []


def test_the_qualitative_episode_is_the_run_episode_one():
    episode = simulate_qualitative("paper", {"vehicle": "mpc"})
    reference = run_episode("paper", vehicle="mpc", options=QUALITATIVE_SCENARIO, record=True)
    assert episode.trajectory == reference.trajectory
    assert episode.metrics == reference.metrics
    assert episode.layers["vehicle"] == "mpc" and episode.layers["pedestrian"] == "social_force"
    assert [s.t for s in episode.snapshots] == pytest.approx([0.0, 1.0, 2.0, 3.0, 4.5, 6.0])
    assert episode.snapshots[0].ped_state == "approach"
    for snapshot in episode.snapshots:
        assert snapshot.frame.dtype == np.uint8 and snapshot.frame.ndim == 3
        assert snapshot.prediction.shape == (episode.params.prediction_steps, 4)


def test_snapshots_after_the_end_are_dropped_and_a_collision_is_shown():
    # A pedestrian that accepts any gap walks into VKC at 10 m/s (collision at 1.9 s).
    options = {"d_front": 16.5, "vehicle_speed": 10.0, "gap_threshold": 0.0}
    episode = simulate_qualitative(
        "paper",
        {"vehicle": "vkc"},
        {**options, "ped_desired_speed": 1.4},
        snapshot_times=(0.5, 5.0, 99.0),
    )
    assert episode.metrics["collided"]
    end = episode.trajectory[-1]["t"]
    assert end < 5.0
    assert [s.t for s in episode.snapshots] == pytest.approx([0.5, end])
    assert episode.snapshots[-1].ped_state == "cross"


def test_qualitative_figures_of_a_collision_episode(tmp_path):
    options = {"d_front": 16.5, "vehicle_speed": 10.0, "gap_threshold": 0.0}
    paths = qualitative_figures(
        "reference", "vkc", tmp_path, {"vehicle": "vkc"}, {**options, "ped_desired_speed": 1.4}
    )
    assert [p.name for p in paths] == list(qualitative_figure_names("reference", "vkc"))
    for path in paths:
        assert_png(path)


def test_qualitative_figures_are_written_fast(tmp_path):
    start = time.perf_counter()
    paths = qualitative_figures("paper", "mpc", tmp_path, {"vehicle": "mpc"})
    elapsed = time.perf_counter() - start
    assert [p.name for p in paths] == list(qualitative_figure_names("paper", "mpc"))
    assert [p.name for p in paths] == [
        "qualitative_paper_mpc_scene.png",
        "qualitative_paper_mpc_evolution.png",
    ]
    for path in paths:
        assert_png(path)
    assert elapsed < 10.0  # about 1 s; generous for a loaded machine


def test_a_conditions_layers_and_the_runs_overrides_make_its_episode(tmp_path):
    layers = {"vehicle": "mpc", "predictor": {"type": "kalman", "sigma_a": 0.5}}
    kalman = simulate_qualitative("paper", layers)
    assert kalman.layers["predictor"] == "kalman(sigma_a=0.5)"
    assert kalman.trajectory != simulate_qualitative("paper", {"vehicle": "mpc"}).trajectory
    short = simulate_qualitative(make_params("paper", time_limit=2.0), layers)
    assert len(short.trajectory) == 20
    paths = qualitative_figures(
        "paper", "mpc-kalman", tmp_path, layers, overrides={"time_limit": 2}
    )
    assert [p.name for p in paths] == [
        "qualitative_paper_mpc-kalman_scene.png",
        "qualitative_paper_mpc-kalman_evolution.png",
    ]


def test_qualitative_figures_reject_a_layer_that_takes_actions(tmp_path):
    with pytest.raises(ValueError, match="RL actions"):
        qualitative_figures("paper", "learned", tmp_path, {"vehicle": "learned"})
