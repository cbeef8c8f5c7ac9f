"""HiGHS through ``scipy.optimize.linprog`` (interior point ``highs-ipm`` or dual simplex ``highs-ds``)."""

from __future__ import annotations

import warnings

import numpy as np

from safeopt.solvers.backend_answer import BackendAnswer
from safeopt.solvers.lp import LinearProgram
from safeopt.solvers.status import Status

#: scipy's ``linprog`` status codes -> :class:`~safeopt.solvers.status.Status` (4 is "numerical difficulties").
STATUS_MAP = {0: Status.OPTIMAL, 1: Status.MAX_ITER, 2: Status.INFEASIBLE, 3: Status.UNBOUNDED, 4: Status.NUMERICAL}


def available() -> bool:
    try:
        from scipy.optimize import linprog  # noqa: F401
    except ImportError:
        return False
    return True


def solve(lp: LinearProgram, *, tol: float, method: str = "highs-ipm", **options) -> BackendAnswer:
    """Solve ``lp`` with HiGHS. scipy reports marginals ``d obj / d b``, which are ``-y`` here."""
    from scipy.optimize import linprog

    opts = {"primal_feasibility_tolerance": min(1e-9, tol / 10),
            "dual_feasibility_tolerance": min(1e-9, tol / 10)}
    if method == "highs-ipm":
        opts["ipm_optimality_tolerance"] = min(1e-10, tol / 100)
    opts.update(options)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = linprog(
            lp.c,
            A_eq=lp.A_eq if lp.m_eq else None,
            b_eq=lp.b_eq if lp.m_eq else None,
            A_ub=lp.A_ub if lp.m_ub else None,
            b_ub=lp.b_ub if lp.m_ub else None,
            bounds=np.column_stack([lp.lb, lp.ub]),
            method=method,
            options=opts,
        )
    for w in caught:  # scipy only warns about an unknown option and then ignores it
        if "Unrecognized options" in str(w.message):
            raise TypeError(f"unknown HiGHS option(s): {w.message}")
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    reason = f"{res.status}: {res.message}"
    iters = int(getattr(res, "nit", -1) or -1)
    status = STATUS_MAP.get(int(res.status), Status.NUMERICAL)
    if status != Status.OPTIMAL or res.x is None:
        return BackendAnswer(status if status != Status.OPTIMAL else Status.NUMERICAL, reason, iterations=iters)
    y_eq = -np.asarray(res.eqlin.marginals) if lp.m_eq else np.zeros(0)
    y_ub = -np.asarray(res.ineqlin.marginals) if lp.m_ub else np.zeros(0)
    return BackendAnswer(Status.OPTIMAL, reason, np.asarray(res.x, dtype=float), y_eq, y_ub, iters)
