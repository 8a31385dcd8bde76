"""examples/train_rllib.py: one short multi-agent PPO iteration (needs the rllib extra)."""

import csv
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).parent.parent / "examples" / "train_rllib.py"

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None
    or importlib.util.find_spec("ray.rllib") is None
    or importlib.util.find_spec("torch") is None,
    reason="RLlib is not installed: pip install 'vpi-marl[rllib]' (make dev EXTRAS=rllib)",
)


def _run(*args, timeout=240):
    return subprocess.run(
        [sys.executable, str(EXAMPLE), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_one_iteration_writes_metrics_and_a_checkpoint(tmp_path):
    out = tmp_path / "run"
    result = _run(
        "--iterations", "1", "--frames-per-batch", "64", "--minibatch-size", "32",
        "--epochs", "1", "--set", "time_limit=5.0", "--out", str(out),
        "--predictor", "kalman:sigma_a=0.5",  # a layer spec with settings, through Ray
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    with open(out / "metrics.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert [row["iteration"] for row in rows] == ["1"]
    row = rows[0]
    assert float(row["env_steps"]) >= 64
    for role in ("pedestrian", "vehicle"):  # one module per role
        assert float(row[f"{role}_entropy"]) == float(row[f"{role}_entropy"])  # not NaN
        assert f"{role}_return_mean" in row
    checkpoint = out / "checkpoint"
    assert (checkpoint / "learner_group").is_dir()
    assert {"pedestrian", "vehicle"} <= {
        p.name for p in checkpoint.glob("learner_group/learner/rl_module/*")
    }


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--pedestrian", "social_force", "--vehicle", "mpc"],
            "at least one layer must be learned",
        ),
        (["--predictor", "kalman:sigma_a=-1"], "predictor 'kalman': sigma_a = -1: must be > 0"),
        (["--layer", "predictor=kalman", "--predictor", "kalman"], "already given"),
        (["--layer", "cyclist=learned"], "unknown kind(s) ['cyclist']"),
    ],
)
def test_an_invalid_env_argument_fails_before_ray_starts(args, message):
    result = _run(*args, timeout=60)
    assert result.returncode == 2 and message in result.stderr
    assert "Ray instance" not in result.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "d_saf=1"], "argument --set: override 'd_saf=1': unknown parameter"),
        (
            ["--preset", "table1"],
            "argument --preset: preset 'table1': expected one of paper, reference or a preset file",
        ),
        (["--frames-per-batch", "16", "--minibatch-size", "32"], "exceeds --frames-per-batch"),
    ],
)
def test_bad_flags_fail_before_ray_starts(args, message):
    result = _run(*args, timeout=60)
    assert result.returncode == 2 and message in result.stderr
    assert "Ray instance" not in result.stderr
