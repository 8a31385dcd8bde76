"""``vpi-marl predictors``: predictors compared, their failures in their rows."""

from __future__ import annotations

import pytest

from tests.broken_plugins import registered
from vpi_marl.cli import main
from vpi_marl.layers.social_force import SocialForcePedestrian
from vpi_marl.predictor_eval import comparable_predictors


def table_rows(out: str) -> dict[str, list[str]]:
    """The comparison's rows by predictor label (cells split on runs of two spaces)."""
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("predictor "))
    rows = {}
    for line in lines[start + 2 :]:
        if not line.strip() or line.startswith(("not compared", " ")) or " of " in line[:12]:
            break
        cells = [cell.strip() for cell in line.split("  ") if cell.strip()]
        rows[cells[0]] = cells[1:]
    return rows


def test_every_comparable_predictor_has_a_row(capsys):
    assert main(["predictors", "--episodes", "2", "--seed", "0"]) == 0
    out = capsys.readouterr().out
    assert "ADE [m]" in out and "collision rate" in out and "status" in out
    assert "closed loop: gap_estimator time_gap, pedestrian social_force" in out
    assert "vehicle mpc" in out
    rows = table_rows(out)
    names, left_out = comparable_predictors()
    assert list(rows) == names == ["constant_velocity", "kalman"]
    for cells in rows.values():
        assert cells[0] == "vpi-marl" and cells[-1] == "ok"
        assert cells[3] == "172"  # predictions: 2 * (101 - 15)
    assert "not compared: learned, takes RL actions (compare it in an env)" in out
    assert list(left_out) == ["learned"]


def test_exactly_the_predictors_given_are_compared_with_their_settings(capsys):
    argv = ["predictors", "--episodes", "2", "--layer", "predictor=kalman:sigma_a=0.5"]
    argv += ["--layer", "predictor=kalman", "--predictor", "constant_velocity"]
    assert main([*argv, "--vehicle", "oac"]) == 0
    out = capsys.readouterr().out
    rows = table_rows(out)
    assert list(rows) == ["kalman(sigma_a=0.5)", "kalman", "constant_velocity"]
    assert rows["kalman(sigma_a=0.5)"][1] != rows["kalman"][1]  # ADE differs
    assert "vehicle oac" in out and "not compared" not in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--predictor", "kalman", "--layer", "predictor=kalman"], "['kalman'] given twice"),
        (["--vehicle", "learned"], "vehicle = 'learned' takes RL actions"),
        (["--predictor", "learned"], "predictor(s) ['learned'] take RL actions"),
        (["--vehicle", "oac", "--vehicle", "mpc"], "the vehicle layer is already given"),
        (["--episodes", "0"], "episodes = 0: must be >= 1"),
    ],
)
def test_bad_input_exits_2(argv, message, capsys):
    assert main(["predictors", "--episodes", "1", *argv]) == 2
    assert message in capsys.readouterr().err


class StumblingPedestrian(SocialForcePedestrian):
    def force(self, percept):
        if percept.t > 0.5:
            raise RuntimeError("stumbled")
        return super().force(percept)


def test_a_closed_loop_layer_that_raises_exits_2_naming_it(capsys):
    with registered("stumbling", ("pedestrian", "stumbling", StumblingPedestrian)):
        assert main(["predictors", "--episodes", "1", "--pedestrian", "stumbling"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(
        "vpi-marl: error: pedestrian 'stumbling' (distribution '<runtime>') raised RuntimeError: "
        "stumbled (at "
    )


# -- beside broken plugin distributions ------------------------------------------------------
FACTORY_FAILED = "failed: factory: RuntimeError: broken_factory: no weights file"
REPLAY_FAILED = "failed: open loop: KeyError: 'pedestrian_track'"


def test_every_registered_predictor_with_the_failures_in_their_rows(run_cli):
    out = run_cli("predictors", "--episodes", "2")
    assert out.returncode == 0, out.stderr  # none of the failed ones was asked for
    rows = table_rows(out.stdout)
    assert rows["broken_factory"] == ["vpi-marl-broken-factory", *["-"] * 7, FACTORY_FAILED]
    assert rows["raising"] == ["vpi-marl-broken-layer", *["-"] * 7, REPLAY_FAILED]
    assert rows["good"][0] == "vpi-marl-good" and rows["good"][-1] == "ok"
    assert rows["good"][1:-1] == rows["constant_velocity"][1:-1]  # the same predictor
    assert rows["kalman"][-1] == "ok"
    assert "twice" not in rows  # its registration failed
    assert f"2 of {len(rows)} predictors failed" in out.stdout


def test_a_failed_predictor_asked_for_makes_the_exit_code_1(run_cli):
    out = run_cli(
        "predictors", "--episodes", "2", "--layer", "predictor=raising", "--layer", "predictor=good"
    )
    assert out.returncode == 1, out.stderr
    rows = table_rows(out.stdout)
    assert list(rows) == ["raising", "good"]
    assert rows["raising"][-1] == REPLAY_FAILED
    assert rows["good"][-1] == "ok"
    assert "1 of 2 predictors failed" in out.stdout


def test_the_predictors_asked_for_run_beside_broken_ones(run_cli):
    out = run_cli(
        "predictors", "--episodes", "2", "--predictor", "good", "--gap-estimator", "duplicate_gap"
    )
    assert out.returncode == 0, out.stderr
    assert list(table_rows(out.stdout)) == ["good"]
    assert "gap_estimator duplicate_gap" in out.stdout
