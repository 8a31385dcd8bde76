"""The totals section: episodes, failures and their errors, collisions, wall time."""

import math

from tests.experiments.report.rows import failed, row
from vpi_marl.experiments.report.totals import WALL_TIME_KEYS, section, wall_time


def test_wall_time_takes_the_first_key_holding_a_finite_number():
    assert WALL_TIME_KEYS[0] == "wall_time"
    assert wall_time({"elapsed": 9.0, "wall_time_s": 5.0}) == 5.0  # the keys' order, not the dict's
    assert wall_time({"wall_time": None, "wall_time_s": "slow", "wall_seconds": math.nan}) is None
    assert wall_time({"wall_time": math.inf, "elapsed_s": 3}) == 3.0
    assert wall_time({"duration": 4.0}) is None  # not a wall-time key


def test_no_rows_are_zero_episodes_and_no_errors():
    assert section([], {}) == [
        "## Totals",
        "",
        "- Episodes stored: 0 (0 completed, 0 failed)",
        "- Collisions: 0 of the 0 completed episodes",
        "",
    ]


def test_collisions_are_counted_over_the_completed_episodes_only():
    rows = [row("vkc", 21.5, 10.0, r, collided=int(r == 0)) for r in range(3)]
    rows += [failed("vkc", 21.5, 10.0, 3)]  # collided = 1 in a failed episode: not counted
    lines = section(rows, {"wall_time": 61.25})
    assert lines[2:5] == [
        "- Episodes stored: 4 (3 completed, 1 failed)",
        "- Collisions: 1 of the 3 completed episodes",
        "- Wall time: 61.2 s",
    ]


def test_errors_are_grouped_by_their_last_line_most_frequent_first():
    def failure(replicate, error):
        return {**failed("oac", 21.5, 2.0, replicate), "error": error}

    rows = [
        failure(0, "Traceback ...\n  File x\nValueError: `a` is bad\n\n"),
        failure(1, "Traceback ...\nKeyError: 'lane_map'"),
        failure(2, "ValueError: `a` is bad"),  # the same last line, another traceback
        failure(3, "Traceback ...\nKeyError: 'lane_map'"),
        failure(4, "Traceback ...\nKeyError: 'lane_map'"),
        row("oac", 21.5, 2.0, 5),
    ]
    lines = section(rows, {})
    start = lines.index("- Failed episodes are left out of every statistic. Their errors:")
    assert lines[start + 1 :] == [
        "  - 3 x `KeyError: 'lane_map'`",
        "  - 2 x `ValueError: 'a' is bad`",  # backticks would end the code span
        "",
    ]
    assert "- Episodes stored: 6 (1 completed, 5 failed)" in lines


def test_without_failures_there_is_no_error_list():
    lines = section([row("mpc", 21.5, 4.0, 0)], {})
    assert not any("Failed episodes" in line for line in lines)
    assert not any(line.startswith("- Wall time") for line in lines)
