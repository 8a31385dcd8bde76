"""``vpi-marl demo``: the paper's qualitative scenario under every built-in controller."""

from __future__ import annotations

import pytest

from tests.broken_plugins import registered
from vpi_marl.cli import main
from vpi_marl.cli.demo import built_in_controllers
from vpi_marl.layers.controllers import VelocityKeepingControl

BUILT_IN = (["mpc"], ["oac"], ["vkc"])


def rows(out: str) -> list[list[str]]:
    """The table rows of the built-in controllers in ``out``."""
    return [line.split() for line in out.splitlines() if line.split()[:1] in BUILT_IN]


def test_demo_prints_one_row_per_controller_and_preset(capsys):
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert "preset 'paper'" in out and "preset 'reference'" in out
    assert len(rows(out)) == 6
    assert [row[0] for row in rows(out)] == ["vkc", "oac", "mpc"] * 2  # the paper's order
    assert all(row[1] == "no" for row in rows(out))  # no collision in the paper's example
    assert "crossing starts [s]" in out


def test_the_controllers_run_by_name_and_take_no_actions():
    # learned takes RL actions, policy needs its checkpoint; ppo is the shipped policy
    assert built_in_controllers() == ["vkc", "oac", "mpc", "idm", "ppo"]


class LateFailure(VelocityKeepingControl):
    """VKC until t = 1 s, then a lookup that fails."""

    def command(self, percept):
        if percept.t > 1.0:
            raise KeyError("speed_table")
        return super().command(percept)


def refuse(params):
    raise RuntimeError("no licence")


def test_a_broken_controller_is_left_out_with_a_warning(capsys):
    with registered(
        "demo_breakers", ("vehicle", "late_failure", LateFailure), ("vehicle", "refusing", refuse)
    ):
        with pytest.warns(RuntimeWarning) as record:
            assert main(["demo", "--preset", "paper"]) == 0
    messages = [str(w.message) for w in record]
    assert (
        "vehicle 'refusing' (distribution '<runtime>') could not be built: RuntimeError: "
        "no licence; left out of the demo"
    ) in messages
    (late,) = [m for m in messages if "late_failure" in m]
    assert late.startswith(
        "vehicle 'late_failure' (distribution '<runtime>') raised KeyError: 'speed_table' (at "
    )
    assert late.endswith("in command); left out of preset 'paper'")
    out = capsys.readouterr().out
    assert len(rows(out)) == 3
    assert "late_failure" not in out and "refusing" not in out


def test_the_demo_runs_beside_broken_plugin_distributions(run_cli):
    out = run_cli("demo", "--preset", "paper")
    assert out.returncode == 0, out.stderr
    assert len(rows(out.stdout)) == 3
    assert "broken_factory" not in out.stdout and "raising" not in out.stdout
    warnings = out.stderr.splitlines()
    assert (
        "vpi-marl: warning: vehicle 'broken_factory' (distribution 'vpi-marl-broken-factory') "
        "could not be built: RuntimeError: broken_factory: no weights file; left out of the demo"
    ) in warnings
    (raising,) = [line for line in warnings if "vehicle 'raising'" in line]
    assert raising.startswith(
        "vpi-marl: warning: vehicle 'raising' (distribution 'vpi-marl-broken-layer') raised "
        "RuntimeError: raising_vehicle lost its map"
    )
    # the duplicate's 'oac' did not replace the built-in one
    assert "vehicle 'oac' is already registered" in out.stderr
