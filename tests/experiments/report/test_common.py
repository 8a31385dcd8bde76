"""What the report's sections share: numbers, statistics, failed rows and markdown."""

import math
from pathlib import Path

import numpy as np
import pytest

from tests.experiments.report.rows import failed, row
from vpi_marl.experiments.report.common import (
    cell,
    failed_rows,
    fmt,
    link,
    mean,
    metric_mean,
    number,
    pct,
    rate,
    std,
    table,
    valid_rows,
    values,
)


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (None, None),
        ("1.5", None),  # text is not a number, even if it reads as one
        (math.nan, None),
        (-math.inf, None),
        (np.float64(np.inf), None),
        (3, 3.0),
        (np.float32(0.5), 0.5),
        (-2.25, -2.25),
    ],
)
def test_number_is_a_finite_float_or_none(value, expected):
    result = number(value)
    assert result == expected
    assert result is None or type(result) is float


def test_mean_and_sample_std_with_too_few_values():
    assert mean([]) is None and std([]) is None
    assert mean([4.0]) == 4.0 and std([4.0]) is None
    assert mean([1.0, 2.0, 6.0]) == 3.0
    assert std([1.0, 2.0, 6.0]) == pytest.approx(math.sqrt(7.0))  # (4 + 1 + 9) / (3 - 1)
    assert std([1e9 + 1, 1e9 + 1, 1e9 + 1]) == 0.0


def test_values_and_metric_mean_skip_null_text_and_non_finite_cells():
    rows = [
        {"waiting_time": 1.0},
        {"waiting_time": None},
        {"waiting_time": math.nan},
        {"waiting_time": "n/a"},
        {},  # no such column
        {"waiting_time": 4.0},
    ]
    assert values(rows, "waiting_time") == [1.0, 4.0]
    assert metric_mean(rows, "waiting_time") == 2.5
    assert metric_mean(rows[1:5], "waiting_time") is None


def test_failed_and_valid_rows_split_on_error_and_rate_counts_the_valid_ones():
    rows = [row("vkc", 21.5, 10.0, 0, collided=1), failed("vkc", 21.5, 10.0, 1)]
    rows += [row("vkc", 21.5, 10.0, 2), {**row("vkc", 21.5, 10.0, 3), "error": ""}]
    valid, bad = valid_rows(rows), failed_rows(rows)
    assert [r["replicate"] for r in valid] == [0, 2]
    assert [r["replicate"] for r in bad] == [1, 3]  # an empty error is still an error
    assert rate(valid, lambda r: bool(r["collided"])) == 0.5
    assert rate([], lambda r: True) is None


@pytest.mark.parametrize(
    ("value", "digits", "text"),
    [
        (None, 2, "-"),
        (1.0, 2, "1.00"),
        (2.346, 2, "2.35"),
        (-1.25, 1, "-1.2"),  # round half to even, as format does
        (-0.004, 2, "0.00"),  # no negative zero
        (-0.4, 0, "0"),
        (-0.6, 0, "-1"),
        (7.0, 0, "7"),
    ],
)
def test_fmt(value, digits, text):
    assert fmt(value, digits) == text


def test_pct_is_a_whole_percentage():
    assert [pct(None), pct(0.0), pct(0.25), pct(1 / 3), pct(1.0)] == [
        "-",
        "0%",
        "25%",
        "33%",
        "100%",
    ]


def test_cells_escape_pipes_and_backslashes_and_flatten_newlines():
    assert cell("a|b") == "a\\|b"
    assert cell("C:\\x|y") == "C:\\\\x\\|y"  # the backslash first, so the pipe's stays single
    assert cell("Traceback\nKeyError") == "Traceback KeyError"
    assert cell(None) == "None" and cell(2.5) == "2.5"


def test_table_escapes_the_cells_not_the_headers():
    assert table(["max \\|a\\|", "n"], [["x|y", 2], ["z", None]]) == [
        "| max \\|a\\| | n |",
        "|---|---|",
        "| x\\|y | 2 |",
        "| z | None |",
    ]
    assert table(["a"], []) == ["| a |", "|---|"]


def test_link_is_relative_to_the_report_with_forward_slashes(tmp_path):
    out = tmp_path / "run"
    assert link(out / "figures" / "fig.png", out) == "figures/fig.png"
    assert link(tmp_path / "other" / "fig.png", out) == "../other/fig.png"
    assert link(Path("run") / "a.png", Path("run")) == "a.png"
