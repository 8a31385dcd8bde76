"""``vpi-marl calibrate``: the estimates printed, the preset file written, every bad input."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.test_calibration import FPS, _cart_clips, _free_walkers
from vpi_marl.cli import calibrate as calibrate_command
from vpi_marl.cli import main
from vpi_marl.params import make_params
from vpi_marl.vci import PEDESTRIAN_SUFFIX, Track, write_clip


@pytest.fixture(scope="module")
def citr_clone(tmp_path_factory):
    """A CITR-like clone: free walkers and clips with the cart (tests/test_calibration.py)."""
    root = tmp_path_factory.mktemp("citr")
    rng = np.random.default_rng(4)
    _free_walkers(root, rng, n=20)
    _cart_clips(root, rng, clips=2, per_clip=3)
    return root


def _calibrate(clone, out, *extra):
    argv = ["calibrate", "--dataset", "citr", str(clone), "--out", str(out), "--fps", str(FPS)]
    return main([*argv, "--resamples", "2", *extra])


def test_calibrate_prints_the_estimates_and_writes_a_preset_file(citr_clone, tmp_path, capsys):
    out = tmp_path / "mine.toml"
    with pytest.warns(UserWarning) as warned:
        assert _calibrate(citr_clone, out, "--seed", "5", "--base", "reference") == 0
    captured = capsys.readouterr()
    rows = {line.split()[0]: line.split() for line in captured.out.splitlines() if line}
    for name in ("ped_speed_mean", "ped_speed_std", "repulsion_strength", "repulsion_decay"):
        assert rows[name][2] != "-" and rows[name][3] != "-"  # an estimate and its error
    assert rows["repulsion_strength"][4:7] == ["6", "pedestrians", "in"]
    assert rows["gap_mean"][2:4] == ["-", "-"]
    messages = [str(w.message) for w in warned]
    assert [m.split(" (")[0] for m in messages] == [
        "gap_mean not estimated",
        "gap_std not estimated",
    ]
    assert messages[0].startswith("gap_mean not estimated (the base's 4.0 is kept): the citr")
    assert f"wrote {out}" in captured.out
    params = make_params(out)
    assert params.ped_speed_mean == pytest.approx(
        float(rows["ped_speed_mean"][2]), abs=0.0051
    )  # printed to 2 decimals
    assert params.gap_mean == make_params("reference").gap_mean  # the base's, kept
    text = out.read_text()
    assert 'base = "reference"' in text
    assert "# gap_mean: not estimated (the base's 4.0 is kept): the citr dataset" in text
    # the same seed, the same file; the file works as --preset
    again = tmp_path / "again.toml"
    with pytest.warns(UserWarning):
        assert _calibrate(citr_clone, again, "--seed", "5", "--base", "reference") == 0
    assert again.read_text().replace(str(again), "") == text.replace(str(out), "")
    capsys.readouterr()
    assert main(["params", "--preset", str(out)]) == 0
    assert f"{params.repulsion_decay:.2f}" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            {"path": "missing"},
            "path = '{root}/missing': no such directory (a clone of the citr dataset)",
        ),
        ({"out": "nowhere/mine.toml"}, "--out '{root}/nowhere/mine.toml': no such directory"),
        ({"out": "mine.json"}, "--out '{root}/mine.json': a preset file's name must end in .toml"),
        (
            {"extra": ["--base", "table1"]},
            "--base 'table1': base = 'table1': expected one of ['paper', 'reference'] or a "
            "preset file (.toml)",
        ),
        (
            {"extra": ["--fit", "gap_threshold"]},
            "--fit gap_threshold (gap_mean, gap_std): the citr dataset has no everyday crosswalk",
        ),
        ({"out": ".toml"}, "--out '{root}/.toml': a preset file's name must end in .toml (after"),
        ({"extra": ["--resamples", "-1"]}, "--resamples -1: expected 0 (no standard errors"),
        ({"extra": ["--resamples", "1"]}, "--resamples 1: expected 0 (no standard errors"),
        ({"extra": ["--seed", "-1"]}, "seed = -1: expected an integer >= 0"),
    ],
)
def test_bad_input_is_an_error_naming_it_and_writes_nothing(
    citr_clone, tmp_path, capsys, change, message
):
    clone = tmp_path / change["path"] if "path" in change else citr_clone
    out = tmp_path / change.get("out", "mine.toml")
    assert _calibrate(clone, out, *change.get("extra", [])) == 2
    assert message.format(root=tmp_path) in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # nothing written, not even in part


def test_an_out_that_is_a_directory_is_named_before_the_fit(
    citr_clone, tmp_path, capsys, monkeypatch
):
    out = tmp_path / "mine.toml"
    out.mkdir()

    def no_fit(*args, **kwargs):
        raise AssertionError("the fit ran before --out was checked")

    monkeypatch.setattr(calibrate_command, "calibrate", no_fit)
    assert _calibrate(citr_clone, out) == 2
    assert f"--out '{out}': a directory; expected a preset file" in capsys.readouterr().err
    assert list(out.iterdir()) == []


def test_the_file_names_the_whole_command_and_replaces_no_other_temporary(
    citr_clone, tmp_path, capsys
):
    directory = tmp_path / "a dir"
    directory.mkdir()
    (directory / ".mine.toml.partial").mkdir()  # another run's name: left alone
    out = directory / "mine.toml"
    assert _calibrate(citr_clone, out, "--fit", "walking_speed", "--seed", "3") == 0
    header = out.read_text().splitlines()[0]
    assert header == (
        f"# vpi-marl calibrate --dataset citr {citr_clone} --out '{out}' --base paper "
        f"--seed 3 --resamples 2 --fit walking_speed --fps {FPS!r}"
    )
    assert sorted(p.name for p in directory.iterdir()) == [".mine.toml.partial", "mine.toml"]


def test_a_failed_write_names_out_and_leaves_no_temporary(
    citr_clone, tmp_path, capsys, monkeypatch
):
    def refuse(self, target):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "replace", refuse)
    out = tmp_path / "mine.toml"
    assert _calibrate(citr_clone, out, "--fit", "walking_speed") == 2
    assert f"--out '{out}': path = '{out}': cannot write it: Permission denied" in (
        capsys.readouterr().err
    )
    assert list(tmp_path.iterdir()) == []


def test_a_clip_without_its_pedestrian_file_is_reported(citr_clone, tmp_path, capsys):
    clone = tmp_path / "clone"
    shutil.copytree(citr_clone, clone)
    written = write_clip(
        clone,
        "vci_front/front_99",
        [Track(1, np.arange(30), np.ones((30, 4)))],
        [Track(1, np.arange(30), np.zeros((30, 4)))],
    )
    next(f for f in written if f.name.endswith(PEDESTRIAN_SUFFIX)).unlink()
    assert _calibrate(clone, tmp_path / "mine.toml", "--fit", "walking_speed") == 0
    assert "vci_front/front_99_traj_ped_filtered.csv (its clip's pedestrians are not" in (
        capsys.readouterr().out
    )


def test_a_fit_the_dataset_cannot_make_is_an_error_when_asked_for(tmp_path, capsys):
    clone = tmp_path / "dut"
    write_clip(clone, "intersection_01", [Track(1, np.arange(40), np.ones((40, 4)))])
    out = tmp_path / "mine.toml"
    argv = ["calibrate", "--dataset", "dut", str(clone), "--out", str(out), "--fit", "repulsion"]
    assert main(argv) == 2
    assert (
        "--fit repulsion (repulsion_strength, repulsion_decay): the repulsion is fitted to "
        "CITR's clips with the cart"
    ) in capsys.readouterr().err
    # nothing at all to estimate: 1 track, no gaps
    assert main(argv[:-2]) == 2
    assert "dataset 'dut': no parameter can be estimated" in capsys.readouterr().err
    assert not out.exists()


def test_an_unknown_dataset_is_a_usage_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["calibrate", "--dataset", "ngsim", str(tmp_path), "--out", "x.toml"])
    assert exit_info.value.code == 2
    assert "argument --dataset: invalid choice: 'ngsim'" in capsys.readouterr().err
