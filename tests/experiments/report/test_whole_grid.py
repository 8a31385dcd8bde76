"""The whole-grid section: one row per condition over every episode of the grid."""

import math

from tests.experiments.report.rows import failed, row
from vpi_marl.experiments.report.whole_grid import overall_summary, section

HEADER = [
    "## Per condition, whole grid",
    "",
    "| condition | episodes | collision rate | mean speed [m/s] | efficiency "
    "| max \\|a\\| [m/s^2] | waiting [s] | accepted gap [s] |",
    "|---|---|---|---|---|---|---|---|",
]


def test_the_summary_pools_every_cell_of_the_grid_per_condition():
    rows = [
        row(
            "oac", 21.5, 2.0, 0, mean_speed=2.0, max_abs_accel=1.0, waiting_time=1.0, efficiency=0.5
        ),
        row("oac", 26.5, 10.0, 0, mean_speed=9.0, max_abs_accel=5.0, waiting_time=None),
        row("oac", 21.5, 10.0, 1, mean_speed=7.0, max_abs_accel=3.0, waiting_time=math.nan),
        row("oac", 26.5, 2.0, 1, collided=1, mean_speed=2.0, max_abs_accel=7.0, accepted_gap=None),
        failed("oac", 21.5, 2.0, 2),  # left out: collided, mean speed -50
    ]
    (summary,) = overall_summary(rows)
    assert summary == {
        "condition": "oac",
        "episodes": 4,
        "collision_rate": 0.25,
        "mean_speed": 5.0,  # (2 + 9 + 7 + 2) / 4
        "efficiency": 0.5,  # the one row that has it
        "max_abs_accel": 4.0,  # (1 + 5 + 3 + 7) / 4
        "waiting_time": 1.5,  # 1.0 and the default 2.0; NULL and NaN left out
        "accepted_gap": 5.0,  # three 5.0s, one NULL
    }


def test_conditions_come_in_the_runs_order_then_the_papers_then_sorted():
    rows = [row(c, 21.5, 4.0, 0) for c in ("zz", "mpc", "aa", "vkc", "mine", "oac")]
    names = [s["condition"] for s in overall_summary(rows)]
    assert names == ["vkc", "oac", "mpc", "aa", "mine", "zz"]
    names = [s["condition"] for s in overall_summary(rows, ["mine", "mpc", "absent"])]
    assert names == ["mine", "mpc", "vkc", "oac", "aa", "zz"]


def test_a_condition_whose_episodes_all_failed_has_no_row():
    rows = [row("vkc", 21.5, 4.0, 0), failed("mpc", 21.5, 4.0, 0), failed("mpc", 21.5, 4.0, 1)]
    assert [s["condition"] for s in overall_summary(rows, ["mpc", "vkc"])] == ["vkc"]
    assert overall_summary([failed("mpc", 21.5, 4.0, 0)]) == []


def test_a_condition_repeated_in_the_order_has_one_row():
    rows = [row("oac", 21.5, 4.0, 0), row("mine", 21.5, 4.0, 0)]
    assert [s["condition"] for s in overall_summary(rows, ["mine", "mine"])] == ["mine", "oac"]


def test_the_section_formats_rates_as_percentages_and_means_with_two_decimals():
    rows = [
        row("vkc", 21.5, 10.0, r, collided=int(r == 0), mean_speed=9.0 + r / 3, accepted_gap=None)
        for r in range(3)
    ]
    rows.append(
        row("mine", 21.5, 10.0, 0, max_abs_accel=-0.001, waiting_time=12.346, efficiency=0.987)
    )
    assert section(rows) == [
        *HEADER,
        "| VKC | 3 | 33% | 9.33 | - | 0.50 | 2.00 | - |",  # no efficiency: '-'
        "| mine | 1 | 0% | 10.00 | 0.99 | 0.00 | 12.35 | 5.00 |",
        "",
    ]


def test_no_rows_give_the_header_only():
    assert section([]) == [*HEADER, ""]
    assert section([failed("vkc", 21.5, 10.0, 0)]) == [*HEADER, ""]
