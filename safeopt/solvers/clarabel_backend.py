"""Clarabel through its own Python API (no modelling layer): an interior-point conic solver."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from safeopt.solvers.backend_answer import BackendAnswer
from safeopt.solvers.lp import LinearProgram
from safeopt.solvers.status import Status

NAME = "clarabel"

#: Clarabel's ``SolverStatus`` names -> :class:`~safeopt.solvers.status.Status`. ``AlmostSolved`` is passed on
#: as optimal for certification: safeopt's own residual check decides. Unlisted names are ``NUMERICAL``.
STATUS_MAP = {
    "Solved": Status.OPTIMAL,
    "AlmostSolved": Status.OPTIMAL,
    "PrimalInfeasible": Status.INFEASIBLE,
    "AlmostPrimalInfeasible": Status.INFEASIBLE,
    "DualInfeasible": Status.UNBOUNDED,
    "AlmostDualInfeasible": Status.UNBOUNDED,
    "MaxIterations": Status.MAX_ITER,
    "MaxTime": Status.MAX_ITER,
    "NumericalError": Status.NUMERICAL,
    "InsufficientProgress": Status.NUMERICAL,
}


def status_of(sol) -> tuple[Status, str]:
    """``(Status, Clarabel's own word)`` of a Clarabel solution (also used by :mod:`safeopt.solvers.conic`)."""
    word = str(sol.status).split(".")[-1]
    return STATUS_MAP.get(word, Status.NUMERICAL), word


def available() -> bool:
    try:
        import clarabel  # noqa: F401
    except ImportError:
        return False
    return True


def solve(lp: LinearProgram, *, tol: float, max_iter: int = 200, verbose: bool = False, **settings) -> BackendAnswer:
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
    status, word = status_of(sol)
    iters = int(getattr(sol, "iterations", -1))
    if status != Status.OPTIMAL:
        return BackendAnswer(status, word, iterations=iters)
    x = np.asarray(sol.x, dtype=float)
    z = np.asarray(sol.z, dtype=float)
    return BackendAnswer(status, word, x, z[: lp.m_eq], z[lp.m_eq : lp.m_eq + lp.m_ub], iters)
