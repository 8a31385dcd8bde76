"""``vpi-marl ncap``: the grid for a vehicle, its outputs and its errors."""

from __future__ import annotations

import csv

import pytest

from vpi_marl import ncap
from vpi_marl.cli import main


def test_ncap_writes_the_table_the_report_and_a_chart_per_test(capsys, tmp_path):
    out = tmp_path / "ncap"
    argv = ["ncap", "--vehicle", "vkc", "--tests", "CPNA-25,CPLA-50", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "vehicle vkc, Euro NCAP AEB/LSS VRU Systems test protocol v4.5.1" in printed
    assert "20 test points" in printed and "score over the tests: 0.00" in printed
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert [(r["test"], float(r["speed_kmh"])) for r in rows[:2]] == [
        ("CPNA-25", 10.0),
        ("CPNA-25", 15.0),
    ]
    assert len(rows) == 20 and {r["colour"] for r in rows} == {"red"}
    expected = ncap.run_tests(ncap.tests_of("v4.5.1", "CPNA-25,CPLA-50"), layers={"vehicle": "vkc"})
    assert [float(r["impact_speed_kmh"]) for r in rows] == pytest.approx(
        [p.impact_speed_kmh for p in expected], rel=1e-12
    )
    report = (out / "report.md").read_text()
    assert "## CPNA-25" in report and "## CPLA-50" in report and "approximate" in report
    for name in ("CPNA-25", "CPLA-50"):
        assert (out / f"ncap_{name}.png").stat().st_size > 5_000


def test_ncap_moves_the_impact_location(capsys, tmp_path):
    argv = ["ncap", "--vehicle", "vkc", "--tests", "CPFA-50", "--impact", "90"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    assert "impact at 90 %" in capsys.readouterr().out
    at_90 = [float(r["impact_speed_kmh"]) for r in csv.DictReader(open(tmp_path / "results.csv"))]
    points = ncap.run_tests([ncap.TESTS["CPFA-50"]], layers={"vehicle": "vkc"}, impact=90.0)
    assert at_90 == pytest.approx([p.impact_speed_kmh for p in points], rel=1e-12)
    default = ncap.run_tests([ncap.TESTS["CPFA-50"]], layers={"vehicle": "vkc"})
    assert [p.impact_speed_kmh for p in points] != [p.impact_speed_kmh for p in default]


def test_ncap_runs_the_2026_grid_with_the_layers_given(capsys, tmp_path):
    argv = ["ncap", "--protocol", "2026", "--tests", "CPNA-50", "--out", str(tmp_path)]
    assert main([*argv, "--vehicle", "mpc", "--predictor", "kalman"]) == 0
    printed = capsys.readouterr().out
    assert "vehicle mpc, Euro NCAP Crash Avoidance - Frontal Collisions protocol v1.1" in printed
    assert "6 test points" in printed


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--pedestrian", "social_force"], "--pedestrian: each NCAP test sets its own"),
        (["--scenario", "paper_crossing"], "--scenario: each NCAP test sets its own"),
        (["--tests", "CPNA-50"], "'CPNA-50' is not a test of protocol v4.5.1"),
        (["--vehicle", "nope"], "vehicle = 'nope' is not registered"),
        (["--vehicle", "learned"], "takes RL actions"),
        (["--impact", "120"], "impact = 120.0 %: must lie in [0, 100]"),
    ],
)
def test_bad_ncap_input_is_a_usage_error(argv, message, capsys, tmp_path):
    assert main(["ncap", "--out", str(tmp_path), *argv]) == 2
    assert message in capsys.readouterr().err
