"""The batched MPC against B per-episode MPCs fed the same percepts."""

from __future__ import annotations

import dataclasses
import re
import warnings
from dataclasses import dataclass

import numpy as np
import piqp
import pytest

from tests.helpers import FakeFeed
from vpi_marl.batched.state import BatchedWorld, VehiclePercepts
from vpi_marl.batched.track import BatchedTrack
from vpi_marl.layers.mpc import ModelPredictiveControl
from vpi_marl.obstruction import ObstructionTest
from vpi_marl.params import Params, make_params
from vpi_marl.percepts import VehiclePercept
from vpi_marl.predictor_eval import scenarios
from vpi_marl.scenario import QUALITATIVE_SCENARIO, Scenario, sample_scenario
from vpi_marl.simulation import Simulation, build_layers

PRESETS = ("paper", "reference")
#: The fields of a vehicle percept after the pedestrian feed, in order.
PERCEPT_FIELDS = ("t", "s", "front", "v", "u", "desired_speed")


@pytest.mark.parametrize("preset", PRESETS)
def test_obstruction_mask_and_targets_on_a_batch_equal_them_row_by_row(preset):
    test = ObstructionTest(make_params(preset))
    rng = np.random.default_rng(7)
    points = rng.uniform(-1.0, 1.0, (5, 3, 15, 4)) * [5.0, 4.0, 0.5, 2.0] + [0.0, 1.6, 0.0, 0.0]
    mask, targets = test.mask(points), test.targets(points)
    assert mask.shape == targets.shape == (5, 3, 15)
    assert 0 < mask.sum() < mask.size
    for i in range(5):
        for j in range(3):
            assert np.array_equal(mask[i, j], test.mask(points[i, j]))
            assert np.array_equal(targets[i, j], test.targets(points[i, j]))


# -- recorded percepts ----------------------------------------------------------------------
@dataclass
class Snapshot:
    """What the per-episode MPC saw at one step of a simulated episode, and its answer."""

    t: float
    s: float
    front: float
    v: float
    u: float
    desired_speed: float
    current: np.ndarray  #: the observed pedestrian state (4,)
    predicted: np.ndarray  #: the predictor's output (prediction_steps, 4)
    command: float  #: the per-episode MPC's u in the simulation


def recorded_episode(params: Params, scenario: Scenario) -> tuple[list[Snapshot], int]:
    """Every control step of one MPC episode, and its ``mpc_infeasible_steps``."""
    layers = build_layers(params, vehicle="mpc")
    command = layers.vehicle.command
    steps: list[Snapshot] = []

    def recording(percept: VehiclePercept) -> float:
        u = command(percept)
        track = percept.pedestrian
        steps.append(
            Snapshot(
                percept.t,
                percept.s,
                percept.front,
                percept.v,
                percept.u,
                percept.desired_speed,
                track.current().copy(),
                track.predicted().copy(),
                u,
            )
        )
        return u

    layers.vehicle.command = recording  # before the simulation binds it
    sim = Simulation(params, layers)
    sim.reset(scenario)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no solver trouble in a recorded episode
        sim.run()
    return steps, sim.metrics()["mpc_infeasible_steps"]


def standing_in_front(params: Params, steps: int) -> list[Snapshot]:
    """A pedestrian standing in the lane at x = 0 ahead of a vehicle at 15 m/s: feasible
    from 45 m, infeasible (the fallback) from 8 m (tests/layers/test_mpc.py)."""
    current = np.array([0.0, 1.6, 0.0, 0.0])
    predicted = np.tile(current, (params.prediction_steps, 1))
    snaps = []
    for n in range(steps):
        front = -45.0 if n < steps // 2 else -8.0 + 0.1 * n
        s = front - params.front_overhang
        snaps.append(Snapshot(0.1 * n, s, front, 15.0, -1.0, 15.0, current, predicted, np.nan))
    return snaps


@dataclass
class Row:
    """A row's schedule: episodes (each a list of snapshots) separated by idle steps."""

    episodes: list[list[Snapshot]]
    idle_before: list[int]

    def timeline(self) -> list[tuple[int, Snapshot] | None]:
        """Per step: (episode index, snapshot), or None while the row is inactive."""
        out: list[tuple[int, Snapshot] | None] = []
        for e, (episode, idle) in enumerate(zip(self.episodes, self.idle_before, strict=True)):
            out += [None] * idle + [(e, snap) for snap in episode]
        return out


@pytest.fixture(scope="module", params=PRESETS)
def schedule(request):
    """(params, rows, per-episode fallback counts of the simulation): B = 8 rows of
    seeded grid episodes, the paper's qualitative example (it falls back) and a forced
    infeasible case; rows end at different steps, sit idle and start new episodes."""
    params = make_params(request.param)
    grid = scenarios(params, 9, seed=12)
    qualitative = sample_scenario(params, np.random.default_rng(3), QUALITATIVE_SCENARIO)
    recorded = [recorded_episode(params, scenario) for scenario in [qualitative, *grid]]
    episodes = [steps for steps, _ in recorded]
    forced = standing_in_front(params, 12)
    cut = [episode[:n] for episode, n in zip(episodes[2:6], (7, 40, 63, 85), strict=True)]
    rows = [
        Row([episodes[0]], [0]),
        Row([episodes[1], forced], [0, 0]),
        Row([cut[0], episodes[6]], [0, 5]),
        Row([cut[1], forced, episodes[7]], [3, 2, 1]),
        Row([cut[2]], [0]),
        Row([cut[3], cut[0]], [0, 0]),
        Row([episodes[8], forced], [10, 4]),
        Row([forced, episodes[9]], [0, 0]),
    ]
    counts = {id(steps): count for steps, count in recorded}
    return params, rows, counts


class ReplayPredictor:
    """A batched predictor that returns the recorded predictions of the current step."""

    def __init__(self) -> None:
        self.output: np.ndarray | None = None
        self.calls = 0

    def reset(self, rows: np.ndarray) -> None:
        pass

    def predict(self, history, length, horizon, dt):
        self.calls += 1
        return self.output


def test_batched_mpc_equals_the_per_episode_mpc_row_by_row(schedule):
    params, rows, counts = schedule
    num_envs = len(rows)
    timelines = [row.timeline() for row in rows]
    n_total = max(len(timeline) for timeline in timelines) + 3  # every row ends idle
    timelines = [timeline + [None] * (n_total - len(timeline)) for timeline in timelines]
    predictor = ReplayPredictor()
    track = BatchedTrack(predictor, "replay", params, num_envs)
    world = BatchedWorld.zeros(params, num_envs)
    batched = ModelPredictiveControl(params).batched(num_envs)
    singles = [ModelPredictiveControl(params) for _ in range(num_envs)]
    last = [row.episodes[0][0] for row in rows]  # an inactive row shows its last state
    episode_of = [-1] * num_envs
    seen = {"obstructed": 0, "fallback": 0, "inactive": 0, "solved": 0}
    worst = 0.0
    for k in range(n_total):
        entries = [timeline[k] for timeline in timelines]
        active = np.array([entry is not None for entry in entries])
        starts = [i for i, e in enumerate(entries) if e is not None and e[0] != episode_of[i]]
        for i, entry in enumerate(entries):
            if entry is not None:
                episode_of[i], last[i] = entry
        snaps = last
        if starts:
            track.reset(np.array(starts))
        current = np.array([snap.current for snap in snaps])
        world.ped_x[:, 0], world.ped_y[:, 0], world.ped_vx[:, 0], world.ped_vy[:, 0] = current.T
        track.observe(world, np.flatnonzero(active))
        predictor.output = np.array([snap.predicted for snap in snaps])[:, None]
        percepts = VehiclePercepts(
            track,
            *(np.array([[getattr(snap, f)] for snap in snaps]) for f in PERCEPT_FIELDS),
        )
        if starts:
            batched.reset(np.array(starts), percepts)
        for i in starts:
            singles[i].reset(single_percept(snaps[i]))
        calls = predictor.calls
        batched.active = active
        u = batched.command(percepts)
        assert u.shape == (num_envs, 1)
        near = [snap.front < snap.current[0] for snap in snaps]
        assert predictor.calls - calls == int(any(near[i] for i in np.flatnonzero(active)))
        for i, entry in enumerate(entries):
            if entry is None:
                assert u[i, 0] == 0.0
                seen["inactive"] += 1
                continue
            snap = entry[1]
            before = singles[i].infeasible_steps
            expected = singles[i].command(single_percept(snap))
            fell_back = singles[i].infeasible_steps > before
            if np.isnan(snap.command):  # standing_in_front: 45 m feasible, 8 m infeasible
                assert fell_back == (snap.front > -40.0)
            else:  # a simulated step: the replay is faithful
                assert expected == snap.command
            worst = max(worst, abs(u[i, 0] - expected))
            assert u[i, 0] == expected, f"row {i}, step {k}"
            assert batched.infeasible_steps[i] == singles[i].infeasible_steps
            assert batched.last_status[i] == singles[i].last_status
            assert batched.episode_metrics(i) == singles[i].episode_metrics()
            seen["fallback"] += fell_back
            seen["solved"] += not fell_back
            mask = ObstructionTest(params).mask(snap.predicted[: params.mpc_horizon])
            seen["obstructed"] += bool(near[i] and mask.any())
            episode = rows[i].episodes[entry[0]]
            if snap is episode[-1] and id(episode) in counts:  # a whole simulated episode
                assert batched.episode_metrics(i) == {"mpc_infeasible_steps": counts[id(episode)]}
    print(f"N = {params.mpc_horizon}: {seen}, max |u_batched - u_single| = {worst:.1e}")
    assert seen["obstructed"] >= 100 and seen["fallback"] >= 20
    assert seen["inactive"] >= 30 and seen["solved"] >= 500


def single_percept(snap: Snapshot) -> VehiclePercept:
    """The per-episode percept of ``snap``."""
    feed = FakeFeed(snap.current, snap.predicted)
    return VehiclePercept(feed, *(getattr(snap, f) for f in PERCEPT_FIELDS))


def batched_percepts(params: Params, snaps: list[list[Snapshot]]) -> VehiclePercepts:
    """The percepts of B rows of ``n_veh`` vehicles each (``snaps[i][j]``; a row's
    vehicles see its first vehicle's pedestrian)."""
    predictor = ReplayPredictor()
    predictor.output = np.array([row[0].predicted for row in snaps])[:, None]
    track = BatchedTrack(predictor, "replay", params, len(snaps))
    world = BatchedWorld.zeros(params, len(snaps))
    current = np.array([row[0].current for row in snaps])
    world.ped_x[:, 0], world.ped_y[:, 0], world.ped_vx[:, 0], world.ped_vy[:, 0] = current.T
    track.observe(world)
    fields = (
        np.array([[getattr(snap, f) for snap in row] for row in snaps]) for f in PERCEPT_FIELDS
    )
    return VehiclePercepts(track, *fields)


def test_each_vehicle_of_a_row_is_its_own_mpc(schedule):
    params, rows, _ = schedule
    episode, forced = rows[4].episodes[0], rows[1].episodes[1]
    with_pedestrian = dataclasses.replace(episode[10], current=episode[30].current)
    with_pedestrian.predicted = episode[30].predicted
    # Row 0: two vehicles at different states, one pedestrian; row 1: 8 m (falls back)
    # and 45 m (stops in time) from the pedestrian standing in the lane.
    snaps = [[episode[30], with_pedestrian], [forced[8], forced[2]]]
    batched = ModelPredictiveControl(params).batched(2, n_veh=2)
    u = batched.command(batched_percepts(params, snaps))
    assert batched.infeasible_steps.tolist() == [0, 1]
    for i, row in enumerate(snaps):
        for j, snap in enumerate(row):
            assert u[i, j] == ModelPredictiveControl(params).command(single_percept(snap))
    assert u[0, 0] != u[0, 1]


def _raising(self):
    raise RuntimeError("solver exploded")


def test_solver_trouble_warns_once_per_row_and_episode(monkeypatch, schedule):
    params, rows, _ = schedule
    snap = rows[0].episodes[0][0]
    percepts = batched_percepts(params, [[snap]] * 3)
    batched = ModelPredictiveControl(params).batched(3)
    monkeypatch.setattr(piqp.DenseSolver, "solve", _raising)
    fallback = max(params.u_min, snap.u + params.du_min * params.dt)
    messages = []
    for step in range(4):
        if step == 2:
            batched.reset(np.array([1]), percepts)
        batched.active = np.array([True, True, step != 1])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            u = batched.command(percepts)
        messages.append([str(w.message) for w in caught if w.category is RuntimeWarning])
        assert u[:, 0].tolist() == [fallback, fallback, 0.0 if step == 1 else fallback]
    assert [len(m) for m in messages] == [3, 0, 1, 0]
    assert messages[0][2].startswith("MPC in row 2 at t = 0.0 s: solver raised RuntimeError")
    assert messages[2][0].startswith("MPC in row 1 at t = 0.0 s: solver raised")
    assert batched.infeasible_steps.tolist() == [4, 2, 3]
    assert batched.last_status == ["error"] * 3
    assert [batched.episode_metrics(i) for i in range(3)] == [
        {"mpc_infeasible_steps": n} for n in (4, 2, 3)
    ]


@pytest.mark.parametrize(
    ("num_envs", "n_veh", "message"),
    [
        (0, 1, "num_envs = 0: must be an integer >= 1"),
        (2.0, 1, "num_envs = 2.0: must be an integer >= 1"),
        (2, 0, "n_veh = 0: must be an integer >= 1"),
        (2, True, "n_veh = True: must be an integer >= 1"),
    ],
)
def test_bad_batch_sizes_are_rejected(num_envs, n_veh, message):
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        ModelPredictiveControl(make_params()).batched(num_envs, n_veh)


def test_bad_active_masks_and_several_pedestrians_are_rejected(schedule):
    params, rows, _ = schedule
    percepts = batched_percepts(params, [[rows[0].episodes[0][0]]] * 2)
    batched = ModelPredictiveControl(params).batched(2)
    for active, described in (
        (np.ones(3, dtype=bool), "shape (3,) and dtype bool"),
        (np.ones(2), "shape (2,) and dtype float64"),
    ):
        batched.active = active
        with pytest.raises(ValueError, match=re.escape(f"active has {described}: must be")):
            batched.command(percepts)
    batched.active = np.ones(2, dtype=bool)
    two = BatchedTrack(ReplayPredictor(), "replay", params, 2, n_ped=2)
    two.observe(BatchedWorld.zeros(params, 2, n_ped=2))
    percepts.pedestrian = two
    with pytest.raises(ValueError, match=r"^n_ped = 2: the MPC avoids one pedestrian"):
        batched.command(percepts)
