"""A primal-dual interior-point method for the imitation LPs, on the normal equations (backend ``"ipm"``).

The imitation LPs of this package are in standard form with bounds,

    min c'x   s.t.   A x = b,   0 <= x <= u   (u_j may be +inf),

with ``A`` the flow matrix ``F`` (one row per state) stacked with a few feature rows (inequality rows
get slack columns). A general conic solver factors the quasi-definite KKT system of size
``n + m + #bounds`` (about ``12 S`` on a gridworld), whose fill is large; here each iteration factors
only the ``m x m`` normal matrix ``A D A'``, which for ``F`` couples states two transitions apart (a
sparse, grid-like matrix; :mod:`safeopt.solvers.normal_equations` assembles it by a fixed map, keeps
the dense feature rows out of the factor by a Schur complement and factors the rest with CHOLMOD,
its ordering computed once: about 0.01 s per factor at ``S = 10^4``). The method is Mehrotra's
predictor-corrector with separate primal and dual step lengths, Mehrotra's starting point, one step of
iterative refinement per solve, and a best-iterate safeguard for the endgame, where the normal
equations lose accuracy.

The answer is never trusted on the method's word: :func:`solve` converts it to safeopt's sign
conventions and returns it as a :class:`~safeopt.solvers.backend_answer.BackendAnswer`, which the caller
(:func:`safeopt.solvers.solve_lp`, or :func:`solve_standard_lp`) certifies once through
:func:`safeopt.solvers.certification.verified_solution`: it recomputes the primal residual, dual residual and
duality gap and raises :class:`~safeopt.errors.SolverError` if any exceeds ``tol``. This module imports
neither :mod:`safeopt.solvers.api` nor the package, so there is no import cycle.
"""

from __future__ import annotations

import os
import time

import numpy as np
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

from safeopt.errors import SolverError
from safeopt.solvers.backend_answer import BackendAnswer
from safeopt.solvers.certification import DEFAULT_TOL, verified_solution
from safeopt.solvers.ipm_start import check_start, mehrotra_start, polish, warm_start
from safeopt.solvers.lp import LinearProgram, LPSolution
from safeopt.solvers.normal_equations import NormalEquations
from safeopt.solvers.status import Status

__all__ = ["solve", "solve_standard_lp", "NAME", "THREADS_ENV", "default_threads", "pinned_blas", "STATUS_MAP"]

NAME = "ipm"

#: The method's own stopping words -> :class:`~safeopt.solvers.status.Status`. "stalled" and "max_iter" reach
#: the caller only when the best iterate meets ``tol`` (else the method raises with that status).
STATUS_MAP = {
    "optimal": Status.OPTIMAL,
    "optimal (complementarity exhausted)": Status.OPTIMAL,
    "stalled": Status.NUMERICAL,
    "max_iter": Status.MAX_ITER,
    "diverged": Status.NUMERICAL,
}

#: iterative-refinement steps per Newton solve, at most (each kept only while it halves the residual)
_REFINE_STEPS = 3

#: Environment variable that sets the BLAS threads of the method (default 1, see :func:`default_threads`).
THREADS_ENV = "SAFEOPT_IPM_THREADS"


def default_threads() -> int:
    """BLAS threads the IPM runs with: ``$SAFEOPT_IPM_THREADS`` if set (an integer >= 1), else 1.

    One thread is the default because the dense work per iteration is small (the ``k x k`` Schur
    complement and ``(S, k)`` products) and the factor (CHOLMOD in cvxopt) is single-threaded in any case:
    a second BLAS thread gains little on an idle machine and, spinning on a core another job holds,
    multiplies the time of every dense product.
    """
    raw = os.environ.get(THREADS_ENV, "").strip()
    if not raw:
        return 1
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise SolverError(f"${THREADS_ENV} must be an integer >= 1 (BLAS threads of the 'ipm' backend); "
                          f"got {raw!r}.", solver=NAME, status=Status.UNSUPPORTED, reason="bad option")
    return n


def pinned_blas():
    """A context that pins the BLAS threads to :func:`default_threads` (threadpoolctl), for the callers around
    the method: a vector product of 10^4 entries or more outside a pinned region wakes OpenBLAS's second
    thread, which then spins on the core for about 0.1 s (the N = 100 two-stage imitation LP: 2.45 s against
    2.14 s CPU, unpinned against pinned as a whole, same run, load 3.6)."""
    return threadpool_limits(limits=default_threads(), user_api="blas")


def _max_step(v: np.ndarray, dv: np.ndarray) -> float:
    neg = dv < 0
    if not neg.any():
        return 1.0
    return float(min(1.0, np.min(-v[neg] / dv[neg])))


def _newton(op, U, state, r_xz, r_sw, refine=_REFINE_STEPS):
    """Newton direction from the normal equations ``A D A' dy = r_b + A D rho`` (module docstring), with at
    most ``refine`` steps of iterative refinement."""
    x, z, s, w, D, lu, r_b, r_u, r_c = state
    rho = r_c - r_xz / x + np.where(U, (r_sw - w * r_u) / s, 0.0)
    rhs = r_b + op.dot(D * rho)
    dy = lu.solve(rhs)
    # iterative refinement against the unregularised matrix: up to three steps while the residual shrinks
    # (in the endgame D spans many decades and one step leaves the primal residual stalled near 1e-7)
    floor, last = 1e-13 * (1.0 + np.max(np.abs(rhs))), np.inf
    for _ in range(refine):
        res = rhs - op.dot(D * op.tdot(dy))
        err = float(np.max(np.abs(res)))
        if err <= floor or err >= 0.5 * last:
            break
        dy += lu.solve(res)
        last = err
    dx = D * (op.tdot(dy) - rho)
    dz = (r_xz - z * dx) / x
    ds = np.where(U, r_u - dx, 0.0)
    dw = np.where(U, (r_sw - w * ds) / s, 0.0)
    return dx, dy, dz, ds, dw


def solve_standard_lp(lp: LinearProgram, *, tol: float = DEFAULT_TOL, **options) -> LPSolution:
    """Solve ``lp`` by the normal-equation IPM (:func:`solve`, whose options it takes) and certify the
    answer once (:func:`~safeopt.solvers.certification.verified_solution`); the same as
    ``solve_lp(lp, backend="ipm")``."""
    t0 = time.perf_counter()
    ans = solve(lp, tol=tol, **options)
    return verified_solution(lp, ans.x, ans.y_eq, ans.y_ub, reason=ans.reason, solver=NAME,
                             wall_time=time.perf_counter() - t0, iterations=ans.iterations, tol=tol)


def solve(lp: LinearProgram, *, tol: float = DEFAULT_TOL, max_iter: int = 150,
          inner_tol: float | None = None, history: list | None = None,
          factor_backend: str = "auto", correctors: int = 2, threads: int | None = None,
          start=None, polish: bool = False) -> BackendAnswer:
    """Solve ``lp`` (finite lower bounds) by the normal-equation IPM; the answer, not yet certified.

    Parameters
    ----------
    lp:
        A :class:`~safeopt.solvers.LinearProgram` with finite ``lb`` (``ub`` may be infinite); lower
        bounds are shifted to 0 internally, and inequality rows ``A_ub x <= b_ub`` get slack columns
        ``s >= 0`` (their duals ``y_ub`` are the slacks' reduced costs).
    tol:
        Acceptance tolerance of safeopt's certificate (:func:`safeopt.solvers.certification.verified_solution`).
    inner_tol:
        The method's own stopping tolerance on its scaled residuals and gap (default
        ``min(tol / 10, 1e-6)``: a loose acceptance ``tol`` does not make the method stop early). Near
        the end the normal equations lose accuracy; the iterate with the best worst-case measure is kept
        and returned once the tolerance holds or progress stalls (five iterations without improvement);
        it is accepted if its certificate meets ``tol``.
    correctors:
        At most this many Gondzio centrality correctors per iteration (0: plain Mehrotra); each costs
        one solve with the iteration's factor and is kept only if it lengthens the steps.
    factor_backend:
        Factorisation of the normal matrix (:class:`~safeopt.solvers.normal_equations.NormalEquations`):
        ``"auto"`` (CHOLMOD, then QDLDL, then SuperLU), or one of them first.
    history:
        If a list, ``(iteration, primal residual, dual residual, mu, primal objective, dual objective)``
        is appended at every iteration.
    threads:
        BLAS threads for the method's dense products (pinned with threadpoolctl for the duration of the
        call); default :func:`default_threads` (``$SAFEOPT_IPM_THREADS``, else 1).
    start:
        A warm start ``(x, y_eq, y_ub)``: a guess of the primal point ``(n,)`` and of the duals ``(m_eq,)``,
        ``(m_ub,)`` in safeopt's signs (any guess: it is moved into the interior by
        :func:`~safeopt.solvers.ipm_start.warm_start`); default Mehrotra's starting point. It changes the
        path, never the acceptance: the answer is certified as any other, and the reason reads
        ``"... (warm start)"``.
    polish:
        Move the returned point onto ``A x = b`` (:func:`~safeopt.solvers.ipm_start.polish`, one more
        factor) where that keeps it within its bounds and its gap within the method's tolerance: for an
        early stop (a loose ``inner_tol``) whose primal point must still satisfy the constraints to
        round-off.

    Raises
    ------
    SolverError
        If the program has infinite lower bounds or fixed variables (status ``UNSUPPORTED``), or if the
        method stops (iteration limit, stall, divergence) with its best iterate above ``tol``.
    """
    if threads is None:
        threads = default_threads()
    elif isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise SolverError(f"threads must be an integer >= 1; got {threads!r}.", solver=NAME,
                          status=Status.UNSUPPORTED, reason="bad option")
    if start is not None:
        start = check_start(lp, start)
    with threadpool_limits(limits=int(threads), user_api="blas"):
        return _solve(lp, tol=tol, max_iter=max_iter, inner_tol=inner_tol, history=history,
                      factor_backend=factor_backend, correctors=correctors, start=start, polish_end=bool(polish))


def _standard_form(lp: LinearProgram):
    """``lp`` as ``A x = b, 0 <= x <= u`` for the method: ``(A, b, c, lo, u, perm, n_dense)``.

    Inequality rows get slack columns (``[A_eq 0; A_ub I] (x, s) = (b_eq, b_ub)``, ``s >= 0``), lower
    bounds ``lo`` are shifted to 0, and the rows are permuted by ``perm`` so that the ``n_dense`` rows with
    many entries (feature rows) come last: their blocks of ``A D A'`` are formed densely, since a
    sparse-times-sparse product through dense rows costs far more than the dense products.
    """
    m_eq, m_ub = lp.m_eq, lp.m_ub
    if m_ub:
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
    row_nnz = np.diff(A.indptr)
    dense = row_nnz > max(1000, A.shape[1] // 10)
    if dense.all():  # nothing sparse to factor: treat every row as sparse
        dense[:] = False
    perm = np.concatenate([np.flatnonzero(~dense), np.flatnonzero(dense)])
    return A[perm].tocsr(), b[perm], c, lo, u, perm, int(dense.sum())


def _step(normal, U, point, residuals, mu, correctors):
    """One Mehrotra predictor-corrector direction with up to ``correctors`` Gondzio correctors, and its
    primal and dual step lengths (at most 1, before the 0.995 back-off): ``(step, ap, ad)``.

    ``point`` is ``(x, z, s, w)``, ``residuals`` ``(r_b, r_u, r_c)`` (all ``(n,)`` but ``r_b`` ``(m,)``),
    ``U`` the mask of finite upper bounds; ``step`` is ``(dx, dy, dz, ds, dw)``.
    """
    x, z, s, w = point
    r_b, r_u, r_c = residuals
    n = x.shape[0]
    d_inv = z / x + np.where(U, w / s, 0.0)
    D = 1.0 / d_inv
    lu = normal.factor(D)

    def direction(r_xz, r_sw, refine=_REFINE_STEPS, st=(x, z, s, w, D, lu, r_b, r_u, r_c)):
        return _newton(normal, U, st, r_xz, r_sw, refine)

    def steps(d):
        """Largest primal and dual step lengths (at most 1) that keep the iterate positive."""
        dx, _, dz, ds, dw = d
        return (min(_max_step(x, dx), _max_step(s[U], ds[U]) if U.any() else 1.0),
                min(_max_step(z, dz), _max_step(w[U], dw[U]) if U.any() else 1.0))

    # predictor (affine scaling), unrefined: it only sets sigma and the second-order term of the corrector,
    # which is solved (and refined) in full
    dx, dy, dz, ds, dw = direction(-x * z, np.where(U, -s * w, 0.0), refine=0)
    ap = min(_max_step(x, dx), _max_step(s[U], ds[U]) if U.any() else 1.0)
    ad = min(_max_step(z, dz), _max_step(w[U], dw[U]) if U.any() else 1.0)
    mu_aff = ((x + ap * dx) @ (z + ad * dz) + (s[U] + ap * ds[U]) @ (w[U] + ad * dw[U])) / (n + int(U.sum()))
    sigma = (mu_aff / mu) ** 3
    # corrector
    r_xz = sigma * mu - x * z - dx * dz
    r_sw = np.where(U, sigma * mu - s * w - ds * dw, 0.0)
    step = direction(r_xz, r_sw)
    ap, ad = steps(step)
    # Gondzio's centrality correctors: push the products x z of a trial point (longer steps) back
    # into [0.1, 10] sigma mu with the same factor; keep a corrector only if it lengthens the steps
    for _ in range(correctors):
        if min(ap, ad) >= 1.0:
            break
        tp, td = min(1.0, 1.5 * ap + 0.1), min(1.0, 1.5 * ad + 0.1)
        target = sigma * mu
        dx, _, dz, ds, dw = step
        v = (x + tp * dx) * (z + td * dz)
        corr = np.maximum(np.clip(v, 0.1 * target, 10.0 * target) - v, -10.0 * target)
        vs = np.where(U, (s + tp * ds) * (w + td * dw), target)
        corr_s = np.where(U, np.maximum(np.clip(vs, 0.1 * target, 10.0 * target) - vs, -10.0 * target), 0.0)
        trial = direction(r_xz + corr, r_sw + corr_s)
        tap, tad = steps(trial)
        if tap + tad < 1.01 * (ap + ad):
            break
        step, ap, ad, r_xz, r_sw = trial, tap, tad, r_xz + corr, r_sw + corr_s
    return step, ap, ad


def _solve(lp, *, tol, max_iter, inner_tol, history, factor_backend, correctors, start=None,
           polish_end=False) -> BackendAnswer:
    """The method itself (:func:`solve`, whose docstring it follows)."""
    if not np.all(np.isfinite(lp.lb)):
        raise SolverError("the 'ipm' backend needs finite lower bounds; use backend='clarabel'.",
                          solver=NAME, status=Status.UNSUPPORTED)
    eps = min(tol / 10.0, 1e-6) if inner_tol is None else inner_tol
    n0, m_eq = lp.n, lp.m_eq
    A, b, c, lo, u, perm, n_dense = _standard_form(lp)
    normal = NormalEquations(A, n_dense, backend=factor_backend)
    m, n = A.shape
    U = np.isfinite(u)
    uU = np.where(U, u, 0.0)
    bnorm = 1.0 + float(np.max(np.abs(b), initial=0.0))
    cnorm = 1.0 + float(np.max(np.abs(c), initial=0.0))

    if np.any(U & (uU <= 0)):
        raise SolverError("the 'ipm' backend needs lb < ub for every variable; remove fixed variables first.",
                          solver=NAME, status=Status.UNSUPPORTED)
    if start is None:  # Mehrotra's
        x, y, z, s, w = mehrotra_start(b, c, U, uU, normal)
    else:
        x, y, z, s, w = warm_start(lp, start, c, lo, U, uU, perm, normal)
    status = "max_iter"
    it = 0
    best = (np.inf, None)
    stall = 0
    # an infeasible LP drives iterates to 0 or infinity: no warnings, the checks below decide
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        for it in range(1, max_iter + 1):
            r_b = b - normal.dot(x)
            r_u = np.where(U, uU - x - s, 0.0)
            r_c = c - normal.tdot(y) - z + w
            mu = (x @ z + (s[U] @ w[U])) / (n + int(U.sum()))
            pobj = float(c @ x)
            dobj = float(b @ y - uU[U] @ w[U])
            if history is not None:
                history.append((it, float(np.max(np.abs(r_b), initial=0.0) / bnorm), float(np.max(np.abs(r_c)) / cnorm),
                                float(mu), pobj, dobj))
            merit = max(np.max(np.abs(r_b), initial=0.0) / bnorm, np.max(np.abs(r_c)) / cnorm,
                        np.max(np.abs(r_u), initial=0.0) / bnorm, abs(pobj - dobj) / (1.0 + abs(pobj) + abs(dobj)))
            if merit < best[0]:
                best = (merit, (x.copy(), y.copy(), dobj))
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
            step, ap, ad = _step(normal, U, (x, z, s, w), (r_b, r_u, r_c), mu, correctors)
            dx, dy, dz, ds, dw = step
            ap, ad = min(0.995 * ap, 1.0), min(0.995 * ad, 1.0)
            x = x + ap * dx
            s = np.where(U, s + ap * ds, 1.0)
            y = y + ad * dy
            z = z + ad * dz
            w = np.where(U, w + ad * dw, 0.0)
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
                raise SolverError("the 'ipm' backend diverged (non-finite iterate); try backend='clarabel'.",
                                  solver=NAME, status=Status.NUMERICAL, reason="diverged")
    x, y, dobj = best[1]
    if polish_end:
        x = polish(normal, x, b, c, U, uU, dobj, eps)
    if not status.startswith("optimal") and best[0] > tol:
        raise SolverError(f"the 'ipm' backend stopped ({status}) at scaled residual/gap {best[0]:.2e} > tol = "
                          f"{tol:g}; try backend='clarabel'.", solver=NAME, status=STATUS_MAP[status], reason=status)
    # safeopt's convention: c + A' y_eq = r (reduced costs); here c - A' y = z - w
    x_out = (np.clip(x, 0.0, np.where(U, uU, np.inf)) + lo)[:n0]
    y_orig = np.empty_like(y)
    y_orig[perm] = y
    # a stall or the iteration limit with the best iterate within tol is passed on: the certificate decides
    reason = status if start is None else f"{status} (warm start)"
    return BackendAnswer(Status.OPTIMAL, reason, x_out, -y_orig[:m_eq], -y_orig[m_eq:], it)
