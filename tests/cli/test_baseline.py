"""``vpi-marl baseline``: conditions, base layers, the experiment file, bad input, the run."""

import shutil

import pytest

from tests.experiments.helpers import config_of, old_store, plugin_layers, rows_of
from vpi_marl.cli import build_parser, main
from vpi_marl.cli.baseline import experiment_fields
from vpi_marl.experiments import store
from vpi_marl.experiments.baseline import run_experiment
from vpi_marl.experiments.config import Condition, ExperimentConfig, controller_conditions
from vpi_marl.kinds import DEFAULT_LAYERS

ONE_CELL = ["--episodes", "1", "--d-front", "21.5", "--speeds", "10", "--workers", "1"]
KALMAN_05 = {"type": "kalman", "sigma_a": 0.5}

TOML = """
preset = "reference"
episodes = 3
d_fronts = [21.5]
speeds = [2, 10]
seed = 7

[overrides]
d_safe = 2.5
time_limit = 5.0

[layers]
predictor = { type = "kalman", sigma_a = 0.5 }
gap_estimator = "time_gap"

[conditions.vkc]
vehicle = "vkc"

[conditions.mpc-kalman]
vehicle = "mpc"
"""


def fields(*argv):
    return experiment_fields(build_parser().parse_args(["baseline", *argv]))


def test_without_conditions_the_experiment_is_the_papers():
    config = ExperimentConfig(**fields())
    assert config == ExperimentConfig()  # vkc, oac, mpc; 200 episodes; the preset's grid
    assert fields("--controllers", "vkc,oac") == {
        "episodes": 200,
        "conditions": controller_conditions(["vkc", "oac"]),
    }


def test_conditions_come_from_controllers_then_condition_flags():
    got = fields(
        "--controllers",
        "vkc",
        "--condition",
        "mpc-kalman=vehicle=mpc;predictor=kalman:sigma_a=0.5",
        "--condition",
        "sf=pedestrian=social_force",
    )
    assert got["conditions"] == (
        Condition("vkc", {"vehicle": "vkc"}),
        Condition("mpc-kalman", {"vehicle": "mpc", "predictor": KALMAN_05}),
        Condition("sf", {"pedestrian": "social_force"}),
    )
    only = fields("--condition", "a=vehicle=mpc")["conditions"]
    assert only == (Condition("a", {"vehicle": "mpc"}),)  # no default controllers then


def test_the_layer_flags_are_the_base_layers_of_every_condition():
    got = fields("--predictor", "kalman:sigma_a=0.5", "--layer", "gap_estimator=time_gap")
    assert got["layers"] == {"predictor": KALMAN_05, "gap_estimator": "time_gap"}
    config = ExperimentConfig(**got, d_fronts=(21.5,), speeds=(10.0,)).resolved()
    for condition in config.conditions:
        assert condition.config()["predictor"] == KALMAN_05


def test_the_experiment_file_and_the_flags_given_on_top(tmp_path):
    path = tmp_path / "exp.toml"
    path.write_text(TOML)
    from_file = fields("--config", str(path))
    assert ExperimentConfig(**from_file) == ExperimentConfig.from_toml(path)
    got = fields(
        "--config", str(path), "--episodes", "1", "--seed", "3", "--speeds", "4",
        "--predictor", "constant_velocity", "--set", "d_safe=3",
    )  # fmt: skip
    assert (got["preset"], got["episodes"], got["seed"]) == ("reference", 1, 3)
    assert (got["d_fronts"], got["speeds"]) == ((21.5,), (4.0,))
    assert got["layers"] == {"predictor": "constant_velocity", "gap_estimator": "time_gap"}
    assert got["overrides"] == {"d_safe": 3, "time_limit": 5.0}
    assert [c.name for c in got["conditions"]] == ["vkc", "mpc-kalman"]
    replaced = fields("--config", str(path), "--controllers", "oac")["conditions"]
    assert replaced == controller_conditions(["oac"])


def test_a_run_stores_every_conditions_specs(tmp_path, capsys):
    argv = ["baseline", *ONE_CELL, "--out", str(tmp_path), "--controllers", "vkc"]
    argv += ["--condition", "mpc-kalman=vehicle=mpc;predictor=kalman:sigma_a=0.5"]
    assert main(argv) == 0
    assert "2 episodes in" in capsys.readouterr().out
    conditions = config_of(tmp_path)["conditions"]
    assert conditions == {
        "vkc": {**DEFAULT_LAYERS, "vehicle": "vkc"},
        "mpc-kalman": {**DEFAULT_LAYERS, "vehicle": "mpc", "predictor": KALMAN_05},
    }
    assert {row["condition"] for row in rows_of(tmp_path)} == {"vkc", "mpc-kalman"}
    report = (tmp_path / "report.md").read_text()
    assert "| mpc-kalman | time_gap | social_force | point_mass | kalman(sigma_a=0.5) |" in report


def test_the_experiment_file_runs(tmp_path, capsys):
    path = tmp_path / "exp.toml"
    path.write_text(TOML)
    out = tmp_path / "run"
    argv = ["baseline", "--config", str(path), "--episodes", "1", "--speeds", "10"]
    assert main([*argv, "--workers", "1", "--out", str(out)]) == 0
    stored = config_of(out)
    assert (stored["preset"], stored["episodes"], stored["seed"]) == ("reference", 1, 7)
    assert stored["overrides"] == {"d_safe": 2.5, "time_limit": 5.0}
    assert stored["conditions"]["mpc-kalman"]["predictor"] == KALMAN_05
    assert max(row["steps"] for row in rows_of(out)) <= 50  # time_limit = 5 s


def test_baseline_set_reaches_the_experiment(tmp_path):
    argv = ["baseline", *ONE_CELL, "--controllers", "vkc", "--out", str(tmp_path)]
    assert main([*argv, "--set", "time_limit=1.5", "--set", "d_safe=2.5"]) == 0
    assert config_of(tmp_path)["overrides"] == {"time_limit": 1.5, "d_safe": 2.5}
    (row,) = rows_of(tmp_path)
    assert row["steps"] <= 15  # time_limit = 1.5 s at dt = 0.1 s


def test_the_default_run_directory_is_named_after_the_preset(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["baseline", *ONE_CELL, "--preset", "reference", "--controllers", "oac"]) == 0
    assert (tmp_path / "results" / "baseline-reference" / store.DATABASE).is_file()


VKC = ["--controllers", "vkc"]


@pytest.fixture(scope="module")
def vkc_store(tmp_path_factory):
    """The store of ``baseline ONE_CELL --controllers vkc`` (without its report)."""
    out = tmp_path_factory.mktemp("vkc")
    config = ExperimentConfig(**fields(*ONE_CELL, *VKC))
    run_experiment(config, out)
    return out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--condition", "mpc"], "--condition 'mpc': expected NAME=KIND=SPEC[;KIND=SPEC...]"),
        (["--condition", "x=car=mpc"], "unknown kind(s) ['car']"),
        (["--condition", "x=vehicle=warp"], "condition 'x': vehicle = 'warp' is not registered"),
        ([*VKC, "--predictor", "kalman:sigma=1"], "unknown setting(s) ['sigma']"),
        ([*VKC, "--predictor", "kalman:sigma_a=-1"], "sigma_a"),
        ([*VKC, "--predictor", "kalman:sigma_a=x"], "sigma_a"),
        (["--condition", "x=predictor=kalman:sigma_a=0"], "condition 'x': predictor 'kalman'"),
        (["--controllers", ""], "conditions is empty"),
        (["--controllers", "vkc,vkc"], "given twice"),
        (["--controllers", "learned"], "takes RL actions"),
        ([*VKC, "--vehicle", "mpc"], "is replaced by every condition's own vehicle layer"),
        ([*VKC, "--config", "{dir}/nope.toml"], "No such file"),
        ([*VKC, "--config", "{dir}/bad.toml"], "not valid TOML"),
        ([*VKC, "--episodes", "3"], "different configuration (episodes: stored 1, requested 3)"),
        ([*VKC, "--set", "d_safe=2.5"], "holds a different configuration (overrides:"),
        (["--condition", "vkc=vehicle=vkc;predictor=kalman"], "condition 'vkc': stored"),
        ([*VKC, "--seed", str(2**63)], f"seed = {2**63}: expected an integer in [0, 2**63 - 1]"),
        ([*VKC, "--speeds", "0"], "speeds = (0.0,): must lie in [v_min, v_max]"),
        ([*VKC, "--workers", "0"], "workers = 0: expected an integer >= 1"),
    ],
)
def test_bad_input_exits_2_and_leaves_the_store_untouched(
    tmp_path, capsys, vkc_store, argv, message
):
    out = tmp_path / "run"
    shutil.copytree(vkc_store, out)
    base = ["baseline", *ONE_CELL, "--out", str(out)]
    before = (out / store.DATABASE).read_bytes()
    (tmp_path / "bad.toml").write_text("episodes = = 1")
    argv = [a.replace("{dir}", str(tmp_path)) for a in argv]
    capsys.readouterr()
    assert main([*base, "--resume", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vpi-marl: error: ") and message in err
    assert "ep/s" not in err  # no progress bar for refused input
    assert (out / store.DATABASE).read_bytes() == before


def test_a_run_with_failed_episodes_exits_1_and_retry_failed_reruns_them(tmp_path, capsys):
    argv = ["baseline", *ONE_CELL, "--out", str(tmp_path), "--condition", "x=vehicle=exploding"]
    with plugin_layers():
        assert main(argv) == 1
        assert "1 failed now, 1 failed in the store (rerun them with --retry-failed)" in (
            capsys.readouterr().out
        )
        assert main([*argv, "--retry-failed"]) == 1
        # run again (0 already stored), and failed again: it is not kept from the store
        assert "1 episodes in" in capsys.readouterr().out
    assert rows_of(tmp_path)[0]["error"].startswith("vehicle 'exploding' (distribution")
    assert "raised RuntimeError: boom" in rows_of(tmp_path)[0]["error"]


def test_resuming_into_a_010_store_says_how_to_proceed(tmp_path, capsys):
    directory = old_store(tmp_path / "old")
    before = (directory / store.DATABASE).read_bytes()
    argv = ["baseline", "--episodes", "2", "--d-front", "21.5", "--speeds", "2,10"]
    assert main([*argv, "--workers", "1", "--out", str(directory), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "written by vpi_marl 0.1.0" in err and f"vpi-marl report {directory}" in err
    assert (directory / store.DATABASE).read_bytes() == before


def test_a_small_grid_end_to_end_on_both_presets_and_compared(tmp_path, capsys):
    paper, reference = tmp_path / "paper", tmp_path / "reference"
    grid = ["--episodes", "1", "--d-front", "21.5", "--speeds", "2,10", "--workers", "1"]
    assert main(["baseline", *grid, "--out", str(paper)]) == 0
    assert main(["baseline", "--preset", "reference", *grid, "--out", str(reference)]) == 0
    out = capsys.readouterr().out
    assert "6 episodes in" in out and "0 failed" in out
    for directory in (paper, reference):
        assert (directory / "results.csv").read_text().count("\n") == 7
        assert (directory / "report.md").exists()
        pngs = sorted(p.name for p in (directory / "figures").glob("*.png"))
        assert "quantitative_dfront_21.5.png" in pngs and len(pngs) == 1 + 2 * 3
        assert all((directory / "figures" / name).stat().st_size > 10_000 for name in pngs)
    assert main(["report", str(paper), "--compare", str(reference)]) == 0
    report = (paper / "report.md").read_text()
    assert "## Compared with" in report and "(reference)" in report


def test_the_baseline_runs_on_a_crowd_scenario(tmp_path, capsys):
    crowd = "crowd_crossing:pedestrians_near=2,pedestrians_far=1"
    argv = ["baseline", *ONE_CELL, "--controllers", "oac", "--scenario", crowd]
    assert main([*argv, "--set", "time_limit=20", "--out", str(tmp_path)]) == 0
    assert "1 episodes in" in capsys.readouterr().out
    (row,) = rows_of(tmp_path)
    assert row["error"] is None and row["efficiency"] is not None
    assert (tmp_path / "agents.csv").read_text().count("\n") == 1 + 3 + 2  # header, 5 users
    assert "## Road users (crowd conditions)" in (tmp_path / "report.md").read_text()


def test_car_following_is_a_base_layer_of_the_crowd_conditions(tmp_path):
    crowd = ["--scenario", "crowd_crossing:vehicles_per_lane=2", "--set", "time_limit=20"]
    assert fields("--car-following", "none")["layers"] == {"car_following": "none"}
    assert fields("--car-following", "idm:max_accel=1.5")["layers"] == {
        "car_following": {"type": "idm", "max_accel": 1.5}
    }
    argv = ["baseline", *crowd, *ONE_CELL, "--controllers", "oac", "--car-following", "none"]
    assert main([*argv, "--out", str(tmp_path / "run")]) == 0
    assert config_of(tmp_path / "run")["conditions"]["oac"]["car_following"] == "none"


def test_a_bad_car_following_flag_says_why(tmp_path, capsys):
    argv = ["baseline", *ONE_CELL, "--out", str(tmp_path / "x")]
    assert main([*argv, "--car-following", "nope"]) == 2
    err = capsys.readouterr().err
    assert "--car-following 'nope': car_following: vehicle = 'nope' is not registered" in err
    assert main([*argv, "--car-following", "idm"]) == 2  # the paper's crossing: nobody follows
    err = capsys.readouterr().err
    assert "base layers: car_following = 'idm': no condition runs a crowd scenario" in err
    assert not (tmp_path / "x").exists()


def test_ctrl_c_ends_the_run_with_a_message_and_exit_code_130(tmp_path, monkeypatch, capsys):
    import vpi_marl.experiments.baseline as baseline

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(baseline, "run_experiment", interrupted)
    assert main(["baseline", *ONE_CELL, *VKC, "--out", str(tmp_path / "run")]) == 130
    assert "interrupted: the episodes stored in" in capsys.readouterr().err
