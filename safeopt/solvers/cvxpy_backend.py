"""cvxpy as a modelling layer over any installed conic/LP solver (Clarabel by default)."""

from __future__ import annotations

import numpy as np

from safeopt.solvers.backend_answer import BackendAnswer
from safeopt.solvers.lp import LinearProgram
from safeopt.solvers.status import Status

#: cvxpy's status strings -> :class:`~safeopt.solvers.status.Status` (the ``_inaccurate`` ones are certified
#: like the others: safeopt's residual check decides). Unlisted strings are ``NUMERICAL``.
STATUS_MAP = {
    "optimal": Status.OPTIMAL,
    "optimal_inaccurate": Status.OPTIMAL,
    "infeasible": Status.INFEASIBLE,
    "infeasible_inaccurate": Status.INFEASIBLE,
    "unbounded": Status.UNBOUNDED,
    "unbounded_inaccurate": Status.UNBOUNDED,
    "user_limit": Status.MAX_ITER,
    "solver_error": Status.NUMERICAL,
}


def available() -> bool:
    try:
        import cvxpy  # noqa: F401
    except ImportError:
        return False
    return True


def installed_solvers() -> list[str]:
    import cvxpy as cp

    return list(cp.installed_solvers())


def solve(lp: LinearProgram, *, tol: float, solver: str = "CLARABEL", verbose: bool = False,
          **options) -> BackendAnswer:
    """Solve ``lp`` through cvxpy with ``solver`` (any name in ``cvxpy.installed_solvers()``).

    cvxpy's duals follow the same Lagrangian ``c'x + y'(A x - b)`` as safeopt's (checked by the
    certificate in the tests). Bounds become explicit constraints.
    """
    import cvxpy as cp

    from safeopt.errors import SolverError

    solver = solver.upper()
    if solver not in cp.installed_solvers():
        raise SolverError(
            f"cvxpy solver {solver!r} is not installed; installed: {', '.join(cp.installed_solvers())}.",
            solver=f"cvxpy:{solver}", status=Status.UNSUPPORTED, reason="not installed",
        )
    x = cp.Variable(lp.n)
    cons = []
    if lp.m_eq:
        cons.append(lp.A_eq @ x == lp.b_eq)
    if lp.m_ub:
        cons.append(lp.A_ub @ x <= lp.b_ub)
    lb_idx = np.flatnonzero(np.isfinite(lp.lb))
    ub_idx = np.flatnonzero(np.isfinite(lp.ub))
    if lb_idx.size:
        cons.append(x[lb_idx] >= lp.lb[lb_idx])
    if ub_idx.size:
        cons.append(x[ub_idx] <= lp.ub[ub_idx])
    prob = cp.Problem(cp.Minimize(lp.c @ x), cons)
    if solver == "CLARABEL":
        inner = min(1e-10, tol / 1000)
        options = {"tol_gap_abs": inner, "tol_gap_rel": inner, "tol_feas": inner, **options}
    try:
        prob.solve(solver=solver, verbose=verbose, **options)
    except cp.error.SolverError as exc:
        return BackendAnswer(Status.NUMERICAL, f"cvxpy SolverError: {exc}")
    reason = str(prob.status)
    status = STATUS_MAP.get(reason, Status.NUMERICAL)
    if status != Status.OPTIMAL or x.value is None:
        return BackendAnswer(status if status != Status.OPTIMAL else Status.NUMERICAL, reason)
    k = 0
    y_eq, y_ub = np.zeros(0), np.zeros(0)
    if lp.m_eq:
        y_eq = np.asarray(cons[k].dual_value, dtype=float).ravel()
        k += 1
    if lp.m_ub:
        y_ub = np.asarray(cons[k].dual_value, dtype=float).ravel()
    iters = int(prob.solver_stats.num_iters or -1) if prob.solver_stats else -1
    return BackendAnswer(Status.OPTIMAL, reason, np.asarray(x.value, dtype=float), y_eq, y_ub, iters)
