"""The example plugin distribution installs, and the host finds and runs it by name.

With its settings class: a spec with a setting reaches the installed copy's layer.

The distribution is installed (without dependencies) into a temporary
directory put first on ``PYTHONPATH`` of a fresh interpreter with autoloading on, so
the entry point and the module found are that copy's, not a development install's.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).parent.parent
DISTRIBUTION = ROOT / "plugins" / "vpi-marl-example-predictor"

SCRIPT = textwrap.dedent(
    """
    import importlib.metadata
    import sys

    import vpi_marl
    import vpi_marl_example_predictor
    from vpi_marl import crossing_v0, registry
    from vpi_marl.testing import check_predictor

    target = sys.argv[1]
    (entry_point,) = [
        ep for ep in importlib.metadata.entry_points(group="vpi_marl")
        if ep.name == "example_predictor"
    ]
    assert str(entry_point.dist.locate_file("")).startswith(target), entry_point.dist
    assert vpi_marl_example_predictor.__file__.startswith(target)
    entry = registry.resolve("predictor", "constant_acceleration")
    assert entry.distribution == "vpi-marl-example-predictor", entry
    assert not registry.failed_plugins(), registry.failed_plugins()
    assert entry.settings is vpi_marl_example_predictor.ConstantAccelerationSettings, entry
    check_predictor("constant_acceleration", episodes=1)
    metrics = vpi_marl.run_episode(predictor="constant_acceleration", seed=0).metrics
    assert metrics["predictor_layer"] == "constant_acceleration"
    spec = {"type": "constant_acceleration", "max_accel": 0.5}
    metrics = vpi_marl.run_episode(predictor=spec, seed=0).metrics
    assert metrics["predictor_layer"] == "constant_acceleration(max_accel=0.5)", metrics
    env = crossing_v0.parallel_env(predictor="constant_acceleration")
    env.reset(seed=0)
    env.step({agent: env.action_space(agent).sample() for agent in env.agents})
    print("ok", entry.plugin)
    """
)


def test_installed_example_plugin_is_found_and_used_by_name(tmp_path: Path) -> None:
    target = tmp_path / "site-packages"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--target",
            str(target),
            str(DISTRIBUTION),
        ],
        check=True,
        cwd=tmp_path,
    )
    env = {k: v for k, v in os.environ.items() if k != "VPI_MARL_DISABLE_PLUGIN_AUTOLOAD"}
    env["PYTHONPATH"] = os.pathsep.join([str(target), env.get("PYTHONPATH", "")])
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(target)],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok example_predictor"
