"""The MPC problem written the way the reference code writes it: CVXPY, rebuilt each step.

Explicit state variables and dynamics constraints, straight from the paper's eqs. 9 and
12-17 (not from the condensed matrices of :mod:`vpi_marl.layers.mpc`): the baseline that
``make bench`` compares the PIQP controller with. Needs CVXPY (the ``dev`` extra); SCS is
the reference code's solver. tests/test_mpc.py checks it against the tests' own oracle.
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np

from vpi_marl.params import Params


def solve_reference_qp(
    params: Params,
    s: float,
    v: float,
    u_prev: float,
    v_ref: float,
    targets: np.ndarray | None,
    obstructs: np.ndarray | None,
    solver: str = "SCS",
    **solver_options: Any,
) -> float | None:
    """u(k) of the MPC problem for this state, or None if the solver finds it infeasible.

    ``targets`` and ``obstructs`` are the N predicted obstruction targets [m] and flags of
    steps k+1..k+N (None: no obstacle).
    """
    cp: Any = importlib.import_module("cvxpy")  # the dev extra, imported only when used
    p = params
    n = p.mpc_horizon
    decay = 1.0 - p.drag * p.dt / p.vehicle_mass
    u = cp.Variable(n)
    pos = cp.Variable(n + 1)
    vel = cp.Variable(n + 1)
    constraints = [pos[0] == s, vel[0] == v]
    for k in range(n):
        constraints += [
            vel[k + 1] == decay * vel[k] + p.dt * u[k],
            pos[k + 1] == pos[k] + p.dt * vel[k],
        ]
    rate = cp.hstack([u[0] - u_prev, u[1:] - u[:-1]])
    constraints += [
        vel[1:] >= p.v_min,
        vel[1:] <= p.v_max,
        u >= p.u_min,
        u <= p.u_max,
        rate >= p.du_min * p.dt,
        rate <= p.du_max * p.dt,
    ]
    if targets is not None and obstructs is not None:
        margin = p.front_overhang + p.d_safe
        constraints += [targets[k] - pos[k + 1] >= margin for k in range(n) if bool(obstructs[k])]
        if bool(obstructs[-1]):
            slope = p.v_max / (2.0 * abs(p.u_min))
            constraints.append(
                targets[-1] - (pos[n] + p.front_overhang) >= slope * vel[n] + p.d_safe
            )
    cost = p.w_v * cp.sum_squares(vel[1:] - v_ref) + p.w_u * cp.sum_squares(u)
    problem = cp.Problem(cp.Minimize(cost), constraints)
    problem.solve(solver=solver, **solver_options)
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return None
    return float(u.value[0])
