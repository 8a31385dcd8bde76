"""How the MPC's PIQP interface and settings were chosen: the same QPs, solved each way.

The QPs are the ones the MPC meets over grid episodes (recorded by bench.mpc_steps).
For each variant: median solve time (update + solve) [us], median iterations, and the
largest |u0| difference from the shipped configuration. Run with
``.venv/bin/python benchmarks/solver_choice.py``.
"""

from __future__ import annotations

import statistics
import time
import warnings
from typing import Any

import numpy as np
import piqp
import scipy.sparse
from bench import mpc_steps

from vpi_marl.layers.mpc import SOLVER_EPS_ABS, SOLVER_EPS_REL, MPCProblem
from vpi_marl.params import make_params

VARIANTS: dict[str, dict[str, Any]] = {
    "dense, shipped (no Ruiz scaling)": {"sparse": False, "preconditioner_iter": 0},
    "dense, PIQP default scaling": {"sparse": False},
    "sparse, no Ruiz scaling": {"sparse": True, "preconditioner_iter": 0},
    "sparse, PIQP default scaling": {"sparse": True},
}


def make_solver(problem: MPCProblem, rows: int, sparse: bool, **settings: Any) -> Any:
    """A PIQP solver for the first ``rows`` constraint rows of ``problem``."""
    solver = piqp.SparseSolver() if sparse else piqp.DenseSolver()
    solver.settings.eps_abs = SOLVER_EPS_ABS
    solver.settings.eps_rel = SOLVER_EPS_REL
    for name, value in settings.items():
        setattr(solver.settings, name, value)
    hessian, constraints = problem.hessian, np.asfortranarray(problem.constraints[:rows])
    if sparse:
        hessian = scipy.sparse.csc_matrix(np.triu(hessian))
        constraints = scipy.sparse.csc_matrix(constraints)
    solver.setup(
        hessian,
        problem.c,
        None,
        None,
        constraints,
        problem.h_l[:rows],
        problem.h_u[:rows],
        problem.u_lower,
        problem.u_upper,
    )
    return solver


def run(preset: str, states: list[tuple[Any, ...]], sparse: bool, **settings: Any) -> Any:
    """Solve every recorded state; times [us], iterations and u0 (NaN if not solved)."""
    problem = MPCProblem(make_params(preset))
    problem.update(0.0, 0.0, 0.0, 0.0, None, None)
    free_rows, all_rows = 2 * problem.n, len(problem.h_u)
    free = make_solver(problem, free_rows, sparse, **settings)
    full = make_solver(problem, all_rows, sparse, **settings)
    times, iterations, first = [], [], []
    for state in states:
        problem.update(*state)
        obstructs = state[-1]
        solver, rows = (
            (full, all_rows) if obstructs is not None and obstructs.any() else (free, free_rows)
        )
        start = time.perf_counter()
        solver.update(c=problem.c, h_l=problem.h_l[:rows], h_u=problem.h_u[:rows])
        status = solver.solve()
        times.append((time.perf_counter() - start) * 1e6)
        iterations.append(solver.result.info.iter)
        first.append(solver.result.x[0] if status == piqp.PIQP_SOLVED else np.nan)
    return times, iterations, np.array(first)


def main() -> None:
    """Print one line per preset and variant."""
    for preset in ("paper", "reference"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            _, states = mpc_steps(preset, 30)
        shipped = None
        for name, variant in VARIANTS.items():
            times, iterations, first = run(preset, states, **variant)
            shipped = first if shipped is None else shipped
            both = ~np.isnan(first) & ~np.isnan(shipped)
            unsolved = int(np.isnan(first).sum())
            print(
                f"{preset:9s} {name:34s} {statistics.median(times):6.0f} us  "
                f"{statistics.median(iterations):4.0f} iterations  max |du0| vs shipped "
                f"{np.abs(first - shipped)[both].max():.1e}  not solved {unsolved}"
            )


if __name__ == "__main__":
    main()
