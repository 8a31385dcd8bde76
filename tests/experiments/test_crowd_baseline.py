"""The experiment on crowd scenarios: rows and road users, engines, failures, the report."""

import dataclasses
import statistics

import numpy as np
import pytest

from tests.broken_plugins import registered
from tests.experiments.helpers import rows_of
from tests.helpers import NoisyVelocityKeeping
from vpi_marl.crowd.engine import CrowdSimulation
from vpi_marl.experiments import baseline, store
from vpi_marl.experiments.baseline import run_experiment, scenario_seed
from vpi_marl.experiments.config import (
    Condition,
    ExperimentConfig,
    controller_conditions,
    stored_conditions,
)
from vpi_marl.experiments.report.example import EXAMPLE_CLAIMS, check_example
from vpi_marl.experiments.results import build_outputs
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.layers.controllers import BatchedVelocityKeeping, VelocityKeepingControl
from vpi_marl.specs import LayerSpec

#: A small crowd: 2 pedestrians per kerb, one vehicle in each of two lanes.
CROWD = {"type": "crowd_crossing", "pedestrians_near": 2, "pedestrians_far": 2}


def crowd_config(conditions=None, episodes=3):
    return ExperimentConfig(
        episodes=episodes,
        d_fronts=(11.5, 21.5),
        speeds=(4.0, 8.0),
        layers={"scenario": CROWD},
        overrides={"time_limit": 20.0},
        conditions=controller_conditions(["vkc", "oac"])
        if conditions is None
        else tuple(conditions),
    )


def agents_of(directory):
    return store.read_run_agents(directory)


@pytest.fixture(scope="module")
def crowd_run(tmp_path_factory):
    """The small crowd experiment on the batched engine and two workers (24 episodes)."""
    out = tmp_path_factory.mktemp("crowd")
    summary = run_experiment(crowd_config(), out, workers=2)
    return out, summary


def test_every_crowd_episode_is_a_row_with_a_row_per_road_user(crowd_run):
    out, summary = crowd_run
    assert (summary.ran, summary.failed) == (24, 0)
    rows, agents = rows_of(out), agents_of(out)
    assert len(rows) == 24 and len(agents) == 24 * (4 + 2)
    for row in rows:
        assert row["error"] is None and row["collided"] in (0, 1)
        assert row["gap_threshold"] is None and row["yielded"] is None  # per road user
        of_row = [
            a
            for a in agents
            if all(a[k] == row[k] for k in ("condition", "d_front", "speed", "replicate"))
        ]
        assert sorted(a["agent"] for a in of_row) == [
            "pedestrian_0",
            "pedestrian_1",
            "pedestrian_2",
            "pedestrian_3",
            "vehicle_0",
            "vehicle_1",
        ]
        vehicles = [a for a in of_row if a["role"] == "vehicle"]
        pedestrians = [a for a in of_row if a["role"] == "pedestrian"]

        def mean(values):
            found = [v for v in values if v is not None]
            return statistics.fmean(found) if found else None

        assert row["max_abs_accel"] == max(v["max_abs_accel"] for v in vehicles)
        assert row["min_vehicle_speed"] == min(v["min_speed"] for v in vehicles)
        for column in ("mean_speed", "efficiency", "time_over_speed"):
            assert row[column] == mean(v[column] for v in vehicles), column
        assert row["min_distance"] == min(p["min_distance"] for p in pedestrians)
        assert row["waiting_time"] == pytest.approx(mean(p["waiting_time"] for p in pedestrians))
        kerb_gaps = [p["accepted_gaps"][0] for p in pedestrians]
        kerb_gaps = [gap for gap in kerb_gaps if gap is not None]
        assert row["accepted_gap"] == (statistics.median(kerb_gaps) if kerb_gaps else None)
        durations = [
            p["finish_time"] - p["crossing_start_time"]
            for p in pedestrians
            if p["finish_time"] is not None
        ]
        assert row["crossing_duration"] == mean(durations)
        pets = [t for p in pedestrians for t in p["post_encroachment_times"] if t is not None]
        assert row["post_encroachment_time"] == min(pets, default=None)
        assert row["collided"] == int(any(a["collided"] for a in of_row))
        assert row["extra"] is None and row["mpc_infeasible_steps"] is None
        assert all(v["desired_speed"] == row["speed"] for v in vehicles)
        assert all(len(p["accepted_gaps"]) == 2 for p in pedestrians)  # one per lane
        assert all(len(p["post_encroachment_times"]) == 2 for p in pedestrians)  # per vehicle


def test_a_crowd_row_is_the_crowd_engines_episode_of_the_replicates_draws(crowd_run):
    out, _ = crowd_run
    config = crowd_config().resolved()
    params = config.params()
    sampler = LayerSpec.of("scenario", CROWD).build(params)
    sim = CrowdSimulation.of_scenario(params, sampler, 1, vehicle="oac", car_following="idm")
    rng = np.random.default_rng(scenario_seed(0, 21.5, 8.0, 2))
    sim.reset([0], [sampler.sample(rng, {"d_front": 21.5, "vehicle_speed": 8.0})])
    while sim.running[0]:
        sim.step()
    expected = sim.metrics(0)
    key = ("oac", 21.5, 8.0, 2)
    (row,) = [r for r in rows_of(out) if tuple(r[k] for k in store.KEY_COLUMNS) == key]
    assert row["steps"] == expected["steps"] and row["duration"] == expected["duration"]
    assert row["min_distance"] == expected["min_distance"]
    agents = [a for a in agents_of(out) if tuple(a[k] for k in store.KEY_COLUMNS) == key]
    for agent in agents:
        role, index = agent["agent"].rsplit("_", 1)
        want = expected[f"{role}s"][int(index)]
        assert {name: agent[name] for name in want} == {
            name: int(value) if isinstance(value, bool) else value for name, value in want.items()
        }


def test_a_crowd_condition_may_predict_with_a_kalman_filter_per_pair(tmp_path):
    conditions = [
        Condition("oac", {"vehicle": "oac"}),
        Condition("oac-kalman", {"vehicle": "oac", "predictor": "kalman"}),
    ]
    config = crowd_config(conditions, episodes=2)
    run_experiment(config, tmp_path, workers=1)
    rows = {tuple(r[k] for k in store.KEY_COLUMNS): r for r in rows_of(tmp_path)}
    assert len(rows) == 16 and all(r["error"] is None for r in rows.values())
    params = config.resolved().params()
    sampler = LayerSpec.of("scenario", CROWD).build(params)
    sim = CrowdSimulation.of_scenario(
        params, sampler, 1, vehicle="oac", car_following="idm", predictor="kalman"
    )
    rng = np.random.default_rng(scenario_seed(0, 21.5, 8.0, 1))
    sim.reset([0], [sampler.sample(rng, {"d_front": 21.5, "vehicle_speed": 8.0})])
    while sim.running[0]:
        sim.step()
    row = rows["oac-kalman", 21.5, 8.0, 1]
    assert (row["steps"], row["min_distance"]) == (
        sim.metrics(0)["steps"],
        sim.metrics(0)["min_distance"],
    )
    cells = [key[1:] for key in rows if key[0] == "oac"]
    assert any(
        rows[("oac", *cell)]["mean_speed"] != rows[("oac-kalman", *cell)]["mean_speed"]
        for cell in cells
    )


def test_every_condition_meets_the_same_crowd(crowd_run):
    out, _ = crowd_run
    draws = {}
    for agent in agents_of(out):
        if agent["role"] == "pedestrian":
            key = (agent["d_front"], agent["speed"], agent["replicate"], agent["agent"])
            drawn = (agent["desired_speed"], agent["gap_threshold"], agent["spawn_time"])
            draws.setdefault(key, set()).add(drawn)
    assert len(draws) == 12 * 4 and all(len(found) == 1 for found in draws.values())


def test_the_single_engine_and_one_worker_store_the_same_crowds(crowd_run, tmp_path, monkeypatch):
    out, _ = crowd_run
    monkeypatch.setattr(baseline, "CHUNK", 5)  # batches refilled across chunks of 5
    monkeypatch.setattr(baseline, "BATCH", 3)
    run_experiment(crowd_config(), tmp_path / "batched", workers=1)
    run_experiment(crowd_config(), tmp_path / "single", engine="single")
    for directory in (tmp_path / "batched", tmp_path / "single"):
        assert rows_of(directory) == rows_of(out)
        assert agents_of(directory) == agents_of(out)


def test_a_crowd_condition_mixes_with_a_one_on_one_condition(tmp_path):
    config = ExperimentConfig(
        episodes=2,
        d_fronts=(21.5,),
        speeds=(8.0,),
        overrides={"time_limit": 20.0},
        conditions=(Condition("oac"), Condition("oac-crowd", {"scenario": CROWD})),
    )
    run_experiment(config, tmp_path)
    rows = {row["condition"]: row for row in rows_of(tmp_path)}
    assert rows["oac"]["gap_threshold"] is not None and rows["oac"]["yielded"] is not None
    assert rows["oac-crowd"]["gap_threshold"] is None
    assert {a["condition"] for a in agents_of(tmp_path)} == {"oac-crowd"}
    names = sorted(path.name for path in build_outputs(tmp_path)["figures"])
    assert names == [
        "qualitative_paper_oac_evolution.png",
        "qualitative_paper_oac_scene.png",
        "quantitative_dfront_21.5.png",
    ]  # the one-on-one condition's only


class BatchedFailingAtSpeed(BatchedVelocityKeeping):
    """Batched VKC that raises half a second into a step of any row faster than 5 m/s."""

    def command(self, percept):
        if np.any((percept.t > 0.5) & (percept.desired_speed > 5.0)):
            raise RuntimeError("lost its map at speed")
        return super().command(percept)


class CrowdFailingAtSpeed(VelocityKeepingControl):
    def batched(self, num_envs, n_veh=1):
        return BatchedFailingAtSpeed(self, num_envs, n_veh)


def test_a_failing_crowd_step_stores_its_episodes_as_failed_and_runs_the_others(tmp_path):
    config = crowd_config([Condition("bad", {"vehicle": "bad"})], episodes=2)
    with registered("failing-crowd-vehicle", ("vehicle", "bad", CrowdFailingAtSpeed)):
        summary = run_experiment(config, tmp_path)
    assert (summary.ran, summary.failed) == (8, 4)  # the 8 m/s episodes, one by one
    rows = rows_of(tmp_path)
    for row in rows:
        if row["speed"] == 8.0:
            assert "RuntimeError: lost its map at speed" in row["error"]
            assert row["collided"] is None
        else:
            assert row["error"] is None and row["collided"] is not None
    stored = {(a["speed"], a["replicate"], a["d_front"]) for a in agents_of(tmp_path)}
    assert {speed for speed, _, _ in stored} == {4.0}  # no road users of a failed episode


class Unbatched(VelocityKeepingControl):
    batched = None  # the per-episode protocol only


class HistoryOnly(ConstantVelocityPredictor):
    """A predictor without a crowd form."""


class BrokenBatched(VelocityKeepingControl):
    def batched(self, num_envs, n_veh=1):
        return 1 / 0


class Noisy(VelocityKeepingControl):
    """VKC with command noise from the episode's generator (a Stochastic layer)."""

    def reseed(self, rng):
        self.rng = rng

    def command(self, percept):
        return super().command(percept) + 0.3 * self.rng.normal()


class NoisyUnseeded(VelocityKeepingControl):
    """Draws random numbers per episode, but its batched form (VKC's own) takes no generators."""

    def reseed(self, rng):
        self.rng = rng

    def batched(self, num_envs, n_veh=1):
        return BatchedVelocityKeeping(self, num_envs, n_veh)


@pytest.mark.parametrize(
    ("layers", "message"),
    [
        (
            {"predictor": "history-only"},
            r"condition 'oac': predictor = 'history-only' has no crowd form .*expected one "
            r"of \['constant_velocity', 'kalman'\]",
        ),
        (
            {"pedestrian": "ncap_target"},
            r"condition 'oac': pedestrian = 'ncap_target' has no crowd form: a crowd's "
            r"pedestrians are its social force model \('social_force'\)",
        ),
        ({"vehicle": "learned"}, r"condition 'oac': vehicle = 'learned' takes RL actions"),
        (
            {"vehicle": "unbatched"},
            r"condition 'oac': vehicle = 'unbatched' has no batched form",
        ),
        (
            {"vehicle": "noisy"},
            r"condition 'oac': vehicle = 'noisy' overrides command but inherits its "
            r"batched form, which would run in its place",
        ),
        (
            {"vehicle": "noisy-unseeded"},
            r"condition 'oac': vehicle = 'noisy-unseeded' draws random numbers \(it has "
            r"reseed\) but its batched form has no reseed\(rows, rngs\)",
        ),
        (
            {"vehicle": "broken-batched"},
            r"condition 'oac': vehicle = 'broken-batched'"
            r"'s batched form could not be built: ZeroDivisionError",
        ),
    ],
)
def test_a_crowd_condition_the_crowd_engine_cannot_run_is_refused(tmp_path, layers, message):
    config = crowd_config([Condition("oac", layers)])
    with (
        registered(
            "crowd-vehicles",
            ("vehicle", "unbatched", Unbatched),
            ("vehicle", "broken-batched", BrokenBatched),
            ("vehicle", "noisy", Noisy),
            ("vehicle", "noisy-unseeded", NoisyUnseeded),
            ("predictor", "history-only", HistoryOnly),
        ),
        pytest.raises(ValueError, match=message),
    ):
        run_experiment(config, tmp_path / "out")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("name", ["lane_width", "num_lanes"])
def test_a_road_parameter_is_refused_with_a_crowd_condition(tmp_path, name):
    # the crowd's road is its scenario's: the override would be ignored
    config = dataclasses.replace(crowd_config(), overrides={"time_limit": 20.0, name: 2})
    with pytest.raises(ValueError, match=rf"condition 'vkc': {name} = 2: a crowd's road is its"):
        run_experiment(config, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_the_report_aggregates_the_road_users_and_skips_the_one_on_one_example(crowd_run):
    out, _ = crowd_run
    outputs = build_outputs(out)
    report = outputs["report"].read_text()
    assert "## Road users (crowd conditions)" in report
    section = report.split("## Road users (crowd conditions)")[1].split("\n## ")[0]
    assert "| pedestrians | 48 | 48 |" in section  # 12 episodes of 4 pedestrians each
    assert "accepted gap, lane 2 from the kerb, median [s]" in section
    assert "### Per grid cell" in section and section.count("| 21.5 | 8 |") == 2
    assert "the condition that plays MPC runs crowds" not in report  # no MPC here
    assert "no episode has a one-on-one encounter" in report
    assert "could not be drawn" not in report
    assert outputs["figures"] == []  # the paper's figures are of one-on-one episodes
    per_cell = report.split("## Per condition\n")[1].split("\n## ")[0]
    (line,) = [line for line in per_cell.splitlines() if line.startswith("| 21.5 | 8 | OAC |")]
    assert line.split(" | ")[6:8] == ["-", "-"]  # no yield shares: who yielded is NULL
    assert (
        outputs["agents_csv"]
        .read_text()
        .splitlines()[0]
        .startswith("condition,d_front,speed,replicate,agent,role,")
    )


def test_the_examples_claims_are_not_judged_on_a_crowd():
    checks = check_example("paper", {}, {"vehicle": "mpc", "scenario": CROWD})
    assert [check.claim for check in checks] == list(EXAMPLE_CLAIMS)
    for check in checks:
        assert check.verdict == "cannot tell"
        assert "the condition that plays MPC runs crowds" in check.reason


def test_a_random_crowd_vehicle_gives_the_same_store_in_batches_and_one_by_one(tmp_path):
    """Each episode's draws are its own whatever its batch: so whatever the workers too.

    (The layer is registered in this process only, which worker processes started by
    another method than fork would not see: the batches stand in for the workers.)
    """
    config = crowd_config([Condition("noisy", {"vehicle": "noisy-crowd"})], episodes=2)
    with registered("noisy-crowd-vehicle", ("vehicle", "noisy-crowd", NoisyVelocityKeeping)):
        batched = run_experiment(config, tmp_path / "batched")
        single = run_experiment(config, tmp_path / "single", engine="single")
        run_experiment(
            crowd_config([Condition("noisy", {"vehicle": "vkc"})], episodes=2), tmp_path / "vkc"
        )
    assert (batched.ran, batched.failed) == (single.ran, single.failed) == (8, 0)
    assert rows_of(tmp_path / "batched") == rows_of(tmp_path / "single")
    assert agents_of(tmp_path / "batched") == agents_of(tmp_path / "single")
    noisy = [a["mean_speed"] for a in agents_of(tmp_path / "batched") if a["role"] == "vehicle"]
    plain = [a["mean_speed"] for a in agents_of(tmp_path / "vkc") if a["role"] == "vehicle"]
    assert noisy != plain  # the noise is drawn and applied


#: Two vehicles in each lane: the second of each follows the first.
FOLLOWING = {**CROWD, "vehicles_per_lane": 2}


def test_a_crowd_condition_gives_one_layer_per_vehicle_and_its_car_following(tmp_path):
    conditions = [
        Condition("mixed", {"vehicle": ["oac", "vkc", "idm", {"type": "oac"}]}),
        Condition("no-following", {"vehicle": "oac", "car_following": "none"}),
        Condition("oac", {"vehicle": "oac"}),
    ]
    config = dataclasses.replace(
        crowd_config(conditions, episodes=1), layers={"scenario": FOLLOWING}
    )
    summary = run_experiment(config, tmp_path)
    assert (summary.ran, summary.failed) == (12, 0)
    stored = stored_conditions(store.read_run(tmp_path)[0])
    assert stored["mixed"]["vehicle"] == ["oac", "vkc", "idm", "oac"]
    assert stored["mixed"]["car_following"] == "idm"  # the default, recorded
    assert stored["no-following"]["car_following"] == "none"
    agents = agents_of(tmp_path)
    layers = {a["agent"]: a["layer"] for a in agents if a["condition"] == "mixed"}
    assert layers == {
        "vehicle_0": "oac",
        "vehicle_1": "vkc",
        "vehicle_2": "idm",
        "vehicle_3": "oac",
    } | {f"pedestrian_{i}": "social_force" for i in range(4)}
    params = config.resolved().params()
    sampler = LayerSpec.of("scenario", FOLLOWING).build(params)
    for name, following in (("no-following", None), ("oac", "idm")):
        sim = CrowdSimulation.of_scenario(params, sampler, 1, car_following=following)
        rng = np.random.default_rng(scenario_seed(0, 11.5, 8.0, 0))
        sim.reset([0], [sampler.sample(rng, {"d_front": 11.5, "vehicle_speed": 8.0})])
        while sim.running[0]:
            sim.step()
        expected = [v["mean_speed"] for v in sim.metrics(0)["vehicles"]]
        key = (name, 11.5, 8.0, 0)
        got = [
            a["mean_speed"]
            for a in sorted(agents, key=lambda a: a["agent"])
            if tuple(a[k] for k in store.KEY_COLUMNS) == key and a["role"] == "vehicle"
        ]
        assert got == expected, name
    speeds = {
        name: [a["mean_speed"] for a in agents if a["condition"] == name and a["role"] == "vehicle"]
        for name in ("no-following", "oac")
    }
    assert speeds["no-following"] != speeds["oac"]  # the followers drive differently
    report = build_outputs(tmp_path)["report"].read_text()
    assert "| mixed | " in report and "[oac, vkc, idm, oac]" in report
    assert "car_following" in report.split("### Conditions")[1]


def test_the_base_layers_may_give_a_vehicle_list_and_the_car_following(tmp_path):
    config = dataclasses.replace(
        crowd_config([Condition("mixed", {}), Condition("oac", {"vehicle": "oac"})], episodes=1),
        layers={
            "scenario": FOLLOWING,
            "vehicle": ["oac", "vkc", "idm", "oac"],
            "car_following": "none",
        },
    )
    stored = config.resolved().as_dict()["conditions"]
    assert stored["mixed"]["vehicle"] == ["oac", "vkc", "idm", "oac"]
    assert stored["oac"]["vehicle"] == "oac"
    assert stored["mixed"]["car_following"] == stored["oac"]["car_following"] == "none"


def test_a_base_car_following_leaves_the_one_on_one_conditions_alone():
    conditions = [
        Condition("crowd", {"scenario": FOLLOWING}),
        Condition("paper", {"scenario": "paper_crossing"}),
    ]
    config = dataclasses.replace(
        crowd_config(conditions), layers={"car_following": "none", "vehicle": "oac"}
    )
    stored = config.resolved().as_dict()["conditions"]
    assert stored["crowd"]["car_following"] == "none"
    assert "car_following" not in stored["paper"]


def test_a_car_following_layer_that_cannot_be_built_is_named(tmp_path):
    bad = {"type": "policy", "checkpoint": str(tmp_path / "missing.npz")}
    for layers, named in (
        ({"car_following": bad}, 'car_following = vehicle "policy'),
        ({"vehicle": ["oac", bad]}, 'vehicle[1] = vehicle "policy'),
    ):
        with pytest.raises(ValueError, match=r"condition 'x': ") as error:
            crowd_config([Condition("x", layers)]).resolved()
        assert named in str(error.value) and "could not be built" in str(error.value)


@pytest.mark.parametrize(
    ("condition", "scenario", "message"),
    [
        (
            {"vehicle": ["oac", "vkc"]},
            FOLLOWING,
            r"condition 'x': vehicle = \[oac, vkc\]: 2 specs for the 4 vehicles of scenario",
        ),
        (
            {"vehicle": ["oac", "learned"]},
            CROWD,
            r"condition 'x': vehicle\[1\] = 'learned' takes RL actions",
        ),
        ({"vehicle": []}, CROWD, r"condition 'x': vehicle = \[\]: expected one spec"),
        (
            {"vehicle": ["oac", "nope"]},
            CROWD,
            r"condition 'x': vehicle\[1\]: .*'nope'",
        ),
        (
            {"car_following": "nope"},
            CROWD,
            r"condition 'x': car_following: .*'nope'.* \(or 'none' for no car following\)",
        ),
        (
            {"car_following": "learned"},
            CROWD,
            r"condition 'x': car_following = 'learned' takes RL actions",
        ),
        (
            {"vehicle": ["oac"]},
            "paper_crossing",
            r"condition 'x': vehicle = \[oac\]: a list of vehicle layers is for crowd "
            r"scenarios; scenario 'paper_crossing' has one vehicle",
        ),
        (
            {"car_following": "idm"},
            "paper_crossing",
            r"condition 'x': car_following = 'idm': a car-following layer is for crowd "
            r"scenarios",
        ),
        (
            {"car_folowing": "idm"},
            CROWD,
            r"unknown layer kind\(s\) \['car_folowing'\].*and car_following on a crowd",
        ),
    ],
)
def test_bad_vehicle_lists_and_car_following_are_refused(tmp_path, condition, scenario, message):
    config = dataclasses.replace(
        crowd_config([Condition("x", condition)]), layers={"scenario": scenario}
    )
    with pytest.raises(ValueError, match=message):
        run_experiment(config, tmp_path / "out")
    assert not (tmp_path / "out").exists()
