"""The commands' shared helpers: table cells and tables, number lists, ``--set`` and the
layer flags (their parsing errors are in tests/cli/test_main.py)."""

import argparse
import math

import pytest

from vpi_marl.cli.common import (
    add_layer_flags,
    add_set_flag,
    floats_arg,
    format_value,
    given_layers,
    layer_specs,
    table,
)
from vpi_marl.kinds import KINDS


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (None, "-"),
        (True, "yes"),
        (False, "no"),
        (0, "0"),  # ints as they are, not as floats
        (12, "12"),
        (2.0, "2.00"),
        (1.006, "1.01"),
        (-1.5, "-1.50"),
        (-0.001, "0.00"),  # no negative zero
        (math.inf, "inf"),
        (-math.inf, "-inf"),  # with its sign
        (math.nan, "nan"),
        ("oac", "oac"),
    ],
)
def test_format_value(value, text):
    assert format_value(value) == text


def test_table_right_aligns_numbers_left_aligns_the_rest_and_strips_line_ends():
    text = table(
        ["name", "n", "ok", "note"],
        [["a", 1, True, None], ["long name", 12.5, False, "x"], ["b", -0.001, None, ""]],
    )
    assert text.splitlines() == [
        "name       n      ok   note",
        "---------  -----  ---  ----",
        "a              1  yes  -",
        "long name  12.50  no   x",
        "b           0.00  -",
    ]


def test_a_table_without_rows_is_its_header():
    assert table(["condition", "n"], []) == "condition  n\n---------  -"


def test_floats_arg_reads_numbers_separated_by_commas():
    assert floats_arg("11.5,21.5") == (11.5, 21.5)
    assert floats_arg(" 2 , 1e1, ") == (2.0, 10.0)  # spaces and a trailing comma
    for text in ("", " ", ","):  # not the preset's grid: no number at all
        with pytest.raises(argparse.ArgumentTypeError, match="expected at least one number"):
            floats_arg(text)
    with pytest.raises(argparse.ArgumentTypeError, match=r"'2,,10': .* \(an entry is empty\)"):
        floats_arg("2,,10")
    parser = argparse.ArgumentParser(prog="vpi-marl")
    parser.add_argument("--speeds", type=floats_arg)
    assert parser.parse_args(["--speeds", "2,10"]).speeds == (2.0, 10.0)
    with pytest.raises(argparse.ArgumentTypeError, match=r"^'2;10': expected numbers separated"):
        floats_arg("2;10")


def test_set_is_repeatable_in_order_and_empty_by_default():
    parser = argparse.ArgumentParser()
    add_set_flag(parser)
    assert parser.parse_args([]).set == []
    args = parser.parse_args(["--set", "d_safe=2.5", "--set", "speed_grid=[2, 10]"])
    assert args.set == [("d_safe", 2.5), ("speed_grid", (2.0, 10.0))]


def test_layer_flags_show_the_commands_defaults_and_help_texts():
    parser = argparse.ArgumentParser()
    add_layer_flags(parser, defaults={"vehicle": "mpc"}, helps={"predictor": "to compare"})
    helps = {action.dest: action.help for action in parser._actions}
    assert helps["layer_predictor"] == "to compare"
    assert helps["layer_vehicle"].endswith("(default mpc)")
    for kind in KINDS:
        if kind.name not in ("vehicle", "predictor"):
            assert helps[f"layer_{kind.name}"].endswith(f"(default {kind.default})")
    args = parser.parse_args([])
    assert args.layer == [] and all(getattr(args, f"layer_{k.name}") == [] for k in KINDS)


def test_given_layers_come_layer_flags_first_each_with_its_flag_and_text():
    parser = argparse.ArgumentParser()
    add_layer_flags(parser)
    argv = ["--vehicle", "oac", "--predictor", "kalman:sigma_a=0.5", "--layer", "vehicle=mpc"]
    given = given_layers(parser.parse_args(argv))
    assert [flag for flag, _ in given] == [
        "--layer 'vehicle=mpc'",
        "--predictor 'kalman:sigma_a=0.5'",  # the kinds' flags in the table's order
        "--vehicle 'oac'",
    ]
    assert [spec.as_config() for _, spec in given] == [
        "mpc",
        {"type": "kalman", "sigma_a": 0.5},
        "oac",
    ]


def test_layer_specs_keep_only_the_kinds_asked_for_and_check_only_their_repeats():
    parser = argparse.ArgumentParser()
    add_layer_flags(parser)
    args = parser.parse_args(
        ["--predictor", "kalman", "--vehicle", "oac", "--layer", "vehicle=mpc"]
    )
    assert layer_specs(args, kinds=["predictor"]) == {"predictor": "kalman"}
    with pytest.raises(ValueError, match="the vehicle layer is already given"):
        layer_specs(args)
