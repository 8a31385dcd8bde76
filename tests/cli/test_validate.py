"""``vpi-marl validate``: a run end to end on a simulated clone, and its bad input."""

import pytest

from vpi_marl import simulated_tracks
from vpi_marl.cli import main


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
        (["--episodes", "0"], "vpi-marl: error: --episodes 0: expected an integer >= 1"),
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
