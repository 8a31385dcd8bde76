"""``vpi-marl report``: a stored run's report rebuilt, stores of 0.1.0 included."""

from tests.experiments.helpers import old_store
from vpi_marl.cli import main
from vpi_marl.experiments import store


def test_report_reads_a_010_store_and_leaves_it_as_it_is(tmp_path, capsys):
    directory = old_store(tmp_path / "old")
    before = (directory / store.DATABASE).read_bytes()
    assert main(["report", str(directory), "--compare", str(directory)]) == 0
    assert "7 figures" in capsys.readouterr().out
    assert (directory / store.DATABASE).read_bytes() == before
    text = (directory / "report.md").read_text()
    assert "## The paper's findings" in text and "Written by vpi_marl 0.1.0" in text
    assert f"## Compared with {directory} (paper)" in text
    assert "The verdicts agree on all 12 rows." in text  # a run compared with itself
    assert (directory / "results.csv").read_text().splitlines()[0].startswith("condition,")


def test_report_of_a_directory_without_results_exits_2(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nothing")]) == 2
    assert "holds no results (results.sqlite not found)" in capsys.readouterr().err
    assert not (tmp_path / "nothing").exists()
