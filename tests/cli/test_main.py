"""What every command shares: the entry point, exit codes, ``--set`` and the layer flags."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from tests.broken_plugins import registered
from vpi_marl import cli
from vpi_marl.cli import build_parser, main
from vpi_marl.cli.common import layer_specs
from vpi_marl.failures import layer_failure
from vpi_marl.kinds import KINDS
from vpi_marl.params import make_params, parse_override
from vpi_marl.runner import run_episode
from vpi_marl.simulation import build_layers


def test_python_m_vpi_marl_cli_runs_the_command():
    out = subprocess.run(
        [sys.executable, "-m", "vpi_marl.cli", "plugins"], capture_output=True, text=True
    )
    assert out.returncode == 0 and "constant_velocity" in out.stdout


def test_every_command_is_a_module_with_add_parser_and_run():
    names = [command.__name__.rpartition(".")[2] for command in cli.COMMANDS]
    commands = (
        "demo episode baseline evaluate ncap crowd report plugins predictors params data validate"
    )
    commands += " calibrate"
    assert names == commands.split()
    help_text = build_parser().format_help()
    for command in cli.COMMANDS:
        assert callable(command.add_parser) and callable(command.run)
        assert command.__name__.rpartition(".")[2] in help_text


# -- --set -------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["episode", "baseline", "evaluate"])
@pytest.mark.parametrize(
    ("text", "message"),
    [("d_saf=1", "did you mean 'd_safe'"), ("d_safe", "expected NAME=VALUE"), ("=1", "NAME")],
)
def test_set_is_checked_when_parsed(command, text, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--set", text])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert f"argument --set: override {text!r}" in err and message in err


def test_parse_override_reads_json_else_text():
    with pytest.raises(
        ValueError, match=r"^override 'd_safe=-1': d_safe = -1: must be >= 0 \[m\]$"
    ):
        parse_override("d_safe=-1")
    assert parse_override("d_safe=2.5") == ("d_safe", 2.5)
    assert parse_override(" speed_grid =[2, 10]") == ("speed_grid", (2.0, 10.0))
    assert parse_override("finish_rule=far_road_edge") == ("finish_rule", "far_road_edge")
    assert parse_override("sigma_des_squared=True") == ("sigma_des_squared", True)
    assert parse_override("sigma_des_squared=false") == ("sigma_des_squared", False)
    with pytest.raises(
        ValueError, match=r"'nope=1': unknown parameter\(s\) \['nope'\]; valid parameters"
    ):
        parse_override("nope=1")


# -- the layer flags ---------------------------------------------------------------------
@pytest.mark.parametrize("command", ["episode", "predictors"])
def test_every_kind_has_a_flag_and_a_layer_form(command):
    parser = build_parser()
    for kind in KINDS:
        by_flag = parser.parse_args([command, kind.flag, kind.default])
        by_layer = parser.parse_args([command, "--layer", f"{kind.name}={kind.default}"])
        assert layer_specs(by_flag) == layer_specs(by_layer) == {kind.name: kind.default}
    assert layer_specs(parser.parse_args([command])) == {}


def test_layer_specs_are_checked_and_written_as_users_write_them():
    argv = ["episode", "--predictor", "kalman:sigma_a=0.5", "--layer", "vehicle=mpc"]
    argv += ["--pedestrian-dynamics", "point_mass", "--layer", "vehicle_dynamics=longitudinal"]
    specs = layer_specs(build_parser().parse_args(argv))
    assert specs == {
        "predictor": {"type": "kalman", "sigma_a": 0.5},
        "vehicle": "mpc",
        "pedestrian_dynamics": "point_mass",
        "vehicle_dynamics": "longitudinal",
    }
    assert build_layers(make_params(), **specs).names["predictor"] == "kalman(sigma_a=0.5)"


BAD_LAYERS = [
    # a kind given twice, either way
    (
        ["--vehicle", "mpc", "--layer", "vehicle=oac"],
        ["--vehicle 'mpc': the vehicle layer is already given (--layer 'vehicle=oac')"],
    ),
    (["--vehicle", "mpc", "--vehicle", "oac"], ["the vehicle layer is already given"]),
    # an unknown kind, with the kinds
    (
        ["--layer", "vehicles=oac"],
        [
            "--layer 'vehicles=oac': unknown kind(s) ['vehicles'] "
            "('vehicles': did you mean 'vehicle'?)",
            "gap_estimator, pedestrian",
        ],
    ),
    # an unknown layer, with the registered ones
    (
        ["--predictor", "kalmann"],
        ["--predictor 'kalmann'", "predictor = 'kalmann' is not registered", "'kalman'"],
    ),
    (
        ["--layer", "vehicle=mcp:x=1"],
        ["vehicle = 'mcp' is not registered", "'mpc'", "'oac'"],
    ),
    # an unknown setting, with the valid ones, their units and defaults
    (
        ["--predictor", "kalman:sigma_ax=0.5"],
        [
            "predictor 'kalman': unknown setting(s) ['sigma_ax']",
            "did you mean 'sigma_a'?",
            "sigma_a [m/s^2] (default 1.0)",
        ],
    ),
    (["--vehicle", "oac:gain=2"], ["vehicle 'oac' takes no settings; got ['gain']"]),
    # a wrong value type, an out-of-range value
    (
        ["--predictor", "kalman:sigma_a=fast"],
        ["--predictor 'kalman:sigma_a=fast'", "sigma_a = 'fast': expected a finite number"],
    ),
    (
        ["--layer", "predictor=kalman:sigma_a=-1"],
        ["--layer 'predictor=kalman:sigma_a=-1'", "sigma_a = -1: must be > 0 [m/s^2]"],
    ),
    # text that does not parse, with the form
    (["--layer", "predictor"], ["--layer 'predictor': expected KIND=NAME[:KEY=VALUE,...]"]),
    (["--layer", "=kalman"], ["expected KIND=NAME[:KEY=VALUE,...]"]),
    (["--predictor", ":sigma_a=1"], ["expected NAME[:KEY=VALUE,...] (e.g. kalman:sigma_a=0.5)"]),
    (["--predictor", "kalman:sigma_a"], ["'sigma_a' is not KEY=VALUE"]),
    (["--predictor", "kalman:sigma_a=1,sigma_a=2"], ["'sigma_a' is given twice"]),
    # a layer with a required setting, without it
    (["--vehicle", "policy"], ["checkpoint is required"]),
]


@pytest.mark.parametrize("command", ["episode", "predictors"])
@pytest.mark.parametrize(("argv", "messages"), BAD_LAYERS)
def test_bad_layers_exit_2_naming_what_was_wrong_and_what_is_allowed(
    command, argv, messages, capsys
):
    assert main([command, *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vpi-marl: error: ")
    for message in messages:
        assert message in err


def test_a_predictor_may_be_given_several_times_to_compare_only_on_predictors(capsys):
    argv = ["--predictor", "kalman", "--layer", "predictor=constant_velocity"]
    assert main(["episode", *argv]) == 2
    assert "the predictor layer is already given" in capsys.readouterr().err


# -- exit codes: a layer that raises -------------------------------------------------------
class RaisingController:
    """A vehicle controller that raises once the episode is under way."""

    def __init__(self, params, error=None):
        self.error = error or KeyError("lane_map")

    def reset(self, percept):
        pass

    def command(self, percept):
        if percept.t > 0.3:
            raise self.error
        return 0.0


class RaisingPredictor:
    def __init__(self, params):
        pass

    def reset(self):
        pass

    def predict(self, history, horizon, dt):
        raise RuntimeError("predictor out of memory")


class NaNPredictor(RaisingPredictor):
    def predict(self, history, horizon, dt):
        return np.full((horizon, 4), np.nan)


def refuse(params):
    raise RuntimeError("no weights file")


def refuse_input(params):
    raise ValueError("weights 'w.npz': no such file")


@pytest.fixture
def raising_layers():
    with registered(
        "raising_layers",
        ("vehicle", "raising", RaisingController),
        ("vehicle", "raising_type", lambda params: RaisingController(params, TypeError("u"))),
        ("vehicle", "refusing", refuse),
        ("predictor", "raising", RaisingPredictor),
        ("predictor", "nan", NaNPredictor),
        ("vehicle", "refusing_input", refuse_input),
    ):
        yield


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["--vehicle", "raising"],
            "vehicle 'raising' (distribution '<runtime>') raised KeyError: 'lane_map' (at ",
        ),
        (["--vehicle", "raising_type"], "vehicle 'raising_type' (distribution '<runtime>') raised"),
        (
            ["--vehicle", "refusing"],
            "vehicle 'refusing' (distribution '<runtime>') could not be built: RuntimeError: "
            "no weights file",
        ),
        # the predictor raises when the MPC asks it: the predictor is named
        (
            ["--vehicle", "mpc", "--predictor", "raising"],
            "predictor 'raising' (distribution '<runtime>') raised RuntimeError: predictor out "
            "of memory",
        ),
    ],
)
def test_a_layer_that_raises_exits_2_naming_it(raising_layers, argv, message, capsys):
    assert main(["episode", "--seed", "0", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"vpi-marl: error: {message}")
    assert f"{__file__}:" in err  # where it was raised, for the layer's author


def test_a_prediction_the_track_refuses_is_the_predictors_failure(raising_layers, capsys):
    assert main(["episode", "--seed", "0", "--vehicle", "oac", "--predictor", "nan"]) == 2
    assert capsys.readouterr().err.startswith(
        "vpi-marl: error: predictor 'nan' (distribution '<runtime>') raised ValueError: "
        "predictor 'nan' returned a float64 array of shape (15, 4) with non-finite values"
    )


def test_a_factory_refusing_its_input_is_reported_without_a_traceback_place(raising_layers, capsys):
    assert main(["episode", "--vehicle", "refusing_input"]) == 2
    assert capsys.readouterr().err == (
        "vpi-marl: error: vehicle 'refusing_input' (distribution '<runtime>') could not be "
        "built: ValueError: weights 'w.npz': no such file\n"
    )


def test_layer_failure_reads_the_layer_from_the_traceback(raising_layers):
    with pytest.raises(KeyError) as info:
        run_episode(vehicle="raising", seed=0)
    failure = layer_failure(info.value)
    assert failure is not None
    assert failure.startswith("vehicle 'raising' (distribution '<runtime>') raised KeyError")
    assert "in command)" in failure
    with pytest.raises(ValueError) as bad_input:
        run_episode(vehicle="nope", seed=0)
    assert layer_failure(bad_input.value) is None  # raised by the core, not a layer


def test_an_exception_not_from_a_layer_is_a_bug_and_propagates(monkeypatch):
    def crash(*args, **kwargs):
        raise RuntimeError("a bug in vpi_marl")

    monkeypatch.setattr("vpi_marl.cli.episode.run_episode", crash)
    with pytest.raises(RuntimeError, match="a bug in vpi_marl"):
        main(["episode"])


# -- broken plugin distributions: the warnings -----------------------------------------------
def test_plugin_warnings_are_printed_as_the_commands_own(run_cli):
    out = run_cli("episode", "--seed", "0")
    assert out.returncode == 0, out.stderr
    warned = [line for line in out.stderr.splitlines() if "broken_import" in line]
    assert warned == [
        "vpi-marl: warning: vpi_marl plugin 'broken_import' from distribution "
        "'vpi-marl-broken-import' failed (ModuleNotFoundError: No module named "
        "'vpi_marl_missing_dependency'); it was not loaded"
    ]
    assert "RuntimeWarning" not in out.stderr
