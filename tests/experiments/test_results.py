"""From a store to its exports, figures and report: new runs, and stores of 0.1.0."""

import csv
import os
import re

import pytest

from tests.experiments.helpers import old_store, plugin_layers
from vpi_marl.experiments import store
from vpi_marl.experiments.baseline import run_experiment
from vpi_marl.experiments.config import Condition, ExperimentConfig
from vpi_marl.experiments.results import build_outputs


def test_the_report_of_a_010_store_reads_it_and_leaves_it_as_it_is(tmp_path):
    directory = old_store(tmp_path / "old")
    before = (directory / store.DATABASE).read_bytes()
    outputs = build_outputs(directory)
    assert (directory / store.DATABASE).read_bytes() == before
    assert not [name for name in os.listdir(directory) if name.startswith(store.DATABASE + "-")]
    text = outputs["report"].read_text()
    assert "Written by vpi_marl 0.1.0" in text
    assert "Episodes stored: 12 (12 completed, 0 failed)" in text
    assert "(of 12 rows)" in text  # the verdict table: the example and one d_front,0
    assert "| claim | 21.5 m |" in text
    assert re.search(r"\| example \| switch to crossing \d+\.\d\d s \(one episode\) \|", text)
    names = sorted(path.name for path in outputs["figures"])
    assert "qualitative_paper_mpc_scene.png" in names and len(names) == 1 + 2 * 3
    exported = list(csv.DictReader(open(outputs["csv"])))
    assert {r["condition"] for r in exported} == {"vkc", "oac", "mpc"}
    assert {r["extra"] for r in exported} == {""}


def test_the_report_shows_each_conditions_layers_extra_metrics_and_failures(tmp_path):
    config = ExperimentConfig(
        episodes=2,
        d_fronts=(21.5,),
        speeds=(10.0,),
        conditions=(
            Condition("counting", {"vehicle": "oac", "predictor": "counting"}),
            Condition(
                "mpc-kalman", {"vehicle": "mpc", "predictor": {"type": "kalman", "sigma_a": 0.5}}
            ),
            Condition("exploding", {"vehicle": "exploding"}),
        ),
    )
    with plugin_layers():
        run_experiment(config, tmp_path)
        outputs = build_outputs(tmp_path, {"workers": 1})
    text = outputs["report"].read_text()
    assert "| `workers` | 1 |" in text
    assert (
        "| mpc-kalman | time_gap | social_force | point_mass | kalman(sigma_a=0.5) | mpc |" in text
    )
    assert "| counting | `predict_calls` |" in text
    assert "| counting | `mood` | - | - | 0 | 2 |" in text
    assert "| counting | `never` | - | - | 0 | 2 | - |" in text
    raised = "vehicle 'exploding' (distribution '<runtime>') raised RuntimeError: boom (at "
    assert f"- 2 x `{raised}" in text
    assert f"### Figures that could not be drawn\n\n- exploding: {raised}" in text
    names = {path.name for path in outputs["figures"]}
    assert "qualitative_paper_mpc-kalman_evolution.png" in names
    assert "qualitative_paper_counting_scene.png" in names
    assert not any("exploding" in name for name in names)
    header = next(csv.reader(open(outputs["csv"])))
    assert header == list(store.COLUMN_NAMES)
    assert os.listdir(tmp_path / "figures")


def test_the_report_compares_with_another_run(tmp_path):
    config = ExperimentConfig(episodes=1, d_fronts=(21.5,), speeds=(2.0, 10.0))
    run_experiment(config, tmp_path / "paper")
    old = old_store(tmp_path / "old")
    text = build_outputs(tmp_path / "paper", compare=old)["report"].read_text()
    assert f"## Compared with {old} (paper)" in text
    compared = text.split("## Compared")[1]
    said = re.search(
        r"The verdicts (?:agree on all 12 rows\.|differ on (\d+) of 12 rows:)", compared
    )
    assert said is not None
    # the table lists as many rows as the sentence counts; the example episode is the
    # same (both presets paper, neither store recording other parameters): only grid
    # rows can differ
    differing = re.findall(r"^\| (\d+)\. [^|]+ \| ([^|]+) \|", compared, re.MULTILINE)
    assert len(differing) == int(said.group(1) or 0)
    assert all(int(number) > 2 for number, _ in differing)


def test_a_directory_without_results_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="holds no results"):
        build_outputs(tmp_path / "nothing")
    store.connect(tmp_path / "empty").close()
    with pytest.raises(ValueError, match="holds no episodes yet"):
        build_outputs(tmp_path / "empty")
