"""One two-variable QP at a time: daqp behind safeopt's own certificate, or the exact vectorised solver.

``solve_qp2(a0, G, h, W=W, engine=...)`` returns a :class:`~safeopt.solvers.qp2.solution.QP2Solution`
whatever the engine; its residuals are those of
:func:`~safeopt.solvers.qp2.residuals.instance_residuals` from (a, lambda) in the original variables.

- ``engine="daqp"`` (default; the per-call latency path): an ``a0`` that meets every row is returned
  at once (it is the optimum, and every residual of ``(a0, lambda = 0)`` is exactly zero); otherwise
  daqp (a dual active-set solver in C) solves the instance and its answer is certified here. An answer
  whose certificate fails, an instance daqp does not call optimal (an infeasible one then gets its
  Farkas vector) and data outside the moderate range ``[2^-20, 2^40]`` (where daqp's absolute
  tolerances would decide; the exact solver normalises units) go to the exact solver.
- ``engine="exact"``: :func:`~safeopt.solvers.qp2.batch.solve_qp2_batch` on the one instance.

Why no hand-written scalar solver: on the closed loop's own QPs a numba-compiled scalar twin of the
vectorised solver, certified by the same residual function, was not 2x faster than this path at the
median call (0.9-1.1x; ``benchmarks/qp_filter.py``, docs/qp_filter.md section 6), so there is none.
No filter calls the scalar path; the filters call :func:`~safeopt.solvers.qp2.batch.solve_qp2_batch`.
"""

from __future__ import annotations

from ctypes import c_int

import numpy as np

from safeopt.errors import ModelError
from safeopt.solvers.qp2.batch import solve_qp2_batch
from safeopt.solvers.qp2.residuals import kkt_residuals
from safeopt.solvers.qp2.solution import ACCEPT_TOL, QP2Solution, acceptance_tolerance
from safeopt.solvers.qp2.validation import as_instance, check_weight, moderate_weight_condition
from safeopt.solvers.status import Status

__all__ = ["solve_qp2", "ENGINES"]

#: The engines of :func:`solve_qp2`.
ENGINES = ("daqp", "exact")
_MODERATE = (2.0**-20, 2.0**40)  # |data| where daqp's absolute tolerances are far below the certificate's
_DAQP_OPTIMAL = 1
_DAQP_TOL = {"primal_tol": 1e-12, "dual_tol": 1e-12}


def _exact(x0, g, hh, w) -> QP2Solution:
    check_weight(w[None])
    return solve_qp2_batch(x0[None], g[None], hh[None], W=w[None]).solution(0)


def _daqp_solve(a0, G, h, W):
    """daqp's answer ``(x, lam)`` to one instance, or None where it does not report an optimum."""
    import daqp

    m = h.shape[0]  # lower bounds -1e30 are daqp's "no bound"; sense 0 an inequality
    x, _, flag, info = daqp.solve(2.0 * W, -2.0 * (W @ a0), G, h, np.full(m, -1e30), np.zeros(m, dtype=c_int),
                                  **_DAQP_TOL)
    if flag != _DAQP_OPTIMAL:
        return None
    return np.asarray(x, float), np.maximum(np.asarray(info["lam"], float), 0.0)


def solve_qp2(a0, G, h, *, W=None, engine: str = "daqp") -> QP2Solution:
    """Solve one QP ``min (a - a0)^T W (a - a0) s.t. G a <= h`` and certify the answer.

    Parameters: ``a0`` (2,) ft/frame, ``G`` (m, 2) (an empty G is (0, 2)), ``h`` (m,), ``W`` (2, 2) SPD
    or None (identity); lists or arrays of real numbers. ``engine``: ``"daqp"`` or ``"exact"`` (module
    docstring). Returns the :class:`QP2Solution` of the answer (optimal, or infeasible with its
    Farkas vector); raises :class:`~safeopt.errors.ModelError` on bad shapes, complex or NaN/inf data,
    a W that is not SPD or an unknown engine.
    """
    if engine not in ENGINES:
        raise ModelError(f"unknown engine {engine!r}; use one of {ENGINES}")
    x0, g, hh, w, moderate = as_instance(a0, G, h, W, _MODERATE)
    if engine == "exact" or not moderate:
        return _exact(x0, g, hh, w)
    (w11, w12), (w21, w22) = w.tolist()
    kappa = moderate_weight_condition(w11, w12, w21, w22)
    m = hh.shape[0]
    if m == 0 or bool(np.all(g @ x0 <= hh)):
        return QP2Solution(Status.OPTIMAL, x0.copy(), np.zeros(m), (), 0.0, 0.0, 0.0, 0.0, np.zeros(m), 0.0, kappa,
                           "daqp")
    found = _daqp_solve(x0, g, hh, w)
    if found is not None:
        x, lam = found
        mv, st, co = kkt_residuals(x0[None], g[None], hh[None], w[None], x[None], lam[None])
        if max(mv[0], st[0], co[0]) <= acceptance_tolerance(ACCEPT_TOL, kappa):
            d = x - x0
            return QP2Solution(Status.OPTIMAL, x, lam, tuple(int(i) for i in np.flatnonzero(lam > 0.0)), float(mv[0]),
                               float(st[0]), float(co[0]), float(d @ w @ d), np.zeros(m), 0.0, kappa, "daqp")
    return _exact(x0, g, hh, w)
