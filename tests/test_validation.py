"""The model against a dataset, on simulated "datasets" written in the VCI layout."""

import shutil
import subprocess

import numpy as np
import pytest
from scipy.stats import ks_2samp

from vpi_marl import simulated_tracks, validation


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    """A DUT-like clone of 40 simulated episodes of the paper preset at 2 and 4 m/s."""
    directory = tmp_path_factory.mktemp("clone")
    tracks = simulated_tracks.simulate(
        episodes=40, seed=11, vehicle_speeds=[2.0, 4.0], time_limit=30.0
    )
    simulated_tracks.write(directory, tracks)
    return directory


def test_ks_distance_is_scipys_statistic():
    rng = np.random.default_rng(0)
    for n, m, shift in ((30, 50, 0.0), (200, 7, 0.5), (10, 10, 3.0)):
        a, b = rng.normal(size=n), rng.normal(shift, size=m)
        assert validation.ks_distance(a, b) == pytest.approx(ks_2samp(a, b).statistic)
    ties = np.array([0.0, 0.0, 0.0, 1.0])
    assert validation.ks_distance(ties, np.array([0.0, 1.0])) == pytest.approx(0.25)


def test_describe_gives_the_quantiles_and_none_when_empty():
    stats = validation.describe(np.arange(11.0))
    assert stats == {
        "n": 11,
        "mean": 5.0,
        "q10": 1.0,
        "q25": 2.5,
        "q50": 5.0,
        "q75": 7.5,
        "q90": 9.0,
    }
    assert validation.describe(np.zeros(0))["mean"] is None


def test_the_same_preset_is_closer_to_its_own_data_than_a_slower_one(clone, tmp_path):
    same = validation.validate("dut", clone, episodes=40, seed=12)
    slow_file = tmp_path / "slow.toml"
    slow_file.write_text('base = "paper"\n[parameters]\nped_speed_mean = 0.9\n')
    slow = validation.validate("dut", clone, preset=str(slow_file), episodes=40, seed=12)
    real, sim = validation.sides(same, "walking_speed")
    assert len(real) == len(sim) == 40
    ks_same = validation.ks_distance(real, sim)
    ks_slow = validation.ks_distance(*validation.sides(slow, "walking_speed"))
    assert ks_same < 0.3 < ks_slow
    # the data's vehicles drive at 2 and 4 m/s: the simulation draws from what it measures
    assert set(np.round(same.simulated.values["vehicle_speed"], 6)) <= {2.0, 4.0}
    assert same.real.crossing > 30 and same.real.skipped == ()


def test_the_report_has_the_table_the_figures_and_the_datas_commit(clone, tmp_path):
    repository = tmp_path / "repository"  # the shared clone stays no git clone
    shutil.copytree(clone, repository)
    git = ["git", "-C", str(repository), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "data"], check=True)
    commit = subprocess.run(
        [*git, "rev-parse", "--short", "HEAD"], check=True, capture_output=True, text=True
    ).stdout.strip()
    result = validation.validate("dut", repository, episodes=20, seed=1)
    files = validation.write_report(result, tmp_path / "out")
    text = files[0].read_text()
    assert f"git commit `{commit}`" in text
    assert not (clone / ".git").exists()
    assert "| " + " | ".join(validation.COMPARISON_HEADERS) + " |" in text
    for key, title, _ in validation.STATISTICS:
        assert f"| {title} |" in text
        assert (tmp_path / "out" / f"{key}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"![{key}.png]({key}.png)" in text
    assert "only 2, 4 m/s: the model is not checked at 6, 8, 10 m/s" in text


def test_a_grid_speed_is_covered_only_within_the_datas_range_of_speeds():
    grid = (2.0, 4.0, 6.0, 8.0, 10.0)
    assert validation.covered_speeds(grid, np.array([5.0, 7.5, 9.0])) == [6.0, 8.0]
    assert validation.covered_speeds(grid, np.array([1.1, 4.5])) == [2.0, 4.0]
    assert validation.covered_speeds(grid, np.array([4.0])) == [4.0]
    assert validation.covered_speeds(grid, np.array([4.5, 5.5])) == []
    assert validation.covered_speeds(grid, np.zeros(0)) == []


def test_a_statistic_with_too_few_values_is_not_compared(tmp_path):
    tracks = simulated_tracks.simulate(episodes=3, seed=2, vehicle_speeds=[4.0], time_limit=30.0)
    simulated_tracks.write(tmp_path / "clone", tracks)
    result = validation.validate("dut", tmp_path / "clone", episodes=10, seed=3)
    rows = {row[0]: row for row in validation.comparison_rows(result)}
    walking = rows["walking speed (each track's median, tracks >= 2 s)"]
    assert walking[2:4] == [3, 10] and walking[-1] is None
    assert any(
        "walking speed" in note and "the data cannot measure it" in note for note in result.notes
    )
    text = validation.write_report(result, tmp_path / "out")[0].read_text()
    assert "not a git clone" in text
    assert "KS distance -: fewer than 5 values on a side" in text


def test_bad_input_is_named(clone, tmp_path):
    with pytest.raises(ValueError, match=r"dataset = 'ind': expected one of \['citr', 'dut'\]"):
        validation.validate("ind", clone)
    with pytest.raises(ValueError, match=r"episodes = 0: expected an integer >= 1"):
        validation.validate("dut", clone, episodes=0)
    with pytest.raises(ValueError, match=r"seed = -1: expected an integer >= 0"):
        validation.validate("dut", clone, seed=-1)
    with pytest.raises(ValueError, match=r"no such directory"):
        validation.validate("dut", tmp_path / "nowhere")
    with pytest.raises(ValueError, match=r"no clip of the scenes \['vci_lat_bi', 'vci_lat_uni'\]"):
        validation.validate("citr", clone)
    with pytest.raises(ValueError, match=r"preset = 'nope'"):
        validation.validate("dut", clone, preset="nope")


def test_an_out_that_is_a_file_is_named_and_nothing_is_written(tmp_path):
    assert validation.out_problem(tmp_path / "new" / "dir") is None
    assert validation.out_problem(tmp_path) is None
    file = tmp_path / "report"
    file.write_text("mine")
    assert validation.out_problem(file) == f"{str(file)!r} is a file; " + (
        "expected a directory (existing or not) to write in"
    )
    assert str(file) in validation.out_problem(file / "below")
    with pytest.raises(ValueError, match=r"out = .*report': .* is a file"):
        validation.write_report(None, file)  # type: ignore[arg-type]
    assert file.read_text() == "mine"
