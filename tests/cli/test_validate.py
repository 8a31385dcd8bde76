"""``vpi-marl validate``: a run end to end on a simulated clone, and its bad input."""

import pytest

from vpi_marl import simulated_tracks
from vpi_marl.cli import main
from vpi_marl.cli import validate as validate_command


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    directory = tmp_path_factory.mktemp("clone")
    tracks = simulated_tracks.simulate(
        episodes=12, seed=5, vehicle_speeds=[2.0, 4.0], time_limit=30.0
    )
    simulated_tracks.write(directory, tracks)
    return directory


def test_validate_writes_the_report_and_prints_a_summary(clone, tmp_path, capsys):
    out = tmp_path / "out"
    assert (
        main(
            [
                "validate",
                "--dataset",
                "dut",
                str(clone),
                "--out",
                str(out),
                "--episodes",
                "12",
                "--seed",
                "2",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert printed.startswith("dut (12 pedestrian tracks, ")
    assert "walking speed (each track's median, tracks >= 2 s): data " in printed
    assert f"report: {out / 'validation.md'}; 9 figures" in printed
    assert "vs the model (paper)" in (out / "validation.md").read_text()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--episodes", "0"], "vpi-marl: error: episodes = 0: expected an integer >= 1"),
        (["--seed", "-1"], "vpi-marl: error: seed = -1: expected an integer >= 0"),
        (["--dataset", "citr"], "no clip of the scenes ['vci_lat_bi', 'vci_lat_uni']"),
    ],
)
def test_bad_values_exit_2_with_the_parameter_named(clone, tmp_path, capsys, args, message):
    base = ["validate", "--dataset", "dut", str(clone), "--out", str(tmp_path)]
    assert main([*base, *args]) == 2
    assert message in capsys.readouterr().err


def test_a_wrong_path_and_an_unknown_dataset_exit_2(tmp_path, capsys):
    assert main(["validate", "--dataset", "dut", str(tmp_path / "nowhere")]) == 2
    assert f"path = '{tmp_path / 'nowhere'}': no such directory" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["validate", "--dataset", "ind", str(tmp_path)])
    assert exit_info.value.code == 2
    assert "argument --dataset: invalid choice: 'ind'" in capsys.readouterr().err


def test_an_out_that_is_a_file_exits_2_before_the_simulation(clone, tmp_path, capsys, monkeypatch):
    file = tmp_path / "report.md"
    file.write_text("mine")

    def no_simulation(*args, **kwargs):
        raise AssertionError("validate ran before --out was checked")

    monkeypatch.setattr(validate_command, "validate", no_simulation)
    assert main(["validate", "--dataset", "dut", str(clone), "--out", str(file)]) == 2
    err = capsys.readouterr().err
    assert f"--out '{file}': '{file}' is a file; expected a directory" in err
    assert file.read_text() == "mine"
