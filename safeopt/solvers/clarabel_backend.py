"""Clarabel through its own Python API (no modelling layer): an interior-point conic solver."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from safeopt.solvers.lp import LinearProgram
from safeopt.solvers.raw import FAILED, INFEASIBLE, OPTIMAL, UNBOUNDED, RawResult

NAME = "clarabel"


def available() -> bool:
    try:
        import clarabel  # noqa: F401
    except ImportError:
        return False
    return True


def solve(lp: LinearProgram, *, tol: float, max_iter: int = 200, verbose: bool = False, **settings) -> RawResult:
    """Solve ``lp`` with Clarabel: rows ``[A_eq; A_ub; -I_lb; I_ub] x + s = b``, ``s`` in 0 x R+.

    Clarabel's stationarity ``q + A'z = 0`` matches safeopt's conventions row by row, so
    ``y_eq = z[:m_eq]`` and ``y_ub = z[m_eq:m_eq + m_ub]``; bound duals are recovered by the certificate.
    Extra keyword ``settings`` are Clarabel settings (for example ``tol_gap_rel``).
    """
    import clarabel

    n = lp.n
    lb_idx = np.flatnonzero(np.isfinite(lp.lb))
    ub_idx = np.flatnonzero(np.isfinite(lp.ub))
    I_lb = sp.csr_matrix((-np.ones(lb_idx.size), (np.arange(lb_idx.size), lb_idx)), shape=(lb_idx.size, n))
    I_ub = sp.csr_matrix((np.ones(ub_idx.size), (np.arange(ub_idx.size), ub_idx)), shape=(ub_idx.size, n))
    A = sp.vstack([lp.A_eq, lp.A_ub, I_lb, I_ub], format="csc")
    b = np.concatenate([lp.b_eq, lp.b_ub, -lp.lb[lb_idx], lp.ub[ub_idx]])
    cones = []
    if lp.m_eq:
        cones.append(clarabel.ZeroConeT(lp.m_eq))
    n_nonneg = lp.m_ub + lb_idx.size + ub_idx.size
    if n_nonneg:
        cones.append(clarabel.NonnegativeConeT(n_nonneg))
    s = clarabel.DefaultSettings()
    s.verbose = verbose
    s.max_iter = max_iter
    inner = min(1e-10, tol / 1000)
    s.tol_gap_abs = inner
    s.tol_gap_rel = inner
    s.tol_feas = inner
    for key, val in settings.items():
        if not hasattr(s, key):
            raise TypeError(f"unknown Clarabel setting {key!r}")
        setattr(s, key, val)
    P = sp.csc_matrix((n, n))
    solver = clarabel.DefaultSolver(P, lp.c, A, b, cones, s)
    sol = solver.solve()
    status = str(sol.status).split(".")[-1]
    iters = int(getattr(sol, "iterations", -1))
    St = clarabel.SolverStatus
    if sol.status in (St.PrimalInfeasible, St.AlmostPrimalInfeasible):
        return RawResult(INFEASIBLE, status, iterations=iters)
    if sol.status in (St.DualInfeasible, St.AlmostDualInfeasible):
        return RawResult(UNBOUNDED, status, iterations=iters)
    x = np.asarray(sol.x, dtype=float)
    z = np.asarray(sol.z, dtype=float)
    # AlmostSolved is passed on for certification: safeopt's own residual check decides.
    outcome = OPTIMAL if sol.status in (St.Solved, St.AlmostSolved) else FAILED
    return RawResult(outcome, status, x, z[: lp.m_eq], z[lp.m_eq : lp.m_eq + lp.m_ub], iters)
