"""A primal-dual interior-point method for the imitation LPs, on the normal equations (backend ``"ipm"``).

The imitation LPs of this package are in standard form with bounds,

    min c'x   s.t.   A x = b,   0 <= x <= u   (u_j may be +inf),

with ``A`` the flow matrix ``F`` (one row per state) stacked with a few feature rows (inequality rows
get slack columns). A general conic solver factors the quasi-definite KKT system of size
``n + m + #bounds`` (about ``12 S`` on a gridworld), whose fill is large; here each iteration factors
only the ``m x m`` normal matrix ``A D A'``, which for ``F`` couples states two transitions apart (a
sparse, grid-like matrix: QDLDL with its AMD analysis done once and reused, or SuperLU with a
minimum-degree ordering, factor it in tens of milliseconds at ``S = 10^4``). The method is Mehrotra's
predictor-corrector with separate primal and dual step lengths, Mehrotra's starting point, one step of
iterative refinement per solve, and a best-iterate safeguard for the endgame, where the normal
equations lose accuracy.

The answer is never trusted on the method's word: it is converted to safeopt's sign conventions and
passed through :func:`safeopt.solvers.verified_solution`, which recomputes the primal residual, dual
residual and duality gap and raises :class:`~safeopt.errors.SolverError` if any exceeds ``tol``.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from safeopt.errors import SolverError
from safeopt.solvers import DEFAULT_TOL, LinearProgram, LPSolution, verified_solution

__all__ = ["solve_standard_lp", "NAME"]

NAME = "ipm"


def _max_step(v: np.ndarray, dv: np.ndarray) -> float:
    neg = dv < 0
    if not neg.any():
        return 1.0
    return float(min(1.0, np.min(-v[neg] / dv[neg])))


def _newton(A, AT, U, state, r_xz, r_sw):
    """Newton direction from the normal equations ``A D A' dy = r_b + A D rho`` (module docstring)."""
    x, z, s, w, D, lu, r_b, r_u, r_c = state
    rho = r_c - r_xz / x + np.where(U, (r_sw - w * r_u) / s, 0.0)
    rhs = r_b + A @ (D * rho)
    dy = lu.solve(rhs)
    res = rhs - A @ (D * (AT @ dy))  # one step of iterative refinement against the unregularised matrix
    if np.max(np.abs(res)) > 1e-13 * (1.0 + np.max(np.abs(rhs))):
        dy += lu.solve(res)
    dx = D * (AT @ dy - rho)
    dz = (r_xz - z * dx) / x
    ds = np.where(U, r_u - dx, 0.0)
    dw = np.where(U, (r_sw - w * ds) / s, 0.0)
    return dx, dy, dz, ds, dw


def _start(A, AT, b, c, U, uU):
    """Mehrotra's starting point (least-squares primal and dual, shifted into the interior), with the
    boxes respected: ``x`` at most ``0.9 u``, slacks ``s = u - x`` and their duals ``w`` positive."""
    lu = _factor((A @ AT).tocsc(), 1e-12)
    x = AT @ lu.solve(b)
    y = lu.solve(A @ c)
    z = c - AT @ y
    dx = max(-1.5 * float(x.min()), 0.0)
    dz = max(-1.5 * float(z.min()), 0.0)
    x, z = x + dx, z + dz
    xz = float(x @ z)
    x = x + 0.5 * xz / max(float(z.sum()), 1e-300) + 1e-8
    z = z + 0.5 * xz / max(float(x.sum()), 1e-300) + 1e-8
    x = np.where(U, np.minimum(x, 0.9 * uU), x)
    x = np.where(U, np.maximum(x, 0.1 * np.minimum(uU, 1.0)), x)
    s = np.where(U, uU - x, 1.0)
    w = np.where(U, np.maximum(float(np.mean(z)), 1.0) * np.ones_like(x), 0.0)
    return x, y, z, s, w


class _NormalMatrix:
    """``A D A'`` for a diagonal ``D``, with the last ``k`` (dense) rows of ``A`` handled as dense blocks."""

    def __init__(self, A: sp.csr_matrix, k: int) -> None:
        m = A.shape[0]
        self.k = k
        self.As = A[: m - k].tocsr()
        self.AsT = self.As.T.tocsr()
        self.Ad = A[m - k :].toarray() if k else None

    def __call__(self, D: np.ndarray) -> sp.csc_matrix:
        Mss = (self.As @ sp.diags(D) @ self.AsT).tocsc()
        if not self.k:
            return Mss
        DAdT = D[:, None] * self.Ad.T
        Msd = np.asarray(self.As @ DAdT)
        Mdd = self.Ad @ DAdT
        return sp.bmat([[Mss, sp.csc_matrix(Msd)], [sp.csc_matrix(Msd.T), sp.csc_matrix(Mdd)]], format="csc")


class _NormalSolver:
    """Factorisations of the SPD normal matrix ``A D A' + reg I``: QDLDL when importable (its symbolic
    analysis, AMD ordering included, is done once and reused, since the pattern never changes), else
    SuperLU with a minimum-degree ordering."""

    def __init__(self) -> None:
        try:
            import qdldl
        except ImportError:  # pragma: no cover - qdldl ships with osqp
            qdldl = None
        self._qdldl = qdldl
        self._solver = None

    def factor(self, M: sp.csc_matrix, reg: float):
        M = (M + reg * sp.identity(M.shape[0], format="csc")).tocsc()
        if self._qdldl is not None:
            try:
                if self._solver is None:
                    self._solver = self._qdldl.Solver(M)
                else:
                    self._solver.update(M)
                return self._solver
            except Exception:  # pattern change or numerical breakdown: start over with SuperLU
                self._solver = None
                self._qdldl = None
        return _factor(M, 0.0)


def _factor(M: sp.csc_matrix, reg: float):
    """SuperLU factor of ``M + reg I`` (symmetric mode, minimum-degree ordering), regularising harder on
    a singular pivot."""
    n = M.shape[0]
    for _ in range(6):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                return spla.splu((M + reg * sp.identity(n, format="csc")).tocsc(), permc_spec="MMD_AT_PLUS_A",
                                 options={"SymmetricMode": True}, diag_pivot_thresh=0.0)
        except (RuntimeError, RuntimeWarning):
            reg = max(reg * 100.0, 1e-14 * float(abs(M.diagonal()).max()))
    raise SolverError("the normal matrix A D A' could not be factored; try backend='clarabel'.",
                      solver=NAME, status="singular normal matrix")


def solve_standard_lp(lp: LinearProgram, *, tol: float = DEFAULT_TOL, max_iter: int = 150,
                      inner_tol: float | None = None, history: list | None = None) -> LPSolution:
    """Solve ``lp`` (finite lower bounds) by the normal-equation IPM.

    Parameters
    ----------
    lp:
        A :class:`~safeopt.solvers.LinearProgram` with finite ``lb`` (``ub`` may be infinite); lower
        bounds are shifted to 0 internally, and inequality rows ``A_ub x <= b_ub`` get slack columns
        ``s >= 0`` (their duals ``y_ub`` are the slacks' reduced costs).
    tol:
        Acceptance tolerance of safeopt's certificate (:func:`safeopt.solvers.verified_solution`).
    inner_tol:
        The method's own stopping tolerance on its scaled residuals and gap (default ``tol / 10``). Near
        the end the normal equations lose accuracy; the iterate with the best worst-case measure is kept
        and returned once the tolerance holds or progress stalls (five iterations without improvement).
    history:
        If a list, ``(iteration, primal residual, dual residual, mu, primal objective, dual objective)``
        is appended at every iteration.

    Raises
    ------
    SolverError
        If the program has infinite lower bounds, if the iteration limit is reached, or if the
        certificate fails.
    """
    t0 = time.perf_counter()
    if not np.all(np.isfinite(lp.lb)):
        raise SolverError("the 'ipm' backend needs finite lower bounds; use backend='clarabel'.",
                          solver=NAME, status="unsupported")
    eps = tol / 10.0 if inner_tol is None else inner_tol
    n0, m_eq, m_ub = lp.n, lp.m_eq, lp.m_ub
    if m_ub:  # slack columns: [A_eq 0; A_ub I] (x, s) = (b_eq, b_ub), s >= 0
        A = sp.bmat([[lp.A_eq, sp.csr_matrix((m_eq, m_ub))], [lp.A_ub, sp.identity(m_ub, format="csr")]],
                    format="csr")
        lo = np.concatenate([lp.lb, np.zeros(m_ub)])
        u = np.concatenate([lp.ub, np.full(m_ub, np.inf)]) - lo
        b = np.concatenate([lp.b_eq, lp.b_ub]) - A @ lo
        c = np.concatenate([lp.c, np.zeros(m_ub)])
    else:
        A = lp.A_eq.tocsr()
        lo = lp.lb
        u = lp.ub - lo
        b = lp.b_eq - A @ lo
        c = lp.c
    # rows with many entries (feature rows) go last and their blocks of A D A' are formed densely: a
    # sparse-times-sparse product through dense rows costs far more than the dense products
    row_nnz = np.diff(A.indptr)
    dense = row_nnz > max(1000, A.shape[1] // 10)
    perm = np.concatenate([np.flatnonzero(~dense), np.flatnonzero(dense)])
    A = A[perm].tocsr()
    b = b[perm]
    normal_matrix = _NormalMatrix(A, int(dense.sum()))
    AT = A.T.tocsr()
    m, n = A.shape
    U = np.isfinite(u)
    uU = np.where(U, u, 0.0)
    bnorm = 1.0 + float(np.max(np.abs(b), initial=0.0))
    cnorm = 1.0 + float(np.max(np.abs(c), initial=0.0))

    if np.any(U & (uU <= 0)):
        raise SolverError("the 'ipm' backend needs lb < ub for every variable; remove fixed variables first.",
                          solver=NAME, status="unsupported")
    x, y, z, s, w = _start(A, AT, b, c, U, uU)
    normal = _NormalSolver()
    status = "max_iter"
    it = 0
    best = (np.inf, None)
    stall = 0
    # an infeasible LP drives iterates to 0 or infinity: no warnings, the checks below decide
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        for it in range(1, max_iter + 1):
            r_b = b - A @ x
            r_u = np.where(U, uU - x - s, 0.0)
            r_c = c - AT @ y - z + w
            mu = (x @ z + (s[U] @ w[U])) / (n + int(U.sum()))
            pobj = float(c @ x)
            dobj = float(b @ y - uU[U] @ w[U])
            if history is not None:
                history.append((it, float(np.max(np.abs(r_b), initial=0.0) / bnorm), float(np.max(np.abs(r_c)) / cnorm),
                                float(mu), pobj, dobj))
            merit = max(np.max(np.abs(r_b), initial=0.0) / bnorm, np.max(np.abs(r_c)) / cnorm,
                        np.max(np.abs(r_u), initial=0.0) / bnorm, abs(pobj - dobj) / (1.0 + abs(pobj) + abs(dobj)))
            if merit < best[0]:
                best = (merit, (x.copy(), y.copy()))
                stall = 0
            elif best[0] < 1e3 * eps:  # only the endgame can stall
                stall += 1
            if merit <= eps:
                status = "optimal"
                break
            # complementarity has vanished: what remains is the normal equations' rounding, y . r_b
            if mu <= 1e-13 * (1.0 + abs(pobj)) and best[0] <= tol / 2:
                status = "optimal (complementarity exhausted)"
                break
            if stall >= 5:
                status = "stalled"
                break
            d_inv = z / x + np.where(U, w / s, 0.0)
            D = 1.0 / d_inv
            M = normal_matrix(D)
            lu = normal.factor(M, 1e-14 * float(M.diagonal().max()))

            def direction(r_xz, r_sw, st=(x, z, s, w, D, lu, r_b, r_u, r_c)):
                return _newton(A, AT, U, st, r_xz, r_sw)

            # predictor (affine scaling)
            dx, dy, dz, ds, dw = direction(-x * z, np.where(U, -s * w, 0.0))
            ap = min(_max_step(x, dx), _max_step(s[U], ds[U]) if U.any() else 1.0)
            ad = min(_max_step(z, dz), _max_step(w[U], dw[U]) if U.any() else 1.0)
            mu_aff = ((x + ap * dx) @ (z + ad * dz) + (s[U] + ap * ds[U]) @ (w[U] + ad * dw[U])) / (n + int(U.sum()))
            sigma = (mu_aff / mu) ** 3
            # corrector
            r_xz = sigma * mu - x * z - dx * dz
            r_sw = np.where(U, sigma * mu - s * w - ds * dw, 0.0)
            dx, dy, dz, ds, dw = direction(r_xz, r_sw)
            ap = 0.995 * min(_max_step(x, dx), _max_step(s[U], ds[U]) if U.any() else 1.0)
            ad = 0.995 * min(_max_step(z, dz), _max_step(w[U], dw[U]) if U.any() else 1.0)
            ap, ad = min(ap, 1.0), min(ad, 1.0)
            x = x + ap * dx
            s = np.where(U, s + ap * ds, 1.0)
            y = y + ad * dy
            z = z + ad * dz
            w = np.where(U, w + ad * dw, 0.0)
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
                raise SolverError("the 'ipm' backend diverged (non-finite iterate); try backend='clarabel'.",
                                  solver=NAME, status="diverged")
    x, y = best[1]
    if not status.startswith("optimal") and best[0] > tol:
        raise SolverError(f"the 'ipm' backend stopped ({status}) at scaled residual/gap {best[0]:.2e} > tol = "
                          f"{tol:g}; try backend='clarabel'.", solver=NAME, status=status)
    # safeopt's convention: c + A' y_eq = r (reduced costs); here c - A' y = z - w
    x_out = (np.clip(x, 0.0, np.where(U, uU, np.inf)) + lo)[:n0]
    y_orig = np.empty_like(y)
    y_orig[perm] = y
    return verified_solution(lp, x_out, -y_orig[:m_eq], -y_orig[m_eq:], status=status, solver=NAME,
                             wall_time=time.perf_counter() - t0, iterations=it, tol=tol)
