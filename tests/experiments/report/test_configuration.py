"""The configuration section: the run's settings as recorded, each condition's layers."""

from pathlib import Path

from vpi_marl.experiments.config import stored_conditions, stored_parameters
from vpi_marl.experiments.report.configuration import section

KALMAN = {"type": "kalman", "sigma_a": 0.5}


def test_an_empty_configuration_says_so_and_has_no_conditions():
    assert section({}, {}) == ["## Configuration", "", "No configuration was recorded.", ""]


def test_settings_are_shown_as_json_except_the_conditions():
    config = {
        "preset": "paper",
        "episodes": 4,
        "overrides": {"d_safe": 2.5},
        "out": Path("runs"),  # not JSON: as text
        "note": "a|b",
        "conditions": {"vkc": {"vehicle": "vkc"}},
    }
    lines = section(config, {})
    assert lines == [
        "## Configuration",
        "",
        "| setting | value |",
        "|---|---|",
        '| `preset` | "paper" |',
        "| `episodes` | 4 |",
        '| `overrides` | {"d_safe": 2.5} |',
        '| `out` | "runs" |',
        '| `note` | "a\\|b" |',  # the pipe escaped: the table keeps its columns
        "",
    ]


def test_the_recorded_parameters_are_a_table_of_their_own():
    config = {"preset": "paper", "parameters": {"dt": 0.1, "speed_grid": [2.0, 10.0]}}
    lines = section(config, {})
    assert '| `preset` | "paper" |' in lines and not any("`parameters`" in x for x in lines)
    at = lines.index("### Parameters")
    assert lines[at + 4 : at + 8] == [
        "| parameter | value |",
        "|---|---|",
        "| `dt` | 0.1 |",
        "| `speed_grid` | [2.0, 10.0] |",
    ]


def test_a_run_is_simulated_again_with_its_recorded_parameters_else_its_overrides():
    recorded = {"preset": "paper", "overrides": {"d_safe": 2.5}, "parameters": {"d_safe": 2.5}}
    assert stored_parameters(recorded) == {"d_safe": 2.5}
    recorded["parameters"] = {"d_safe": 2.5, "k_i": 1.0}  # what the preset meant then
    assert stored_parameters(recorded) == {"d_safe": 2.5, "k_i": 1.0}
    assert stored_parameters({"overrides": {"d_safe": 2.5}}) == {"d_safe": 2.5}
    assert stored_parameters({}) == {}


def test_conditions_show_the_kinds_any_condition_sets_in_the_kinds_order():
    conditions = {
        "mine": {"vehicle": "mpc", "predictor": KALMAN},  # not in the kinds' order
        "vkc": {"vehicle": "vkc"},
    }
    lines = section({"conditions": conditions}, conditions)
    start = lines.index("### Conditions")
    assert lines[start:] == [
        "### Conditions",
        "",
        "| condition | predictor | vehicle |",
        "|---|---|---|",
        "| mine | kalman(sigma_a=0.5) | mpc |",
        "| VKC | - | vkc |",  # the paper's controllers in capitals; a kind not set: -
        "",
    ]
    assert "Written by vpi_marl 0.1.0" not in "\n".join(lines)


def test_a_0_1_0_store_says_its_conditions_are_mapped_from_its_controllers():
    config = {"controllers": ["vkc", "oac"], "predictor": "kalman"}
    lines = section(config, stored_conditions(config))
    text = "\n".join(lines)
    assert '| `controllers` | ["vkc", "oac"] |' in text
    assert lines.index("### Conditions") < lines.index(
        "Written by vpi_marl 0.1.0, which recorded each condition's controller and the "
        "predictor; the other layers are the ones that version always used."
    )
    assert "| VKC | time_gap | social_force | point_mass | kalman | vkc | longitudinal |" in text
    assert "| OAC | time_gap | social_force | point_mass | kalman | oac | longitudinal |" in text
