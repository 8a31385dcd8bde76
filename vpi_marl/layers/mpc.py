"""Vehicle interaction: model predictive control, solved with PIQP (paper Sec. IV-C, eq. 17).

The QP is condensed onto the N controls u(k)..u(k+N-1): with a = 1 - alpha dt / M,
v(k+n) = a^n v(k) + dt sum_j a^(n-1-j) u(k+j) and s(k+n) = s(k) + dt sum_{m<n} v(k+m),
so speeds and positions are affine in u. It is built once per controller (the Hessian
and the constraint matrix never change) and only the cost vector and the constraint
bounds are updated each step:

* cost sum_{n=1..N} w_v (v(k+n) - v_0,veh)^2 + sum_{n=0..N-1} w_u u(k+n)^2;
* speed v_min <= v(k+n) <= v_max (eq. 14), command u_min <= u <= u_max (eq. 15) and rate
  du_min dt <= u(k+n) - u(k+n-1) <= du_max dt, relative to the applied u(k-1) (eq. 16);
* distance (eq. 12), for every step n whose predicted pedestrian state obstructs the lane:
  target(k+n) - s(k+n) >= front_overhang + d_safe;
* terminal (eq. 13), if the last predicted state obstructs the lane:
  target(k+N) - (s(k+N) + front_overhang) >= v_max / (2 |u_min|) v(k+N) + d_safe.

The cost is strictly convex, so where its unconstrained minimiser -P^-1 c (linear in v(k)
and v_0,veh, its coefficients computed once) satisfies every constraint, it is the QP's
solution and is taken without a solve (:meth:`MPCProblem.unconstrained`; about 4 steps
in 5 of the paper's grid, most of them with no obstruction). PIQP solves the others.

The obstruction targets come from whichever predictor is configured, through
``PredictionFeed.predicted()``, and only while the front bumper has not reached the
observed pedestrian's x. When PIQP reports anything but solved (or raises, or returns NaN), the
paper's fallback applies: maximum deceleration within the rate limit,
max(u_min, u(k-1) + du_min dt); those steps are counted (``mpc_infeasible_steps``).

Two PIQP problems are set up once per controller: one with every row, used when some
predicted state obstructs the lane, and one without the distance and terminal rows, used
otherwise (most steps; fewer rows, fewer iterations). PIQP's dense interface is used:
for these sizes (N = 15 or 30) it is faster than the sparse one (see
docs/performance.md). PIQP's Python interface has no warm start (it is an interior
point method); an absent obstacle row is a large finite bound, because PIQP drops rows
whose bounds are both infinite at setup.

The cost weights are the preset's ``w_v`` and ``w_u`` unless the layer's settings give
others (:class:`MPCSettings`, ``mpc:w_u=0.3``), so a tuned MPC runs next to the paper's
in one experiment; only their ratio changes the solution.

The batched form (:meth:`ModelPredictiveControl.batched`) sets the two solvers up once
for B episodes, tests every episode's prediction for obstruction and its unconstrained
optimum at once, and solves the other active episodes' QPs one after the other through
the same per-row solve (:meth:`PIQPRows.solve_row`) as the per-episode controller.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import piqp

from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.layers.vehicle_motion import clamp_command
from vpi_marl.obstruction import ObstructionTest
from vpi_marl.params import Params, check_mpc_weights
from vpi_marl.percepts import VehiclePercept
from vpi_marl.settings import Settings, setting

if TYPE_CHECKING:
    from vpi_marl.batched.state import VehiclePercepts

#: Upper bound [m] of a distance row with no obstacle: finite, so PIQP keeps the row.
NO_OBSTACLE = 1e6

#: PIQP's absolute and relative tolerances (its defaults are 1e-8 and 1e-9).
SOLVER_EPS_ABS = 1e-7
SOLVER_EPS_REL = 1e-8


@dataclass(frozen=True)
class MPCSettings(Settings):
    """The cost weights of eq. 17, where they should differ from the preset's."""

    w_v: float | None = setting(None, "-", "speed-tracking weight w_v (None: the preset's)", ge=0.0)
    w_u: float | None = setting(None, "-", "control weight w_u (None: the preset's)", ge=0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_mpc_weights(self.w_v, self.w_u)

    def applied(self, params: Params) -> Params:
        """``params`` with the weights given here."""
        given = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        given = {name: value for name, value in given.items() if value is not None}
        return dataclasses.replace(params, **given) if given else params


class CondensedModel:
    """Speeds and positions over the horizon as affine functions of the controls.

    ``v = v_free * v(k) + v_gain @ u`` and ``s = s(k) + s_free * v(k) + s_gain @ u`` for
    the N predicted steps k+1..k+N.
    """

    def __init__(self, params: Params) -> None:
        n_steps, dt = params.mpc_horizon, params.dt
        decay = 1.0 - params.drag * dt / params.vehicle_mass
        powers = decay ** np.arange(n_steps + 1)
        self.v_free = powers[1:]
        lags = np.arange(n_steps)[:, None] - np.arange(n_steps)[None, :]
        self.v_gain = np.where(lags >= 0, dt * powers[np.clip(lags, 0, None)], 0.0)
        self.s_free = dt * np.cumsum(powers[:-1])
        self.s_gain = np.zeros((n_steps, n_steps))
        self.s_gain[1:] = dt * np.cumsum(self.v_gain[:-1], axis=0)


class MPCProblem:
    """The QP of eq. 17 in PIQP's form, with in-place updates of its vectors.

    ``min 1/2 u'Pu + c'u  s.t.  h_l <= G u <= h_u,  u_min <= u <= u_max``, with G's rows
    ``[speed (N), rate (N), distance (N), terminal (1)]``.
    """

    def __init__(self, params: Params) -> None:
        n = params.mpc_horizon
        self.n = n
        self.params = params
        model = CondensedModel(params)
        self.model = model
        self.terminal_slope = params.v_max / (2.0 * abs(params.u_min))
        self.hessian = 2.0 * (params.w_v * model.v_gain.T @ model.v_gain + params.w_u * np.eye(n))
        self._cost_per_speed = 2.0 * params.w_v * model.v_gain.T @ model.v_free
        self._cost_per_reference = 2.0 * params.w_v * model.v_gain.sum(axis=0)
        difference = np.eye(n) - np.eye(n, k=-1)
        terminal = model.s_gain[-1] + self.terminal_slope * model.v_gain[-1]
        self.constraints = np.asfortranarray(
            np.vstack([model.v_gain, difference, model.s_gain, terminal[None, :]])
        )
        self.c = np.zeros(n)
        self.h_l = np.full(3 * n + 1, -np.inf)
        self.h_u = np.full(3 * n + 1, NO_OBSTACLE)
        self.h_l[n : 2 * n] = params.du_min * params.dt
        self.h_u[n : 2 * n] = params.du_max * params.dt
        self.u_lower = np.full(n, params.u_min)
        self.u_upper = np.full(n, params.u_max)
        self._terminal_free = model.s_free[-1] + self.terminal_slope * model.v_free[-1]
        self._margin = params.front_overhang + params.d_safe
        # The unconstrained optimum -P^-1 c is linear in (v, v_ref): x = v a + v_ref b,
        # and so is every constraint row of it, G x = v (G a) + v_ref (G b).
        per_speed = -np.linalg.solve(self.hessian, self._cost_per_speed)
        per_reference = np.linalg.solve(self.hessian, self._cost_per_reference)
        self._optimum = (per_speed, per_reference)
        self._rows_of_optimum = (self.constraints @ per_speed, self.constraints @ per_reference)

    def unconstrained(
        self, s: Any, v: Any, u_prev: Any, v_ref: Any, targets: Any, obstructs: Any
    ) -> tuple[Any, Any]:
        """``(u0, feasible)`` of the QP's unconstrained optimum, for one row or B rows.

        The cost is strictly convex, so where its unconstrained minimiser satisfies every
        constraint it is the QP's solution, exactly (up to rounding), and no solver is
        needed. Floats and None for one row; ``(B,)`` arrays, ``(B, N)`` ``targets`` and
        ``obstructs`` (None: the free problem of every row) for B rows, with the same
        elementwise arithmetic, so the two give the same bits.
        """
        n, p = self.n, self.params
        v, v_ref = np.asarray(v)[..., None], np.asarray(v_ref)[..., None]
        per_speed, per_reference = self._optimum
        x = v * per_speed + v_ref * per_reference
        rows_speed, rows_reference = self._rows_of_optimum
        g = v * rows_speed + v_ref * rows_reference  # G x
        speed = g[..., :n] + self.model.v_free * v  # v(k+1..k+N)
        rate, first_rate = g[..., n + 1 : 2 * n], g[..., n]  # the first is u(k) - u(k-1)
        rate_low, rate_high = p.du_min * p.dt, p.du_max * p.dt
        feasible = (
            ((x >= p.u_min) & (x <= p.u_max)).all(axis=-1)
            & ((speed >= p.v_min) & (speed <= p.v_max)).all(axis=-1)
            & ((rate >= rate_low) & (rate <= rate_high)).all(axis=-1)
            & (first_rate >= rate_low + u_prev)
            & (first_rate <= rate_high + u_prev)
        )
        if targets is not None and obstructs is not None:
            limit = targets - self._margin - np.asarray(s)[..., None]  # (..., N)
            clear = g[..., 2 * n : 3 * n] <= limit - self.model.s_free * v
            terminal = g[..., 3 * n] <= limit[..., -1] - self._terminal_free * v[..., 0]
            feasible &= (clear | ~obstructs).all(axis=-1) & (terminal | ~obstructs[..., -1])
        return x[..., 0], feasible

    def update(
        self,
        s: float,
        v: float,
        u_prev: float,
        v_ref: float,
        targets: np.ndarray | None,
        obstructs: np.ndarray | None,
    ) -> None:
        """Fill c, h_l and h_u for the current state and obstruction targets."""
        n, p, model = self.n, self.params, self.model
        np.multiply(self._cost_per_speed, v, out=self.c)
        self.c -= self._cost_per_reference * v_ref
        speed_lower = self.h_l[:n]
        np.multiply(model.v_free, -v, out=speed_lower)
        self.h_u[:n] = speed_lower
        speed_lower += p.v_min
        self.h_u[:n] += p.v_max
        self.h_l[n] = p.du_min * p.dt + u_prev
        self.h_u[n] = p.du_max * p.dt + u_prev
        distance = self.h_u[2 * n : 3 * n]
        if targets is None or obstructs is None:
            distance.fill(NO_OBSTACLE)
            self.h_u[3 * n] = NO_OBSTACLE
            return
        limit = targets - self._margin - s
        np.subtract(limit, model.s_free * v, out=distance)
        distance[~obstructs] = NO_OBSTACLE
        if obstructs[-1]:
            self.h_u[3 * n] = limit[-1] - self._terminal_free * v
        else:
            self.h_u[3 * n] = NO_OBSTACLE


class PIQPRows:
    """The QP of eq. 17 in two PIQP solvers set up once, solved one row (episode) at a time.

    Holds each row's fallback counters; :class:`ModelPredictiveControl` (one row) and
    :class:`BatchedModelPredictiveControl` (B rows) both solve through :meth:`solve_row`.
    """

    #: How a fallback warning names the episode (formatted with ``row``).
    WHERE = "MPC"

    def __init__(self, params: Params, num_rows: int) -> None:
        if params.u_min >= 0.0:
            raise ValueError(
                f"u_min = {params.u_min!r}: the MPC needs u_min < 0 (its terminal constraint "
                "divides by |u_min|)"
            )
        if params.mpc_horizon > params.prediction_steps:
            raise ValueError(
                f"mpc_horizon = {params.mpc_horizon!r} exceeds prediction_steps = "
                f"{params.prediction_steps!r}: the MPC needs a prediction over its horizon "
                "(raise prediction_steps)"
            )
        self.params = params
        self.problem = MPCProblem(params)
        self.obstruction = ObstructionTest(params)
        self.problem.update(0.0, 0.0, 0.0, 0.0, None, None)
        self._free_rows = 2 * self.problem.n
        self.free_solver = self._setup(self._free_rows)
        self.obstructed_solver = self._setup(len(self.problem.h_u))
        self._infeasible = np.zeros(num_rows, dtype=np.int64)
        self._status = ["solved"] * num_rows
        self._warned = np.zeros(num_rows, dtype=bool)

    def _setup(self, rows: int) -> Any:
        problem = self.problem
        solver = piqp.DenseSolver()
        settings = solver.settings
        settings.eps_abs = SOLVER_EPS_ABS
        settings.eps_rel = SOLVER_EPS_REL
        # The condensed problem is already well scaled: without PIQP's Ruiz equilibration
        # it needs about half the iterations, and u0 still matches CVXPY/Clarabel within
        # 1e-4 (tests/test_mpc.py; the largest difference seen is 6e-5).
        settings.preconditioner_iter = 0
        settings.num_threads = 1
        solver.setup(
            problem.hessian,
            problem.c,
            None,
            None,
            np.asfortranarray(problem.constraints[:rows]),
            problem.h_l[:rows],
            problem.h_u[:rows],
            problem.u_lower,
            problem.u_upper,
        )
        return solver

    def _clear(self, rows: Any) -> None:
        """Start new episodes in ``rows``: no fallback steps, no warning yet."""
        self._infeasible[rows] = 0
        self._warned[rows] = False
        for row in np.atleast_1d(rows).tolist():
            self._status[row] = "solved"

    def solve_row(
        self,
        row: int,
        s: float,
        v: float,
        u_prev: float,
        v_ref: float,
        targets: np.ndarray | None,
        obstructs: np.ndarray | None,
        t: float,
    ) -> float:
        """u(k) of row ``row``'s QP, or the fallback.

        ``targets`` and ``obstructs`` are the obstruction test's output for the next N
        predicted steps, or None when the prediction is not considered.
        """
        problem = self.problem
        problem.update(s, v, u_prev, v_ref, targets, obstructs)
        if obstructs is None or not obstructs.any():
            solver, rows = self.free_solver, self._free_rows
        else:
            solver, rows = self.obstructed_solver, len(problem.h_u)
        try:
            solver.update(c=problem.c, h_l=problem.h_l[:rows], h_u=problem.h_u[:rows])
            status = solver.solve()
            u = float(solver.result.x[0])
        except Exception as error:  # the episode must go on: fall back, count, warn
            return self._fallback(row, u_prev, t, f"solver raised {type(error).__name__}: {error}")
        if status != piqp.PIQP_SOLVED:
            return self._fallback(row, u_prev, t, None, status.name)
        if not math.isfinite(u):
            return self._fallback(row, u_prev, t, "solver returned a non-finite command")
        return self._solved(row, u)

    def _solved(self, row: int, u: float) -> float:
        self._status[row] = "solved"
        return u

    def _fallback(
        self, row: int, u_prev: float, t: float, problem: str | None, status: str = "error"
    ) -> float:
        self._infeasible[row] += 1
        self._status[row] = status
        if problem is not None and not self._warned[row]:
            self._warned[row] = True
            warnings.warn(
                f"{self.WHERE.format(row=row)} at t = {t:.1f} s: {problem}; applying the "
                "fallback (further such steps this episode are counted, not warned)",
                RuntimeWarning,
                stacklevel=4,
            )
        p = self.params  # the hardest braking the actuator allows
        u: float = clamp_command(
            p.u_min, u_prev, p.u_min, p.u_max, p.du_min * p.dt, p.du_max * p.dt
        )
        return u


class ModelPredictiveControl(PIQPRows):
    """MPC on the configured predictor's trajectory (paper eq. 17), solved with PIQP."""

    def __init__(self, params: Params, settings: MPCSettings | None = None) -> None:
        super().__init__(params if settings is None else settings.applied(params), 1)

    @property
    def infeasible_steps(self) -> int:
        """Steps that used the fallback this episode."""
        return int(self._infeasible[0])

    @property
    def last_status(self) -> str:
        """PIQP's status of the last step ("solved", a PIQP status name, or "error")."""
        return self._status[0]

    def reset(self, percept: VehiclePercept) -> None:
        """Clear the per-episode counters."""
        self._clear(0)

    def command(self, percept: VehiclePercept) -> float:
        """u(k) of the QP's solution, or the fallback."""
        targets = obstructs = None
        pedestrian = percept.pedestrian
        if percept.front < pedestrian.x:
            predicted = pedestrian.predicted()[: self.problem.n]
            obstructs = self.obstruction.mask(predicted)
            targets = self.obstruction.targets(predicted)
        s, v, u_prev, v_ref = percept.s, percept.v, percept.u, percept.desired_speed
        u0, feasible = self.problem.unconstrained(s, v, u_prev, v_ref, targets, obstructs)
        if feasible:
            return self._solved(0, float(u0))
        return self.solve_row(0, s, v, u_prev, v_ref, targets, obstructs, percept.t)

    def episode_metrics(self) -> dict[str, Any]:
        """``mpc_infeasible_steps``: steps that used the fallback this episode."""
        return {"mpc_infeasible_steps": self.infeasible_steps}

    def batched(self, num_envs: int, n_veh: int = 1) -> BatchedModelPredictiveControl:
        """The batched form: ``num_envs`` episodes of ``n_veh`` vehicles each."""
        return BatchedModelPredictiveControl(self.params, num_envs, n_veh)


def _count(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} = {value!r}: must be an integer >= 1")
    return int(value)


class BatchedModelPredictiveControl(PIQPRows):
    """The MPC of B episodes: the same two PIQP solvers, one solve per active row and vehicle.

    The obstruction test runs on every row's prediction at once; each active row's QP is
    then updated and solved by :meth:`PIQPRows.solve_row`, as in the per-episode form.
    Set :attr:`active` (the engine does, before :meth:`command`) to skip the rows whose
    episode has ended: they are not solved and get u = 0. A row's fallback steps
    (:attr:`infeasible_steps`) and its one warning per episode count all its vehicles.
    """

    WHERE = "MPC in row {row}"

    def __init__(self, params: Params, num_envs: int, n_veh: int = 1) -> None:
        num_envs, self.n_veh = _count("num_envs", num_envs), _count("n_veh", n_veh)
        super().__init__(params, num_envs)
        self.num_envs = num_envs
        #: ``(B,)`` bool: the rows to solve in the next :meth:`command` (all by default).
        self.active = np.ones(num_envs, dtype=bool)

    @property
    def infeasible_steps(self) -> np.ndarray:
        """``(B,)`` int: each row's fallback steps this episode."""
        return self._infeasible

    @property
    def last_status(self) -> list[str]:
        """Each row's status of its last solve ("solved", a PIQP status name, or "error")."""
        return self._status

    def reset(self, rows: np.ndarray, percept: VehiclePercepts) -> None:
        """Clear the counters of rows ``rows``."""
        self._clear(rows)

    def command(self, percept: VehiclePercepts) -> np.ndarray:
        """``(B, n_veh)`` u(k) of each active row's QP (or its fallback); 0 elsewhere."""
        active = np.asarray(self.active)
        if active.shape != (self.num_envs,) or active.dtype != bool:
            raise ValueError(
                f"active has shape {active.shape} and dtype {active.dtype}: must be a bool "
                f"array of shape ({self.num_envs},)"
            )
        pedestrian = percept.pedestrian
        if pedestrian.x.shape[1] != 1:
            raise ValueError(
                f"n_ped = {pedestrian.x.shape[1]}: the MPC avoids one pedestrian per episode"
            )
        near = (percept.front < pedestrian.x) & active[:, None]  # (B, n_veh)
        targets: Any = None
        obstructs: Any = None
        if near.any():
            predicted = pedestrian.predicted()[:, 0, : self.problem.n]
            obstructs = self.obstruction.mask(predicted)
            targets = self.obstruction.targets(predicted)
        s, v, u_prev, v_ref = percept.s, percept.v, percept.u, percept.desired_speed
        considered = None if obstructs is None else obstructs[:, None, :] & near[:, :, None]
        row_targets = None if targets is None else targets[:, None, :]
        optimum, feasible = self.problem.unconstrained(
            s, v, u_prev, v_ref, row_targets, considered
        )  # (B, n_veh) each
        u = np.where(feasible & active[:, None], optimum, 0.0)
        t = np.reshape(percept.t, (self.num_envs, -1))[:, 0].tolist()  # (B,) or (B, n_veh)
        for i, j in zip(*np.nonzero(active[:, None] & ~feasible), strict=True):
            row_targets = row_obstructs = None
            if near[i, j]:
                row_targets, row_obstructs = targets[i], obstructs[i]
            u[i, j] = self.solve_row(
                int(i),
                float(s[i, j]),
                float(v[i, j]),
                float(u_prev[i, j]),
                float(v_ref[i, j]),
                row_targets,
                row_obstructs,
                t[i],
            )
        for i in np.flatnonzero(active & feasible[:, -1]).tolist():  # the last vehicle's
            self._solved(i, 0.0)
        return u

    def episode_metrics(self, row: int) -> dict[str, Any]:
        """``mpc_infeasible_steps``: the row's steps that used the fallback this episode."""
        return {"mpc_infeasible_steps": int(self._infeasible[row])}


@hookimpl
def register_vehicle_controllers(register: Register) -> None:
    """Register ``mpc``."""
    register("mpc", ModelPredictiveControl, settings=MPCSettings)
