"""Typed settings: units, documentation and range checks, shared by Params and the layers."""

import math
from dataclasses import dataclass

import numpy as np
import pytest

from vpi_marl.settings import REQUIRED, Settings, allowed, setting


@dataclass(frozen=True)
class Example(Settings):
    """A settings class with every supported field type."""

    gain: float = setting(1.5, "m/s^2", "a gain", gt=0.0, le=10.0)
    count: int = setting(3, "steps", "a count", ge=1)
    flag: bool = setting(False, "-", "a switch")
    mode: str = setting("fast", "-", "a mode", choices=("fast", "slow"))
    path: str | None = setting(None, "-", "a file, or None for the shipped one")
    grid: tuple[float, ...] = setting((1.0, 2.0), "m", "some distances")
    needed: float = setting(0.0, "s", "a delay", lt=5.0)


@dataclass(frozen=True)
class Bounded(Settings):
    """A settings class whose list elements have a range."""

    grid: tuple[float, ...] = setting((1.0,), "m", "some distances", ge=0.0, lt=5.0, min_length=1)


@dataclass(frozen=True)
class WithRequired(Settings):
    """A settings class with a required field."""

    checkpoint: str = setting(REQUIRED, "-", "the file to load")
    scale: float = setting(1.0, "-", "a scale", ge=0.0)


def test_defaults_and_conversions():
    example = Example()
    assert (example.gain, example.count, example.flag, example.mode) == (1.5, 3, False, "fast")
    converted = Example(gain=2, grid=[1, 2, 3])
    assert converted.gain == 2.0 and type(converted.gain) is float
    assert converted.grid == (1.0, 2.0, 3.0)
    assert all(type(value) is float for value in converted.grid)
    assert Example(path="w.npz").path == "w.npz"


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("gain", 0.0, "gain = 0.0: must be > 0 [m/s^2]"),
        ("gain", 11.0, "gain = 11.0: must be <= 10 [m/s^2]"),
        ("gain", math.nan, "gain = nan: expected a finite number [m/s^2]"),
        ("gain", math.inf, "gain = inf: expected a finite number [m/s^2]"),
        ("gain", "1", "gain = '1': expected a finite number [m/s^2]"),
        ("gain", True, "gain = True: expected a finite number [m/s^2]"),
        ("count", 0, "count = 0: must be >= 1 [steps]"),
        ("count", 2.5, "count = 2.5: expected an integer"),
        ("flag", 1, "flag = 1: expected True or False"),
        ("mode", "medium", "mode = 'medium': expected one of ['fast', 'slow']"),
        ("path", 3, "path = 3: expected text (a string)"),
        ("grid", 3.0, "grid = 3.0: expected a list or tuple of numbers (or a 1-D array)"),
        ("needed", 5.0, "needed = 5.0: must be < 5 [s]"),
    ],
)
def test_bad_values_name_the_setting_the_value_and_what_is_allowed(field, value, message):
    with pytest.raises(ValueError) as info:
        Example(**{field: value})
    assert str(info.value) == message


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ([1.0, "2"], "grid = [1.0, '2']: element '2': expected a finite number [m]"),
        ([1.0, math.nan], "grid = [1.0, nan]: element nan: expected a finite number [m]"),
        ([True], "grid = [True]: element True: expected a finite number [m]"),
        ([-1.0, 2.0], "grid = [-1.0, 2.0]: element -1.0: must be >= 0 [m]"),
        ((1.0, 5.0), "grid = (1.0, 5.0): element 5.0: must be < 5 [m]"),
    ],
)
def test_each_element_of_a_list_setting_is_checked_against_the_range(value, message):
    with pytest.raises(ValueError) as info:
        Bounded(grid=value)
    assert str(info.value) == message
    assert Bounded(grid=[0, 4.5]).grid == (0.0, 4.5)
    assert Bounded(grid=np.array([0.5, 1.5])).grid == (0.5, 1.5)  # a 1-D numpy array
    with pytest.raises(ValueError, match=r"expected a list or tuple of numbers \(or a 1-D array\)"):
        Bounded(grid=np.zeros((1, 2)))
    with pytest.raises(ValueError, match=r"^grid = \(\): expected at least one value$"):
        Bounded(grid=())


def test_from_mapping_prefixes_the_owner_and_lists_the_valid_names():
    assert Example.from_mapping({"gain": 2.0}, "predictor 'x'").gain == 2.0
    with pytest.raises(ValueError, match=r"^predictor 'x': gain = -1: must be > 0"):
        Example.from_mapping({"gain": -1}, "predictor 'x'")
    with pytest.raises(ValueError) as info:
        Example.from_mapping({"gian": 2.0}, "predictor 'x'")
    message = str(info.value)
    assert message.startswith("predictor 'x': unknown setting(s) ['gian']")
    assert "did you mean 'gain'?" in message
    assert "gain [m/s^2] (default 1.5)" in message and "count [steps] (default 3)" in message


def test_a_required_setting_must_be_given():
    assert WithRequired.required() == ("checkpoint",)
    assert Example.required() == ()
    with pytest.raises(ValueError, match=r"^vehicle 'p': checkpoint is required: the file to"):
        WithRequired.from_mapping({}, "vehicle 'p'")
    assert WithRequired(checkpoint="a.pt").checkpoint == "a.pt"


@dataclass(frozen=True)
class AtLeastTwo(Settings):
    pair: tuple[float, ...] | None = setting((0.0, 1.0), "m", "two or more", min_length=2)


def test_a_minimum_length_is_checked_and_said():
    assert allowed(AtLeastTwo, AtLeastTwo.__dataclass_fields__["pair"]) == (
        "a list of at least 2 finite numbers, or None"
    )
    with pytest.raises(ValueError, match=r"^pair = \[1.0\]: expected at least 2 values$"):
        AtLeastTwo(pair=[1.0])
    assert AtLeastTwo(pair=None).pair is None


def test_describe_gives_rows_for_the_docs_and_the_cli():
    rows = {row[0]: row[1:] for row in Example.describe()}
    assert rows["gain"] == (1.5, "m/s^2", "a finite number, > 0, <= 10", "a gain")
    assert rows["count"][2] == "an integer, >= 1"
    assert rows["mode"][2] == "one of 'fast', 'slow'"
    assert rows["path"][2] == "text, or None"
    assert rows["flag"][2] == "True or False"
    assert WithRequired.describe()[0][1] is REQUIRED
    assert allowed(Example, Example.__dataclass_fields__["grid"]) == "a list of finite numbers"
    assert allowed(Bounded, Bounded.__dataclass_fields__["grid"]) == (
        "a non-empty list of finite numbers each >= 0, < 5"
    )


def test_parse_value_reads_command_line_text_by_the_field_type():
    assert Example.parse_value("gain", "2.5") == 2.5
    assert Example.parse_value("grid", "[1, 2]") == [1, 2]
    assert Example.parse_value("flag", "true") is True
    assert (
        Example.parse_value("flag", "True") is True
        and Example.parse_value("flag", "FALSE") is False
    )
    assert Example.parse_value("gain", "True") == "True"  # only a switch reads True
    assert Example.parse_value("mode", "slow") == "slow"
    assert Example.parse_value("path", "3") == "3"  # text settings keep the text
    assert Example.parse_value("path", "null") is None  # None where None is allowed
    assert WithRequired.parse_value("checkpoint", "null") == "null"  # not here
    assert Example.parse_value("gain", "fast") == "fast"  # left for the range check


@dataclass(frozen=True)
class IntChoices(Settings):
    """An enumeration of integers."""

    order: int = setting(1, "-", "the order", choices=(1, 2))


def test_an_int_choice_is_stored_as_the_choice():
    stored = IntChoices(order=2.0).order
    assert (stored, type(stored)) == (2, int)
    assert type(IntChoices(order=np.int64(2)).order) is int
    with pytest.raises(ValueError, match=r"order = True: expected one of \[1, 2\]"):
        IntChoices(order=True)
