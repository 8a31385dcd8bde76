"""The MPC vehicle controller (paper Sec. IV-C) against an independent model of its QP.

The oracle below is written from the paper (eqs. con_dis, con_terminal, con_vel,
con_acc, con_dacc, QP_problem) and docs/reference-notes ("MPC (code)"), not from the
project's condensed matrices: explicit variables u[0..N-1], s[0..N], v[0..N], the
dynamics as equality constraints, and the obstruction test re-derived per preset. It is
solved in CVXPY with an interior-point solver at tight tolerances, and the project's
PIQP solution must agree on u(k) to 1e-4, and on infeasibility.
"""

from __future__ import annotations

import importlib.util
import json
import re
import types
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import piqp
import pytest

from tests.helpers import FakeFeed, vehicle_percept
from vpi_marl import hookimpl, make_params, plugins, run_episode
from vpi_marl.layers.mpc import ModelPredictiveControl
from vpi_marl.params import Params
from vpi_marl.percepts import VehiclePercept
from vpi_marl.scenario import QUALITATIVE_SCENARIO, sample_scenario
from vpi_marl.simulation import Simulation, build_layers
from vpi_marl.world import World

cp = pytest.importorskip("cvxpy")

SOLVER = next((s for s in ("CLARABEL", "ECOS") if s in cp.installed_solvers()), None)
if SOLVER is None:  # pragma: no cover - depends on the environment
    pytest.skip("no high-accuracy CVXPY solver (CLARABEL or ECOS)", allow_module_level=True)
SOLVER_OPTIONS = {
    "CLARABEL": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
    "ECOS": {"abstol": 1e-10, "reltol": 1e-10, "feastol": 1e-10},
}[SOLVER]

PRESETS = ("paper", "reference")
U_TOLERANCE = 1e-4
FEASIBLE_PER_PRESET = 150  # 300 random feasible states in all
INFEASIBLE_PER_PRESET = 25
#: |feasibility margin| [m, m/s, m/s^2] below which a closed-loop state counts as
#: degenerate (no strictly feasible point, or almost none): solvers may then disagree.
DEGENERATE_MARGIN = 1e-4

#: The paper's qualitative example (Sec. VI): d_front,0, speed, tau_gap, v0.
QUALITATIVE = QUALITATIVE_SCENARIO

GOLDEN = json.loads((Path(__file__).parents[1] / "data" / "reference_mpc.json").read_text())


# -- the independent model ---------------------------------------------------------------
def front_overhang(p: Params) -> float:
    """Reference point s to front bumper: 4.5 m long, s 1.0 m ahead of the rear bumper."""
    return p.vehicle_length - p.rear_overhang


def obstruction_radius(preset: str, point: np.ndarray, p: Params) -> float:
    """The radius of the lane-obstruction test: R_p (paper), column 2 = v_x (reference)."""
    return float(point[2]) if preset == "reference" else p.ped_radius


def expected_targets(
    preset: str, p: Params, world: World, prediction: np.ndarray
) -> dict[int, float]:
    """{n: target(k+n)} for the obstructing steps n in 1..N (the index set of eq. con_dis).

    The prediction is used only while the front bumper has not reached the pedestrian's
    x; row n-1 of the predictor's output is the state n steps ahead.
    """
    if world.veh_s + front_overhang(p) >= world.ped_x:
        return {}
    targets = {}
    for n in range(1, p.mpc_horizon + 1):
        point = prediction[n - 1]
        r = obstruction_radius(preset, point, p)
        if point[1] + r > 0.0 and point[1] - r < p.lane_width:
            targets[n] = float(point[0]) - r
    return targets


@dataclass
class Oracle:
    """CVXPY's answer: its status, u(k), and whether an obstacle row is binding."""

    status: str
    u0: float | None
    obstacle_active: bool


def constraints_and_variables(
    p: Params, s0: float, v0: float, u_prev: float, targets: dict[int, float], slack=0.0
):
    """Eqs. vehicle_dynamics, con_dis, con_terminal, con_vel, con_acc, con_dacc.

    Every inequality is tightened by ``slack`` (0 for the QP itself; a variable for the
    feasibility margin). Returns (u, s, v, bound constraints, obstacle constraints).
    """
    n_h, dt = p.mpc_horizon, p.dt
    decay = 1.0 - p.drag * dt / p.vehicle_mass
    u = cp.Variable(n_h)
    s = cp.Variable(n_h + 1)
    v = cp.Variable(n_h + 1)
    rate = [u[0] - u_prev] + ([u[1:] - u[:-1]] if n_h > 1 else [])
    bounds = [
        s[0] == s0,
        v[0] == v0,
        v[1:] == decay * v[:-1] + dt * u,
        s[1:] == s[:-1] + dt * v[:-1],
        v[1:] - p.v_min >= slack,
        p.v_max - v[1:] >= slack,
        u - p.u_min >= slack,
        p.u_max - u >= slack,
    ]
    for du in rate:
        bounds += [du - p.du_min * dt >= slack, p.du_max * dt - du >= slack]
    obstacle = []
    margin = front_overhang(p) + p.d_safe
    if targets:
        steps = np.array(sorted(targets))
        values = np.array([targets[n] for n in steps])
        obstacle.append(values - s[steps] - margin >= slack)
    if n_h in targets:
        slope = p.v_max / (2.0 * abs(p.u_min))
        obstacle.append(
            targets[n_h] - (s[n_h] + front_overhang(p)) - (slope * v[n_h] + p.d_safe) >= slack
        )
    return u, s, v, bounds, obstacle


def paper_qp(
    p: Params, s0: float, v0: float, u_prev: float, v_ref: float, targets: dict[int, float]
) -> Oracle:
    """Eq. QP_problem, solved by CVXPY."""
    u, _, v, bounds, obstacle = constraints_and_variables(p, s0, v0, u_prev, targets)
    cost = p.w_v * cp.sum_squares(v[1:] - v_ref) + p.w_u * cp.sum_squares(u)
    problem = cp.Problem(cp.Minimize(cost), bounds + obstacle)
    problem.solve(solver=SOLVER, **SOLVER_OPTIONS)
    if problem.status != cp.OPTIMAL:
        return Oracle(problem.status, None, False)
    active = any(np.max(np.atleast_1d(c.dual_value)) > 1e-6 for c in obstacle)
    return Oracle(problem.status, float(u.value[0]), active)


def feasibility_margin(
    p: Params, s0: float, v0: float, u_prev: float, targets: dict[int, float]
) -> float:
    """max t such that every inequality holds with slack t (t <= 1): < 0 iff infeasible."""
    t = cp.Variable()
    *_, bounds, obstacle = constraints_and_variables(p, s0, v0, u_prev, targets, slack=t)
    problem = cp.Problem(cp.Maximize(t), [*bounds, *obstacle, t <= 1.0])
    problem.solve(solver=SOLVER, **SOLVER_OPTIONS)
    return float(t.value)


def fallback(p: Params, u_prev: float) -> float:
    """The paper's fallback: maximum deceleration within the rate limit."""
    return max(p.u_min, u_prev + p.du_min * p.dt)


# -- random states ------------------------------------------------------------------------
def world_of(p: Params, seen: VehiclePercept) -> World:
    """The world as the controller saw it through ``seen``."""
    track = seen.pedestrian
    return World(
        p,
        t=seen.t,
        ped_x=track.x,
        ped_y=track.y,
        ped_vx=track.vx,
        ped_vy=track.vy,
        veh_s=seen.s,
        veh_v=seen.v,
        veh_u=seen.u,
        veh_desired_speed=seen.desired_speed,
    )


@dataclass
class Case:
    world: World
    feed: FakeFeed
    mode: str
    targets: dict[int, float]
    oracle: Oracle


def random_state(rng: np.random.Generator, p: Params) -> tuple[World, FakeFeed, str]:
    """A random vehicle state and a random (not necessarily constant-velocity) prediction."""
    n_pred = p.prediction_steps
    ahead = np.arange(1, n_pred + 1) * p.dt
    mode = str(rng.choice(["crossing", "scattered", "clear", "passed"], p=[0.45, 0.25, 0.15, 0.15]))
    ped_x = rng.uniform(-1.0, 1.0)
    v = rng.uniform(0.0, 15.0)
    if mode == "passed":  # front bumper at or past the pedestrian's x: prediction unused
        front = ped_x + rng.uniform(0.0, 10.0)
    elif rng.random() < 0.3:
        front = ped_x - rng.uniform(2.0, 50.0)
    else:  # mostly between "cannot stop in time" and "does not need to brake"
        front = ped_x - rng.uniform(2.0, 8.0) - v * rng.uniform(0.5, 4.0)
    v_ref = rng.uniform(0.0, 15.0)
    u_prev = rng.uniform(-7.0, 7.0) if rng.random() < 0.2 else rng.uniform(-3.0, 3.0)
    prediction = np.empty((n_pred, 4))
    if mode in ("crossing", "passed"):
        y0 = rng.uniform(-3.0, 5.0) if mode == "crossing" else rng.uniform(0.3, 2.9)
        vx = rng.uniform(-0.3, 0.3)
        vy = rng.uniform(-2.5, 2.5) if mode == "crossing" else 0.0
        prediction[:, 0] = ped_x + ahead * vx
        prediction[:, 1] = y0 + ahead * vy
        prediction[:, 2], prediction[:, 3] = vx, vy
    elif mode == "scattered":  # an arbitrary predictor: any pattern of steps in the lane
        prediction[:, 0] = ped_x + rng.uniform(-1.5, 1.5, n_pred)
        prediction[:, 1] = rng.uniform(-2.0, 5.0, n_pred)
        prediction[:, 2] = rng.uniform(-0.5, 0.5, n_pred)
        prediction[:, 3] = rng.uniform(-2.0, 2.0, n_pred)
    else:  # clear: every point at least 1 m outside the lane (|r| <= 0.5)
        below = rng.random() < 0.5
        prediction[:, 0] = ped_x + rng.uniform(-1.0, 1.0, n_pred)
        prediction[:, 1] = (
            rng.uniform(-6.0, -1.0, n_pred) if below else rng.uniform(4.2, 9.0, n_pred)
        )
        prediction[:, 2] = rng.uniform(-0.5, 0.5, n_pred)
        prediction[:, 3] = rng.uniform(-2.0, 2.0, n_pred)
    current = np.array([ped_x, prediction[0, 1], prediction[0, 2], prediction[0, 3]])
    world = World(
        p,
        t=1.0,
        k=10,
        ped_x=ped_x,
        ped_y=float(current[1]),
        ped_vx=float(current[2]),
        ped_vy=float(current[3]),
        veh_s=front - front_overhang(p),
        veh_v=v,
        veh_u=u_prev,
        veh_desired_speed=v_ref,
    )
    return world, FakeFeed(current, prediction), mode


@pytest.fixture(scope="module", params=PRESETS)
def random_cases(request):
    """(preset, params, feasible cases, infeasible cases), seeded."""
    preset = request.param
    p = make_params(preset)
    rng = np.random.default_rng(20200 + PRESETS.index(preset))
    feasible: list[Case] = []
    infeasible: list[Case] = []
    for _ in range(20 * FEASIBLE_PER_PRESET):
        if len(feasible) == FEASIBLE_PER_PRESET and len(infeasible) >= INFEASIBLE_PER_PRESET:
            break
        world, feed, mode = random_state(rng, p)
        targets = expected_targets(preset, p, world, feed.predicted())
        oracle = paper_qp(
            p, world.veh_s, world.veh_v, world.veh_u, world.veh_desired_speed, targets
        )
        case = Case(world, feed, mode, targets, oracle)
        if oracle.status == cp.OPTIMAL:
            if len(feasible) < FEASIBLE_PER_PRESET:
                feasible.append(case)
        elif oracle.status == cp.INFEASIBLE:
            infeasible.append(case)
        else:  # pragma: no cover - an inaccurate solve is neither oracle nor counter-example
            continue
    assert len(feasible) == FEASIBLE_PER_PRESET
    assert len(infeasible) >= INFEASIBLE_PER_PRESET
    return preset, p, feasible, infeasible


def test_random_states_cover_every_kind_of_instance(random_cases):
    preset, p, feasible, infeasible = random_cases
    assert p.mpc_horizon == {"paper": 15, "reference": 30}[preset]
    assert front_overhang(p) == pytest.approx(3.5)
    free = [c for c in feasible if not c.targets]
    obstructed = [c for c in feasible if c.targets]
    terminal = [c for c in feasible if p.mpc_horizon in c.targets]
    active = [c for c in feasible if c.oracle.obstacle_active]
    passed = [c for c in feasible if c.mode == "passed"]
    assert len(free) >= 30 and len(obstructed) >= 50 and len(terminal) >= 15
    assert len(active) >= 15, "too few states where a distance/terminal row binds"
    assert len(passed) >= 10
    assert sum(bool(c.targets) for c in infeasible) >= 15  # mostly "cannot stop in time"


def test_piqp_u0_matches_the_paper_qp_on_random_feasible_states(random_cases):
    _, p, feasible, _ = random_cases
    controller = ModelPredictiveControl(p)  # one controller, reused like in an episode
    worst = 0.0
    for i, case in enumerate(feasible):
        u = controller.command(vehicle_percept(case.world, case.feed))
        assert controller.infeasible_steps == 0, f"case {i} ({case.mode}): PIQP fell back"
        assert controller.last_status == "solved"
        assert u == pytest.approx(case.oracle.u0, abs=U_TOLERANCE), f"case {i} ({case.mode})"
        worst = max(worst, abs(u - case.oracle.u0))
    print(f"max |u0_PIQP - u0_CVXPY| = {worst:.2e} over {len(feasible)} states")


def test_both_report_infeasible_on_random_infeasible_states(random_cases):
    _, p, _, infeasible = random_cases
    controller = ModelPredictiveControl(p)
    for i, case in enumerate(infeasible):
        before = controller.infeasible_steps
        u = controller.command(vehicle_percept(case.world, case.feed))
        assert controller.infeasible_steps == before + 1, f"case {i} ({case.mode}) solved"
        assert controller.last_status != "solved"
        assert u == fallback(p, case.world.veh_u)
    assert controller.episode_metrics() == {"mpc_infeasible_steps": len(infeasible)}


@pytest.mark.parametrize("preset", PRESETS)
def test_pedestrian_a_few_metres_ahead_of_a_fast_vehicle_is_infeasible(preset):
    p = make_params(preset)
    n_pred = p.prediction_steps
    prediction = np.tile([0.0, 1.6, 0.0, 0.0], (n_pred, 1))  # standing in the lane at x = 0
    world = World(
        p, ped_x=0.0, ped_y=1.6, veh_s=-8.0 - 3.5, veh_v=15.0, veh_u=-1.0, veh_desired_speed=15.0
    )
    targets = expected_targets(preset, p, world, prediction)
    assert sorted(targets) == list(range(1, p.mpc_horizon + 1))
    oracle = paper_qp(p, world.veh_s, world.veh_v, world.veh_u, 15.0, targets)
    assert oracle.status == cp.INFEASIBLE
    controller = ModelPredictiveControl(p)
    u = controller.command(vehicle_percept(world, FakeFeed(prediction[0], prediction)))
    assert controller.episode_metrics() == {"mpc_infeasible_steps": 1}
    assert u == fallback(p, -1.0) == -1.5
    # The same pedestrian 45 m ahead leaves room to stop: the QP is feasible and agrees.
    world.veh_s = -45.0 - 3.5
    oracle = paper_qp(p, world.veh_s, world.veh_v, world.veh_u, 15.0, targets)
    assert oracle.status == cp.OPTIMAL and oracle.obstacle_active
    assert controller.command(
        vehicle_percept(world, FakeFeed(prediction[0], prediction))
    ) == pytest.approx(oracle.u0, abs=U_TOLERANCE)
    assert controller.infeasible_steps == 1


# -- closed-loop states ---------------------------------------------------------------------
@dataclass
class StepRecord:
    world: World
    prediction: np.ndarray
    u: float
    fell_back: bool


class RecordingMPC:
    """The project's MPC, recording what it saw and what it returned at every step."""

    instances: list[RecordingMPC] = []  # noqa: RUF012 - a registry for the tests

    def __init__(self, params: Params) -> None:
        self.params = params
        self.inner = ModelPredictiveControl(params)
        self.log: list[StepRecord] = []
        RecordingMPC.instances.append(self)

    def reset(self, seen: VehiclePercept) -> None:
        self.inner.reset(seen)
        self.log = []

    def command(self, seen: VehiclePercept) -> float:
        before = self.inner.infeasible_steps
        u = self.inner.command(seen)
        fell_back = self.inner.infeasible_steps > before
        prediction = seen.pedestrian.predicted().copy()
        self.log.append(StepRecord(world_of(self.params, seen), prediction, u, fell_back))
        return u

    def episode_metrics(self):
        return self.inner.episode_metrics()


class StandingInLanePredictor:
    """Always predicts the pedestrian standing still in the middle of the lane at x = 0."""

    def __init__(self, params: Params) -> None:
        self.lane_centre = 0.5 * params.lane_width

    def reset(self) -> None:
        pass

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        out = np.zeros((horizon, 4))
        out[:, 1] = self.lane_centre
        return out


class FarAwayPredictor:
    """Always predicts the pedestrian standing far from the road."""

    def __init__(self, params: Params) -> None:
        pass

    def reset(self) -> None:
        pass

    def predict(self, history: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        out = np.zeros((horizon, 4))
        out[:, 0], out[:, 1] = 100.0, -50.0
        return out


@hookimpl
def register_predictors(register):
    register("test_mpc_standing_in_lane", StandingInLanePredictor)
    register("test_mpc_far_away", FarAwayPredictor)


@hookimpl
def register_vehicle_controllers(register):
    register("test_mpc_recording", RecordingMPC)


@pytest.fixture(scope="module")
def mpc_test_layers():
    name = plugins.register_plugin(
        types.SimpleNamespace(
            register_predictors=register_predictors,
            register_vehicle_controllers=register_vehicle_controllers,
        ),
        name="test_mpc_layers",
    )
    try:
        yield
    finally:
        plugins.unregister_plugin(name)


def recorded_episode(preset: str, options: dict, **kwargs):
    RecordingMPC.instances.clear()
    result = run_episode(preset, vehicle="test_mpc_recording", options=options, **kwargs)
    (recorder,) = RecordingMPC.instances
    return result, recorder.log


GOLDEN_SECOND = {"d_front": 21.5, "vehicle_speed": 6.0, "gap_threshold": 2.0}
CLOSED_LOOP = [
    ("paper", QUALITATIVE),
    ("reference", QUALITATIVE),
    ("reference", {**GOLDEN_SECOND, "ped_desired_speed": 1.4}),
]
CLOSED_LOOP_IDS = ["paper-qualitative", "reference-qualitative", "reference-golden-21.5m-6ms"]


@pytest.mark.parametrize(("preset", "options"), CLOSED_LOOP, ids=CLOSED_LOOP_IDS)
def test_piqp_matches_the_paper_qp_along_closed_loop_episodes(mpc_test_layers, preset, options):
    """Every step of an MPC episode: PIQP and CVXPY agree on u(k) or on infeasibility.

    Closed-loop states are often degenerate (the vehicle held exactly at a distance or a
    speed bound), so a disagreement is accepted only where the QP has no strictly
    feasible point with a margin of DEGENERATE_MARGIN; those steps are reported.
    """
    p = make_params(preset)
    result, log = recorded_episode(preset, options)
    assert len(log) == result.metrics["steps"]
    assert result.metrics["mpc_infeasible_steps"] == sum(r.fell_back for r in log)
    compared = active = 0
    degenerate = []
    for k, record in enumerate(log):
        w = record.world
        targets = expected_targets(preset, p, w, record.prediction)
        oracle = paper_qp(p, w.veh_s, w.veh_v, w.veh_u, w.veh_desired_speed, targets)
        if record.fell_back:
            assert record.u == fallback(p, w.veh_u), f"step {k}"
        agree = (oracle.status == cp.OPTIMAL) != record.fell_back and (
            record.fell_back or abs(record.u - oracle.u0) <= U_TOLERANCE
        )
        if not agree:
            margin = feasibility_margin(p, w.veh_s, w.veh_v, w.veh_u, targets)
            assert abs(margin) < DEGENERATE_MARGIN, (
                f"step {k} (t = {w.t:.1f} s): CVXPY {oracle.status} u0 = {oracle.u0}, "
                f"PIQP {'fallback' if record.fell_back else 'solved'} u = {record.u}, "
                f"feasibility margin {margin:.3g}"
            )
            degenerate.append((k, oracle.status, record.fell_back, margin))
            continue
        compared += 1
        active += oracle.obstacle_active
    print(
        f"{preset} {options}: {compared} steps agree ({active} with a binding obstacle row);"
        f" degenerate disagreements (step, CVXPY status, PIQP fell back, margin): {degenerate}"
    )
    assert active >= 3
    assert len(degenerate) <= 3


def unconstrained_minimiser(
    p: Params, s0: float, v0: float, u_prev: float, v_ref: float, targets: dict[int, float]
) -> tuple[float, float]:
    """u(k) minimising eq. QP_problem's cost under the dynamics alone (CVXPY), and its
    margin: the smallest slack of the QP's inequalities at that point (< 0: one fails)."""
    u, _, v, bounds, obstacle = constraints_and_variables(p, s0, v0, u_prev, targets)
    cost = p.w_v * cp.sum_squares(v[1:] - v_ref) + p.w_u * cp.sum_squares(u)
    problem = cp.Problem(cp.Minimize(cost), bounds[:4])  # s(k), v(k) and the dynamics
    problem.solve(solver=SOLVER, **SOLVER_OPTIONS)
    slack = min(-float(np.max(c.expr.value)) for c in [*bounds[4:], *obstacle])
    return float(u.value[0]), slack


@pytest.mark.parametrize(("preset", "options"), CLOSED_LOOP, ids=CLOSED_LOOP_IDS)
def test_the_unconstrained_optimum_is_taken_exactly_where_it_is_feasible(
    mpc_test_layers, preset, options
):
    """Where the cost's minimiser satisfies every constraint it is the QP's solution, and
    the controller returns it without a PIQP solve; elsewhere PIQP solves the step."""
    p = make_params(preset)
    _, log = recorded_episode(preset, options)
    controller = ModelPredictiveControl(p)
    solves = []
    solve_row = controller.solve_row
    controller.solve_row = lambda *args: solves.append(args) or solve_row(*args)
    taken = worst = 0.0
    for k, record in enumerate(log):
        w = record.world
        targets = expected_targets(preset, p, w, record.prediction)
        u_free, margin = unconstrained_minimiser(
            p, w.veh_s, w.veh_v, w.veh_u, w.veh_desired_speed, targets
        )
        if abs(margin) < 1e-7:  # on a constraint's boundary: either answer is right
            continue
        before = len(solves)
        feed = FakeFeed([w.ped_x, w.ped_y, w.ped_vx, w.ped_vy], record.prediction)
        u = controller.command(vehicle_percept(w, feed))
        if margin > 0.0:
            assert len(solves) == before, f"step {k}: PIQP solved a free optimum"
            assert u == pytest.approx(u_free, abs=1e-8), f"step {k}"
            taken += 1
            worst = max(worst, abs(u - u_free))
        else:
            assert len(solves) == before + 1, f"step {k}: a violated optimum was taken"
    print(f"{preset} {options}: {taken:.0f} of {len(log)} steps exact, max |du0| {worst:.1e}")
    assert taken >= 10 and len(solves) >= 3


# -- golden episodes (published reference code, SCS) -----------------------------------------
def _golden_id(episode):
    return f"x0={episode['x0']}-v0={episode['v0']}-gap={episode['thr_gap']}"


@pytest.mark.parametrize("episode", GOLDEN, ids=_golden_id)
def test_reference_preset_reproduces_the_golden_mpc_outcomes(episode):
    assert episode["method"] == "mpc"
    options = {
        "d_front": -episode["x0"] - 3.5,
        "vehicle_speed": episode["v0"],
        "gap_threshold": episode["thr_gap"],
        "ped_desired_speed": episode["vd"],
    }
    result = run_episode(preset="reference", vehicle="mpc", options=options, record=True)
    metrics = result.metrics
    steps = episode["steps"]
    expected_start = next(row["t"] for row in steps if row["ped_state"] == "cross")
    own_start = next(row["t"] for row in result.trajectory if row["ped_state"] == "cross")
    assert metrics["crossing_start_time"] == pytest.approx(own_start)
    assert metrics["crossing_start_time"] == pytest.approx(expected_start, abs=0.2)
    expected_min_speed = min([episode["v0"]] + [row["veh"][1] for row in steps])
    assert metrics["min_vehicle_speed"] == pytest.approx(expected_min_speed, abs=0.3)
    assert metrics["collided"] == episode["collided"]


# -- the paper's qualitative example ----------------------------------------------------------
@pytest.mark.parametrize("preset", PRESETS)
def test_qualitative_example_vehicle_stops_and_pedestrian_crosses_in_front(preset):
    p = make_params(preset)
    result = run_episode(preset, vehicle="mpc", options=QUALITATIVE, record=True)
    metrics = result.metrics
    rows = result.trajectory
    print(
        f"{preset}: crossing starts at {metrics['crossing_start_time']:.1f} s, min speed "
        f"{metrics['min_vehicle_speed']:.3g} m/s, min distance {metrics['min_distance']:.3f} m,"
        f" fallback steps {metrics['mpc_infeasible_steps']}"
    )
    assert not metrics["collided"]
    assert metrics["steps"] == p.n_steps
    assert abs(metrics["min_vehicle_speed"]) < 0.05
    assert metrics["crossing_start_time"] == pytest.approx(2.2, abs=0.5)
    assert metrics["final_ped_state"] == "finish"
    in_lane = [row for row in rows if -p.ped_radius < row["ped"][1] < p.lane_width + p.ped_radius]
    assert in_lane, "the pedestrian never crossed the vehicle's lane"
    # The vehicle has stopped before the pedestrian steps into its lane...
    stop_time = next(row["t"] for row in rows if row["veh"][1] < 0.05)
    assert stop_time <= in_lane[0]["t"]
    # ...and its front bumper stays behind the crossing line while the pedestrian is in it.
    fronts = [row["veh"][0] + front_overhang(p) for row in in_lane]
    assert max(fronts) < 0.0, "the vehicle's front bumper reached x = 0 during the crossing"
    print(
        f"{preset}: stopped at {stop_time:.1f} s, pedestrian in the lane from "
        f"{in_lane[0]['t']:.1f} s to {in_lane[-1]['t']:.1f} s; meanwhile front bumper <= "
        f"{max(fronts):.2f} m, speed <= {max(row['veh'][1] for row in in_lane):.2f} m/s"
    )


# -- fallback and robustness ------------------------------------------------------------------
@pytest.mark.parametrize("preset", PRESETS)
def test_infeasible_steps_are_counted_in_the_episode_metrics(preset):
    result = run_episode(preset, vehicle="mpc", options=QUALITATIVE)
    assert result.metrics["mpc_infeasible_steps"] > 0


def _raising(error):
    def solve(self):
        raise error

    return solve


def _nan_result(self):
    return types.SimpleNamespace(x=np.full(60, np.nan))


def _run_counting_warnings(preset, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = run_episode(preset, vehicle="mpc", options=QUALITATIVE, record=True, **kwargs)
    runtime = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    return result, runtime


def _assert_fell_back_at_every_step(p, result):
    metrics = result.metrics
    assert metrics["steps"] == p.n_steps  # the episode ran to the end
    assert metrics["mpc_infeasible_steps"] == metrics["steps"]
    # The applied command follows the fallback (then the actuator's speed clipping).
    u_prev, checked = 0.0, 0
    for row in result.trajectory:
        v_before = (row["veh"][1] - p.dt * row["u"]) / (1.0 - p.drag * p.dt / p.vehicle_mass)
        if v_before > 1.0:  # far from the speed clipping at v = 0
            assert row["u"] == pytest.approx(fallback(p, u_prev))
            checked += 1
        u_prev = row["u"]
    assert checked >= 10


@pytest.mark.parametrize("preset", PRESETS)
def test_solver_exception_falls_back_counts_and_warns_once_per_episode(monkeypatch, preset):
    p = make_params(preset)
    monkeypatch.setattr(piqp.DenseSolver, "solve", _raising(RuntimeError("solver exploded")))
    result, runtime = _run_counting_warnings(preset)
    _assert_fell_back_at_every_step(p, result)
    assert len(runtime) == 1
    assert "solver exploded" in str(runtime[0].message)
    assert "RuntimeError" in str(runtime[0].message)


@pytest.mark.parametrize("preset", PRESETS)
def test_nan_solution_falls_back_counts_and_warns_once_per_episode(monkeypatch, preset):
    p = make_params(preset)
    monkeypatch.setattr(piqp.DenseSolver, "result", property(_nan_result))
    result, runtime = _run_counting_warnings(preset)
    _assert_fell_back_at_every_step(p, result)
    assert len(runtime) == 1
    assert "non-finite" in str(runtime[0].message)


def test_warning_is_issued_again_in_the_next_episode_of_the_same_controller(monkeypatch):
    p = make_params("reference")
    monkeypatch.setattr(piqp.DenseSolver, "solve", _raising(ValueError("bad")))
    layers = build_layers(p, vehicle="mpc")
    sim = Simulation(p, layers)
    counts = []
    for seed in (1, 2):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            rng = np.random.default_rng(seed)
            sim.reset(sample_scenario(p, rng, QUALITATIVE), rng)
            for _ in range(p.n_steps):
                if sim.step():
                    break
        counts.append(sum(issubclass(w.category, RuntimeWarning) for w in caught))
        assert sim.metrics()["mpc_infeasible_steps"] == sim.metrics()["steps"]
    assert counts == [1, 1]


# -- the obstruction targets come from the configured predictor --------------------------------
@pytest.mark.parametrize("preset", PRESETS)
def test_mpc_stops_for_a_predictor_that_puts_the_pedestrian_in_the_lane(mpc_test_layers, preset):
    p = make_params(preset)
    options = {"d_front": 21.5, "vehicle_speed": 10.0, "gap_threshold": 1e6}
    result = run_episode(
        preset, vehicle="mpc", predictor="test_mpc_standing_in_lane", options=options, record=True
    )
    metrics = result.metrics
    rows = result.trajectory
    assert not metrics["collided"]
    assert metrics["min_vehicle_speed"] < 0.05
    assert rows[-1]["veh"][1] < 0.05
    assert max(row["veh"][0] + front_overhang(p) for row in rows) < 0.0
    # It stopped for the prediction alone: the real pedestrian was still off the road.
    stop = next(k for k, row in enumerate(rows) if row["veh"][1] < 0.05)
    assert all(row["ped"][1] < 0.0 for row in rows[: stop + 1])


@pytest.mark.parametrize("preset", PRESETS)
def test_mpc_keeps_its_speed_for_a_predictor_that_puts_the_pedestrian_far_away(
    mpc_test_layers, preset
):
    p = make_params(preset)
    options = {"d_front": 21.5, "vehicle_speed": 10.0, "gap_threshold": 1e6}
    result = run_episode(
        preset, vehicle="mpc", predictor="test_mpc_far_away", options=options, record=True
    )
    metrics = result.metrics
    assert not metrics["collided"]
    assert metrics["mpc_infeasible_steps"] == 0
    assert metrics["min_vehicle_speed"] > 9.5
    assert result.trajectory[-1]["veh"][0] + front_overhang(p) > 0.0  # drove past x = 0


# -- bad input ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"mpc_horizon": 0}, "mpc_horizon = 0"),
        ({"mpc_horizon": -3}, "mpc_horizon = -3"),
        ({"u_min": 0.0, "u_max": 0.0}, "u_min = 0.0 must be < u_max = 0.0"),
        ({"u_min": 3.0, "u_max": 2.0}, "u_min = 3.0"),
        ({"w_v": -1.0}, "w_v = -1.0"),
        ({"w_u": -0.5}, "w_u = -0.5"),
        ({"d_safe": -0.1}, "d_safe = -0.1"),
    ],
)
def test_bad_mpc_parameters_are_rejected(overrides, message):
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        ModelPredictiveControl(make_params("paper", **overrides))


def test_mpc_rejects_a_non_negative_u_min():
    with pytest.raises(ValueError, match=r"^u_min = 0\.0: the MPC needs u_min < 0"):
        ModelPredictiveControl(make_params("paper", u_min=0.0))


def test_mpc_horizon_beyond_the_prediction_is_rejected_by_the_controller():
    make_params("paper", mpc_horizon=40)  # valid on its own...
    with pytest.raises(ValueError, match=r"mpc_horizon = 40 exceeds prediction_steps = 15"):
        run_episode(vehicle="mpc", mpc_horizon=40)  # ...but the MPC needs a 40-step prediction
    ModelPredictiveControl(make_params("paper", mpc_horizon=40, prediction_steps=40))


def _benchmark_module(name):
    path = Path(__file__).parents[2] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_benchmarks_reference_formulation_agrees_with_the_oracle(random_cases):
    """benchmarks/reference_mpc.py (the reference code's way, used by make bench)."""
    solve_reference_qp = _benchmark_module("reference_mpc").solve_reference_qp
    _, p, feasible, infeasible = random_cases
    n_h = p.mpc_horizon

    def arrays(targets):
        if not targets:
            return None, None
        values = np.zeros(n_h)
        flags = np.zeros(n_h, dtype=bool)
        for n, target in targets.items():
            values[n - 1], flags[n - 1] = target, True
        return values, flags

    for case in feasible[:20] + infeasible[:5]:
        w = case.world
        u = solve_reference_qp(
            p,
            w.veh_s,
            w.veh_v,
            w.veh_u,
            w.veh_desired_speed,
            *arrays(case.targets),
            solver=SOLVER,
            **SOLVER_OPTIONS,
        )
        if case.oracle.u0 is None:
            assert u is None
        else:
            assert u == pytest.approx(case.oracle.u0, abs=1e-6)
