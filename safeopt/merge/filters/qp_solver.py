"""An exact solver for the two-variable QP of the merge safety filter, with its own certificate.

The problem (one instance, or n instances at once)::

    minimise    (a - a0)^T W (a - a0)          a in R^2 (ft/frame), W (2, 2) symmetric positive definite
    subject to  G a <= h                        G (m, 2), h (m,)  (box bounds are rows too)

Method (docs/qp_filter.md, section "The exact solver"). With the Cholesky factor W = L L^T and
``z = L^T (a - a0)`` the problem is the Euclidean projection of the origin onto the polygon
``{z : C z <= b}``, ``C = G L^{-T}``, ``b = h - G a0``. In the plane the optimum has an active set of
rank 0, 1 or 2, so it is one of the finitely many candidates: the origin, the projection onto one
row's line, or the intersection of two rows' lines. A candidate that is primal feasible AND has
non-negative multipliers satisfies the KKT conditions, which for a strictly convex QP are sufficient:
it is THE optimum. Both solvers (:func:`solve_qp2` in Python floats, :func:`solve_qp2_batch`
vectorised) run dual active-set iterations over these candidates (Goldfarb-Idnani in the plane: add
a violated row, move to the minimiser over the active rows plus that row, at most three candidates
per step; ``|z|`` increases strictly, so no active set repeats). The vectorised solver adds the row
most violated in z (distance in the W metric), the scalar one the row most violated in the original
variables (Euclidean distance, the quantity its certificate reports); both compute the candidates
from the same formulas, so a common final active set gives the same answer bit for bit.
``method="enumerate"`` evaluates every candidate of every instance and takes the cheapest KKT point
(the reference, and the fallback for an instance that does not converge).

Infeasibility is detected explicitly: when no KKT point exists, a Farkas certificate
``y >= 0, G^T y = 0, h^T y < 0`` is searched among triples of rows (by Helly's theorem, an empty
intersection of half-planes contains an empty sub-intersection of at most three of them). With the
rows normalised to unit length and ``sum(y) = 1``, ``-h^T y`` maximised over those triples is the
smallest uniform relaxation of every row that makes the polygon non-empty (``infeasibility``, ft/frame).

The certificate (:func:`qp2_residuals`) is computed from (a, lambda) in the ORIGINAL variables,
independently of how they were found, with the scalings stated there; :func:`solve_qp2` computes the
same quantities in Python floats (its last pass over all rows is both its stopping test and the
certificate's primal violation), and the same Farkas search as the vectorised code.

:func:`solve_qp2` runs numba-compiled kernels (:mod:`safeopt.merge.filters.qp_kernel`, the same operations
in the same order, so the same certificate bit for bit) when numba is importable, and the pure-Python
code otherwise. The switch: the environment variable ``SAFEOPT_NO_NUMBA=1`` (read when this module is
imported) or ``qp_solver._USE_NUMBA = False`` at run time selects the Python path. numba is imported,
and the kernels compiled (or loaded from numba's on-disk cache, ``cache=True``), on the first call that
needs them; ``import safeopt`` imports no numba.
"""

from __future__ import annotations

import functools
import itertools
import math
import os
from dataclasses import dataclass
from operator import itemgetter

import numpy as np

from safeopt.errors import ModelError

__all__ = [
    "QP_OPTIMAL",
    "QP_INFEASIBLE",
    "QP_FAILED",
    "ACCEPT_TOL",
    "QPCertificate",
    "QPBatchSolution",
    "solve_qp2",
    "solve_qp2_batch",
    "qp2_residuals",
    "random_qp2_instances",
]

#: Status codes of :class:`QPBatchSolution` (and the ``status`` word of :class:`QPCertificate`).
QP_OPTIMAL, QP_INFEASIBLE, QP_FAILED = 0, 1, 2
_STATUS_WORDS = {QP_OPTIMAL: "optimal", QP_INFEASIBLE: "infeasible", QP_FAILED: "failed"}

#: An action is accepted only when all three scaled residuals are at most this (issue 6).
ACCEPT_TOL = 1e-9

# Candidate-selection tolerances (unit rows, the z-space of the docstring), relative to the problem's
# length scale; far below ACCEPT_TOL so that selection never decides acceptance.
_SEL_FEAS = 1e-13
_SEL_DUAL = 1e-13
_DET_EPS = 1e-14
_K2 = itemgetter(2)


@dataclass(frozen=True)
class QPCertificate:
    """The solution of one instance and its certificate.

    Attributes
    ----------
    status:
        ``"optimal"`` (a KKT point was found), ``"infeasible"`` (a Farkas certificate was found) or
        ``"failed"`` (neither; never returned on well-posed input, kept so no path is silent).
    a:
        (2,) the minimiser (a_x, a_y), ft/frame; ``a0`` copied for infeasible/failed instances (a
        placeholder: callers must not apply it, see :meth:`accepted`).
    multipliers:
        (m,) lambda >= 0 of the rows of ``G a <= h`` (stationarity ``2 W (a - a0) + G^T lambda = 0``).
    active:
        Indices of the rows of the optimal active set (the candidate's defining rows).
    max_violation, stationarity, complementarity:
        The scaled residuals of :func:`qp2_residuals`.
    objective:
        ``(a - a0)^T W (a - a0)``.
    farkas:
        (m,) Farkas vector y (>= 0, ``G^T y = 0``, ``h^T y < 0``) for infeasible instances, else zeros.
    infeasibility:
        For infeasible instances the smallest uniform relaxation (ft/frame, rows normalised to unit
        length) that would make the rows feasible, as certified by ``farkas``; 0 otherwise.
    """

    status: str
    a: np.ndarray
    multipliers: np.ndarray
    active: tuple[int, ...]
    max_violation: float
    stationarity: float
    complementarity: float
    objective: float
    farkas: np.ndarray
    infeasibility: float

    def accepted(self, tol: float = ACCEPT_TOL) -> bool:
        """True iff the status is optimal and every scaled residual is at most ``tol``."""
        return (
            self.status == "optimal"
            and self.max_violation <= tol
            and self.stationarity <= tol
            and self.complementarity <= tol
        )


@dataclass(frozen=True)
class QPBatchSolution:
    """Solutions of n instances with m rows each; the fields of :class:`QPCertificate`, stacked.

    ``a`` (n, 2); ``status`` (n,) int8 (:data:`QP_OPTIMAL`, :data:`QP_INFEASIBLE`, :data:`QP_FAILED`);
    ``multipliers`` (n, m); ``active`` (n, m) bool; ``max_violation``, ``stationarity``,
    ``complementarity``, ``objective``, ``infeasibility`` (n,); ``farkas`` (n, m).
    """

    a: np.ndarray
    status: np.ndarray
    multipliers: np.ndarray
    active: np.ndarray
    max_violation: np.ndarray
    stationarity: np.ndarray
    complementarity: np.ndarray
    objective: np.ndarray
    farkas: np.ndarray
    infeasibility: np.ndarray

    @property
    def n(self) -> int:
        return int(self.a.shape[0])

    def accepted(self, tol: float = ACCEPT_TOL) -> np.ndarray:
        """(n,) bool: optimal and every scaled residual at most ``tol``."""
        return (
            (self.status == QP_OPTIMAL)
            & (self.max_violation <= tol)
            & (self.stationarity <= tol)
            & (self.complementarity <= tol)
        )

    def certificate(self, i: int) -> QPCertificate:
        """The :class:`QPCertificate` of instance ``i``."""
        return QPCertificate(
            status=_STATUS_WORDS[int(self.status[i])],
            a=self.a[i].copy(),
            multipliers=self.multipliers[i].copy(),
            active=tuple(int(k) for k in np.flatnonzero(self.active[i])),
            max_violation=float(self.max_violation[i]),
            stationarity=float(self.stationarity[i]),
            complementarity=float(self.complementarity[i]),
            objective=float(self.objective[i]),
            farkas=self.farkas[i].copy(),
            infeasibility=float(self.infeasibility[i]),
        )


# ----------------------------------------------------------------------------------------------------
# the certificate
# ----------------------------------------------------------------------------------------------------
def qp2_residuals(a0, G, h, W, a, lam) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scaled KKT residuals of (a, lambda) for n instances, computed in the original variables.

    Parameters: ``a0`` (n, 2), ``G`` (n, m, 2), ``h`` (n, m), ``W`` (n, 2, 2), ``a`` (n, 2),
    ``lam`` (n, m). Returns three (n,) arrays:

    - ``max_violation = max(0, max_i (g_i a - h_i) / |g_i|) / R``: the largest violation as a distance
      in ft/frame, over the length scale ``R = max(1, |a0|_inf, |a|_inf, max_i |h_i| / |g_i|)``
      (a zero row reads ``0 <= h_i`` and counts ``max(0, -h_i) / R``);
    - ``stationarity = |2 W (a - a0) + G^T lambda|_inf / D`` with
      ``D = max(1, |2 W (a - a0)|_inf, sum_i lambda_i |g_i|)``, plus ``max(0, -min lambda) / D`` so
      that a negative multiplier can never pass;
    - ``complementarity = max_i lambda_i |h_i - g_i a| / (D R)``.
    """
    gn = np.sqrt(np.einsum("nmd,nmd->nm", G, G))
    slack = h - np.einsum("nmd,nd->nm", G, a)
    safe = np.where(gn > 0.0, gn, 1.0)
    h_over = np.where(gn > 0.0, np.abs(h) / safe, 0.0)
    R = np.maximum.reduce(
        [np.ones(a.shape[0]), np.abs(a0).max(axis=1), np.abs(a).max(axis=1), h_over.max(axis=1, initial=0.0)]
    )
    viol = np.where(gn > 0.0, -slack / safe, -h)
    max_violation = np.maximum(0.0, viol.max(axis=1, initial=0.0)) / R
    grad = 2.0 * np.einsum("nij,nj->ni", W, a - a0)
    r = grad + np.einsum("nmd,nm->nd", G, lam)
    D = np.maximum.reduce([np.ones(a.shape[0]), np.abs(grad).max(axis=1), (lam * gn).sum(axis=1)])
    neg = np.maximum(0.0, -lam.min(axis=1, initial=0.0))
    stationarity = (np.abs(r).max(axis=1) + neg) / D
    complementarity = (np.abs(lam) * np.abs(slack)).max(axis=1, initial=0.0) / (D * R)
    return max_violation, stationarity, complementarity


# ----------------------------------------------------------------------------------------------------
# input validation
# ----------------------------------------------------------------------------------------------------
def _check_weight(W: np.ndarray) -> None:
    if not np.all(np.isfinite(W)):
        raise ModelError("W must be finite (got NaN or inf); pass a symmetric positive definite (2, 2) matrix")
    sym = np.abs(W[..., 0, 1] - W[..., 1, 0])
    if np.any(sym > 1e-12 * np.maximum(1.0, np.abs(W).max(axis=(-2, -1)))):
        raise ModelError("W must be symmetric (W[0, 1] == W[1, 0])")
    det = W[..., 0, 0] * W[..., 1, 1] - W[..., 0, 1] ** 2
    if np.any(W[..., 0, 0] <= 0.0) or np.any(det <= 0.0):
        raise ModelError("W must be positive definite (W[0, 0] > 0 and det(W) > 0)")


def _as_batch(a0, G, h, W):
    a0 = np.asarray(a0, dtype=float)
    G = np.asarray(G, dtype=float)
    h = np.asarray(h, dtype=float)
    if a0.ndim != 2 or a0.shape[1] != 2:
        raise ModelError(f"a0 must have shape (n, 2), got {a0.shape}")
    n = a0.shape[0]
    if G.ndim != 3 or G.shape[0] != n or G.shape[2] != 2:
        raise ModelError(f"G must have shape (n, m, 2) = ({n}, m, 2), got {G.shape}")
    m = G.shape[1]
    if h.shape != (n, m):
        raise ModelError(f"h must have shape (n, m) = ({n}, {m}), got {h.shape}")
    if W is None:
        W = np.broadcast_to(np.eye(2), (n, 2, 2))
    else:
        W = np.asarray(W, dtype=float)
        if W.shape == (2, 2):
            W = np.broadcast_to(W, (n, 2, 2))
        elif W.shape != (n, 2, 2):
            raise ModelError(f"W must have shape (2, 2) or (n, 2, 2) = ({n}, 2, 2), got {W.shape}")
    for name, arr in (("a0", a0), ("G", G), ("h", h)):
        if not np.all(np.isfinite(arr)):
            raise ModelError(f"{name} contains NaN or inf; every QP datum must be finite")
    _check_weight(W)
    return a0, G, h, W


# ----------------------------------------------------------------------------------------------------
# the vectorised solver
# ----------------------------------------------------------------------------------------------------
def _pairs(m: int) -> np.ndarray:
    return np.array(list(itertools.combinations(range(m), 2)), dtype=int).reshape(-1, 2)


def _triples(m: int) -> np.ndarray:
    return np.array(list(itertools.combinations(range(m), 3)), dtype=int).reshape(-1, 3)


def _transform(a0, G, h, W):
    """Cholesky change of variables: unit rows U (n, m, 2), offsets beta (n, m), row norms, L^{-T}."""
    l11 = np.sqrt(W[:, 0, 0])
    l21 = W[:, 1, 0] / l11
    l22 = np.sqrt(W[:, 1, 1] - l21**2)
    # L^{-T} = [[1/l11, -l21/(l11 l22)], [0, 1/l22]]
    t00, t01, t11 = 1.0 / l11, -l21 / (l11 * l22), 1.0 / l22
    gx, gy = G[..., 0], G[..., 1]
    cx = gx * t00[:, None]
    cy = gx * t01[:, None] + gy * t11[:, None]
    b = h - gx * a0[:, 0, None] - gy * a0[:, 1, None]
    cn = np.sqrt(cx * cx + cy * cy)
    zero = cn == 0.0
    scale = np.where(zero, 1.0, cn)
    U = np.stack([cx / scale, cy / scale], axis=-1)
    beta = b / scale
    return U, beta, scale, zero, (t00, t01, t11)


def _solve_pair(uix, uiy, bi, ujx, ujy, bj):
    """Intersection z of the lines u_i z = b_i, u_j z = b_j and the multipliers of 2 z + l_i u_i + l_j u_j = 0."""
    det = uix * ujy - uiy * ujx
    ok = np.abs(det) > _DET_EPS
    d = np.where(ok, det, 1.0)
    zx = (bi * ujy - bj * uiy) / d
    zy = (uix * bj - ujx * bi) / d
    li = (-2.0 * zx * ujy + 2.0 * zy * ujx) / d
    lj = (-2.0 * zy * uix + 2.0 * zx * uiy) / d
    return ok, zx, zy, li, lj


@functools.lru_cache(maxsize=64)
def _farkas_index(m: int):
    """Row triples (i, j, k) of m rows with the flat (m * m) positions of the pairs (j, k), (k, i), (i, j),
    and the row pairs (i, j); cached per m."""
    T, P = _triples(m), _pairs(m)
    return T, T[:, 1] * m + T[:, 2], T[:, 2] * m + T[:, 0], T[:, 0] * m + T[:, 1], P


def _farkas_batch(U, beta, zero):
    """Best Farkas vector over triples, antiparallel pairs and zero rows of the unit rows.

    Returns ``(y (n, m), t (n,))`` with y >= 0, sum(y) = 1 (unit rows), ``U^T y = 0`` and
    ``t = -beta^T y``; t > 0 certifies infeasibility (t = 0 where nothing was found).
    For a triple (i, j, k) the vector is ``y ~ (u_j x u_k, u_k x u_i, u_i x u_j)`` (2-D cross products,
    taken from the (n, m, m) table of all of them), kept when its entries share one sign.
    """
    n, m = beta.shape
    y_best = np.zeros((n, m))
    t_best = np.zeros(n)
    rows = np.arange(n)
    zbad = zero & (beta < 0.0)
    if np.any(zbad):
        k = np.argmin(np.where(zbad, beta, np.inf), axis=1)
        r = np.flatnonzero(zbad.any(axis=1))
        y_best[r, k[r]] = 1.0
        t_best[r] = -beta[r, k[r]]
    T, jk, ki, ij, P = _farkas_index(m)
    ux, uy = U[..., 0], U[..., 1]
    if T.size:
        X = (ux[:, :, None] * uy[:, None, :] - ux[:, None, :] * uy[:, :, None]).reshape(n, m * m)
        y0, y1, y2 = X[:, jk], X[:, ki], X[:, ij]  # (n, T) each
        s = y0 + y1 + y2
        neg = s < 0.0
        for y in (y0, y1, y2):
            np.negative(y, out=y, where=neg)
        np.abs(s, out=s)
        thr = -1e-15 * s
        ok = (s > _DET_EPS) & (y0 >= thr) & (y1 >= thr) & (y2 >= thr)
        d = np.where(ok, s, 1.0)
        for y in (y0, y1, y2):
            np.maximum(y, 0.0, out=y)
            y /= d
        t = y0 * beta[:, T[:, 0]]
        t += y1 * beta[:, T[:, 1]]
        t += y2 * beta[:, T[:, 2]]
        np.negative(t, out=t)
        t[~ok] = -np.inf
        kb = np.argmax(t, axis=1)
        tb = t[rows, kb]
        r = np.flatnonzero(tb > t_best)
        y_best[r] = 0.0
        for c, y in enumerate((y0, y1, y2)):
            y_best[r, T[kb[r], c]] = y[r, kb[r]]
        t_best[r] = tb[r]
    if P.size:
        p0, p1 = P[:, 0], P[:, 1]
        sx, sy = np.abs(ux[:, p0] + ux[:, p1]), np.abs(uy[:, p0] + uy[:, p1])
        nz = ~zero
        anti = (np.maximum(sx, sy) <= 1e-14) & nz[:, p0] & nz[:, p1]
        t = np.where(anti, -0.5 * (beta[:, p0] + beta[:, p1]), -np.inf)
        kb = np.argmax(t, axis=1)
        tb = t[rows, kb]
        r = np.flatnonzero(tb > t_best)
        y_best[r] = 0.0
        y_best[r, p0[kb[r]]] = 0.5
        y_best[r, p1[kb[r]]] = 0.5
        t_best[r] = tb[r]
    return y_best, t_best


def _dual_active_set(U, beta, tol_f, *, max_iter: int):
    """Goldfarb-Idnani style dual active-set iterations in the plane, vectorised over instances.

    Start at z = 0 with no active row. While some row is violated, add the most violated row j and
    move to the minimiser over the rows of the current active set plus j, which has j active and is
    one of at most three candidates ({j}, {j, i1}, {j, i2}). ||z|| strictly increases, so no active
    set repeats. Returns ``z (n, 2)``, ``act (n, 2)`` row indices (-1 none), ``lam (n, 2)`` (unit-row
    multipliers), ``state`` (n,) int8: 0 converged, 1 the sub-problem of <= 3 rows is infeasible (so is
    the whole), 2 not converged in ``max_iter`` (the caller falls back to enumeration).
    """
    n, m = beta.shape
    z = np.zeros((n, 2))
    act = np.full((n, 2), -1)
    lam = np.zeros((n, 2))
    state = np.full(n, 2, np.int8)
    live = np.arange(n)
    for _ in range(max_iter):
        if live.size == 0:
            break
        Ul, bl = U[live], beta[live]
        zl = z[live]
        r = Ul[..., 0] * zl[:, 0, None] + Ul[..., 1] * zl[:, 1, None] - bl
        j = np.argmax(r, axis=1)
        k = np.arange(live.size)
        # the feasibility tolerance grows with |z| too: a vertex far out (nearly parallel rows) is on its
        # own rows only to rounding of order eps |z| / sin(angle)
        conv = r[k, j] <= np.maximum(tol_f[live], _SEL_FEAS * (np.abs(zl[:, 0]) + np.abs(zl[:, 1])))
        state[live[conv]] = 0
        keep = ~conv
        live, j, Ul, bl, k = live[keep], j[keep], Ul[keep], bl[keep], np.arange(int(keep.sum()))
        if live.size == 0:
            break
        a1, a2 = act[live, 0], act[live, 1]
        ujx, ujy, bj = Ul[k, j, 0], Ul[k, j, 1], bl[k, j]
        dtol = _SEL_DUAL
        ftol = tol_f[live]

        def row_ok(zx, zy, idx, Ul=Ul, bl=bl, k=k, ftol=ftol):
            safe = np.maximum(idx, 0)
            v = Ul[k, safe, 0] * zx + Ul[k, safe, 1] * zy - bl[k, safe]
            return (idx < 0) | (v <= np.maximum(ftol, _SEL_FEAS * (np.abs(zx) + np.abs(zy))))

        # candidate {j}
        z0x, z0y = bj * ujx, bj * ujy
        l0 = -2.0 * bj
        v0 = (l0 >= -dtol * np.maximum(1.0, np.abs(bj))) & row_ok(z0x, z0y, a1) & row_ok(z0x, z0y, a2)
        o0 = np.where(v0, z0x**2 + z0y**2, np.inf)
        cands = [(o0, z0x, z0y, l0, np.zeros_like(l0), np.full_like(j, -1))]
        for ia, ib in ((a1, a2), (a2, a1)):
            s = np.maximum(ia, 0)
            ok, zx, zy, lj_, li_ = _solve_pair(ujx, ujy, bj, Ul[k, s, 0], Ul[k, s, 1], bl[k, s])
            dt = -dtol * np.maximum(1.0, np.abs(zx) + np.abs(zy))
            v = (ia >= 0) & ok & (lj_ >= dt) & (li_ >= dt) & row_ok(zx, zy, ib)
            cands.append((np.where(v, zx**2 + zy**2, np.inf), zx, zy, lj_, li_, ia))
        objs = np.stack([c[0] for c in cands])
        best = np.argmin(objs, axis=0)
        none = ~np.isfinite(objs[best, k])
        state[live[none]] = 1
        zx, zy, lj_, li_, other = (np.choose(best, [c[t] for c in cands]) for t in range(1, 6))
        upd = ~none
        u = live[upd]
        z[u, 0], z[u, 1] = zx[upd], zy[upd]
        act[u, 0] = j[upd]
        act[u, 1] = other[upd]
        lam[u, 0] = np.maximum(lj_[upd], 0.0)
        lam[u, 1] = np.where(other[upd] >= 0, np.maximum(li_[upd], 0.0), 0.0)
        live = u
    return z, act, lam, state


def _enumerate(U, beta, zero, tol_f):
    """Every candidate (origin, m projections, m(m-1)/2 intersections) of every instance; the cheapest
    KKT point. Returns ``z, act, lam`` as :func:`_dual_active_set` and ``found`` (n,) bool."""
    n, m = beta.shape
    P = _pairs(m)
    Zs = beta[..., None] * U
    lam_s = -2.0 * beta
    ok, zx, zy, li, lj = _solve_pair(U[:, P[:, 0], 0], U[:, P[:, 0], 1], beta[:, P[:, 0]],
                                     U[:, P[:, 1], 0], U[:, P[:, 1], 1], beta[:, P[:, 1]])
    Z = np.concatenate([np.zeros((n, 1, 2)), Zs, np.stack([zx, zy], axis=-1)], axis=1)  # (n, K, 2)
    lam_min = np.concatenate([np.zeros((n, 1)), lam_s, np.minimum(li, lj)], axis=1)
    struct_ok = np.concatenate([np.ones((n, 1), bool), ~zero, ok & ~zero[:, P[:, 0]] & ~zero[:, P[:, 1]]],
                               axis=1)
    viol = (Z[:, :, None, 0] * U[:, None, :, 0] + Z[:, :, None, 1] * U[:, None, :, 1]
            - beta[:, None, :]).max(axis=2)
    znorm2 = (Z**2).sum(axis=2)
    ftol = np.maximum(tol_f[:, None], _SEL_FEAS * np.abs(Z).sum(axis=2))
    kkt = struct_ok & (viol <= ftol) & (lam_min >= -_SEL_DUAL * np.maximum(1.0, np.sqrt(znorm2)))
    obj = np.where(kkt, znorm2, np.inf)
    kb = np.argmin(obj, axis=1)
    rows = np.arange(n)
    found = np.isfinite(obj[rows, kb])
    z = Z[rows, kb]
    act = np.full((n, 2), -1)
    lam = np.zeros((n, 2))
    single = (kb >= 1) & (kb <= m)
    act[single, 0] = kb[single] - 1
    lam[single, 0] = np.maximum(lam_s[single, kb[single] - 1], 0.0)
    pair = kb > m
    pk = kb[pair] - 1 - m
    act[pair, 0], act[pair, 1] = P[pk, 0], P[pk, 1]
    lam[pair, 0] = np.maximum(li[pair, pk], 0.0)
    lam[pair, 1] = np.maximum(lj[pair, pk], 0.0)
    return z, act, lam, found


def solve_qp2_batch(a0, G, h, *, W=None, method: str = "active-set", chunk: int = 8192,
                    farkas: bool = True) -> QPBatchSolution:
    """Solve n two-variable QPs ``min (a - a0)^T W (a - a0) s.t. G a <= h`` exactly, vectorised.

    Parameters
    ----------
    a0:
        (n, 2) the unfiltered actions, ft/frame.
    G, h:
        (n, m, 2) and (n, m): the rows ``G[k] a <= h[k]`` of instance k (bounds included as rows;
        a zero row ``0 <= h`` is allowed and pads instances with fewer rows).
    W:
        (2, 2) or (n, 2, 2) symmetric positive definite weight; identity if None.
    method:
        ``"active-set"`` (dual active-set iterations; instances that do not converge in 4 m + 4
        iterations go to enumeration) or ``"enumerate"`` (every candidate; the reference).
    chunk:
        Instances per block (bounds the work arrays).
    farkas:
        Search a Farkas certificate for instances without a KKT point (status :data:`QP_INFEASIBLE`
        when found). With False they are left :data:`QP_FAILED` (unclassified), for callers that only
        use optimal instances.

    Returns
    -------
    QPBatchSolution
        Optimal instances carry multipliers and residuals; infeasible ones a Farkas vector.
        Raises :class:`~safeopt.errors.ModelError` on NaN/inf data, a W that is not SPD or an
        unknown method.
    """
    if method not in ("active-set", "enumerate"):
        raise ModelError(f"unknown method {method!r}; use 'active-set' or 'enumerate'")
    a0, G, h, W = _as_batch(a0, G, h, W)
    n, m = h.shape
    if n == 0:
        e = np.zeros(0)
        return QPBatchSolution(np.zeros((0, 2)), np.zeros(0, np.int8), np.zeros((0, m)),
                               np.zeros((0, m), bool), e, e, e, e, np.zeros((0, m)), e)
    parts = [_solve_block(a0[s : s + chunk], G[s : s + chunk], h[s : s + chunk], W[s : s + chunk], method, farkas)
             for s in range(0, n, chunk)]
    if len(parts) == 1:
        return parts[0]
    return QPBatchSolution(*(np.concatenate([getattr(p, f) for p in parts])
                             for f in QPBatchSolution.__dataclass_fields__))


def _solve_block(a0, G, h, W, method, want_farkas=True) -> QPBatchSolution:
    n, m = h.shape
    U, beta, scale, zero, (t00, t01, t11) = _transform(a0, G, h, W)
    tol_f = _SEL_FEAS * np.maximum(1.0, np.abs(beta).max(axis=1, initial=0.0))
    zbad = (zero & (beta < 0.0)).any(axis=1)
    if m == 0:  # no row: a = a0
        z, act, lam2, found = np.zeros((n, 2)), np.full((n, 2), -1), np.zeros((n, 2)), np.ones(n, bool)
    elif method == "active-set":
        z, act, lam2, state = _dual_active_set(U, beta, tol_f, max_iter=4 * m + 4)
        state[zbad] = 1
        redo = np.flatnonzero(state == 2)
        if redo.size:
            zr, ar, lr, fr = _enumerate(U[redo], beta[redo], zero[redo], tol_f[redo])
            z[redo], act[redo], lam2[redo] = zr, ar, lr
            state[redo] = np.where(fr, 0, 1)
        found = state == 0
    else:
        z, act, lam2, found = _enumerate(U, beta, zero, tol_f)
        found &= ~zbad
    rows = np.arange(n)
    a = np.stack([a0[:, 0] + t00 * z[:, 0] + t01 * z[:, 1], a0[:, 1] + t11 * z[:, 1]], axis=1)
    lam = np.zeros((n, m))
    active = np.zeros((n, m), bool)
    for c in range(2):
        has = found & (act[:, c] >= 0)
        r, k = rows[has], act[has, c]
        lam[r, k] = lam2[has, c] / scale[r, k]
        active[r, k] = True
    status = np.where(found, QP_OPTIMAL, QP_FAILED).astype(np.int8)
    a = np.where(found[:, None], a, a0)
    farkas = np.zeros((n, m))
    infeas = np.zeros(n)
    if want_farkas and np.any(~found):
        nf = np.flatnonzero(~found)
        y_u, t = _farkas_batch(U[nf], beta[nf], zero[nf])
        y = np.where(zero[nf], y_u, y_u / scale[nf])
        cert = t > 0.0
        status[nf[cert]] = QP_INFEASIBLE
        farkas[nf[cert]] = y[cert]
        infeas[nf[cert]] = t[cert]
    mv, st, co = qp2_residuals(a0, G, h, W, a, lam)
    d = a - a0
    objective = W[:, 0, 0] * d[:, 0] ** 2 + 2.0 * W[:, 0, 1] * d[:, 0] * d[:, 1] + W[:, 1, 1] * d[:, 1] ** 2
    return QPBatchSolution(a, status, lam, active, mv, st, co, objective, farkas, infeas)


# ----------------------------------------------------------------------------------------------------
# the scalar solver (pure Python floats: the per-step latency path)
# ----------------------------------------------------------------------------------------------------
_FAST_PATH = True  # the "a0 already feasible" early return of solve_qp2 (tests switch it off to compare)
_INF = math.inf
_new_object = object.__new__


def _make_certificate(status, a, multipliers, active, max_violation, stationarity, complementarity, objective,
                      farkas, infeasibility) -> QPCertificate:
    """A :class:`QPCertificate` without the frozen dataclass's ten ``object.__setattr__`` calls (the hot
    path of :func:`solve_qp2`); the same object as ``QPCertificate(...)`` with these fields."""
    c = _new_object(QPCertificate)
    d = c.__dict__
    d["status"] = status
    d["a"] = a
    d["multipliers"] = multipliers
    d["active"] = active
    d["max_violation"] = max_violation
    d["stationarity"] = stationarity
    d["complementarity"] = complementarity
    d["objective"] = objective
    d["farkas"] = farkas
    d["infeasibility"] = infeasibility
    return c


def _shape_error(a0, G, h, W) -> ModelError:
    def shape(x):
        try:
            return np.shape(x)
        except ValueError:  # ragged nested lists
            return "ragged"

    return ModelError(f"solve_qp2 expects a0 (2,), G (m, 2), h (m,), W (2, 2) of real numbers; got a0 {shape(a0)}, "
                      f"G {shape(G)}, h {shape(h)}, W {None if W is None else shape(W)}")


def _nonfinite(*arrays) -> bool:
    return not all(np.all(np.isfinite(np.asarray(x, dtype=float))) for x in arrays if x is not None)


# the compiled kernel (safeopt.merge.filters.qp_kernel): imported and compiled on the first solve_qp2 call
_USE_NUMBA = os.environ.get("SAFEOPT_NO_NUMBA", "").strip().lower() in ("", "0", "false", "no")
_KERNEL = None
_FARKAS = None  # qp_kernel.farkas_kernel (the Farkas search of _infeasible_scalar, compiled)
_F8 = np.dtype(float)


def _load_kernel():
    """Import the numba kernel (None, and the Python path from then on, where numba is not importable)."""
    global _KERNEL, _FARKAS, _USE_NUMBA
    try:
        from safeopt.merge.filters.qp_kernel import farkas_kernel, qp2_kernel
    except ImportError:
        _USE_NUMBA = False
        return None
    _KERNEL, _FARKAS = qp2_kernel, farkas_kernel
    return qp2_kernel


def _f8(x, a0, G, h, W) -> np.ndarray:
    """x as a float64 array (one numba specialisation for every caller); the shape error otherwise."""
    if type(x) is np.ndarray and x.dtype is _F8:
        return x
    try:
        return np.asarray(x, dtype=float)
    except (ValueError, TypeError):
        raise _shape_error(a0, G, h, W) from None


def _checked_inputs(a0, G, h, W):
    """The validation both scalar paths share: float64 arrays, shapes, finiteness, W symmetric positive
    definite. Returns ``(a0, G, h, ax0, ay0, w11, w12, w21, w22, m)``; raises :class:`ModelError`."""
    if type(a0) is not np.ndarray or a0.dtype is not _F8:
        a0 = _f8(a0, a0, G, h, W)
    if type(G) is not np.ndarray or G.dtype is not _F8:
        G = _f8(G, a0, G, h, W)
    if type(h) is not np.ndarray or h.dtype is not _F8:
        h = _f8(h, a0, G, h, W)
    if W is not None and (type(W) is not np.ndarray or W.dtype is not _F8):
        W = _f8(W, a0, G, h, W)
    try:  # wrong shapes and non-numbers surface as ValueError/TypeError here
        ax0, ay0 = a0.tolist()
        if h.ndim != 1:
            raise ValueError
        m = h.shape[0]
        if G.shape != (m, 2) and (m or G.size):
            raise ValueError
        if W is None:
            w11 = w22 = 1.0
            w12 = w21 = 0.0
        else:
            (w11, w12), (w21, w22) = W.tolist()
        finite = math.isfinite(ax0 + ay0 + w11 + w12 + w21 + w22)
    except (ValueError, TypeError):
        raise _shape_error(a0, G, h, W) from None
    if not finite:
        raise ModelError("a0, G, h and W must be finite (got NaN or inf); every QP datum must be finite")
    if w12 != w21 and abs(w12 - w21) > 1e-12 * max(1.0, abs(w11), abs(w22), abs(w12), abs(w21)):
        raise ModelError("W must be symmetric (W[0, 1] == W[1, 0])")
    if w11 <= 0.0 or w11 * w22 - w12 * w12 <= 0.0:
        raise ModelError("W must be positive definite (W[0, 0] > 0 and det(W) > 0)")
    l21 = w21 / math.sqrt(w11)  # the Cholesky pivot every path computes (as in _transform)
    if not w22 - l21 * l21 > 0.0:
        raise ModelError("W must be positive definite (W[0, 0] > 0 and det(W) > 0); it is numerically singular")
    return a0, G, h, ax0, ay0, w11, w12, w21, w22, m


def _no_rows_certificate(ax0: float, ay0: float) -> QPCertificate:
    """No row: a0 is optimal."""
    return _make_certificate("optimal", np.array((ax0, ay0)), np.zeros(0), (), 0.0, 0.0, 0.0, 0.0, np.zeros(0), 0.0)


def _solve_qp2_compiled(kernel, a0, G, h, W) -> QPCertificate:
    """:func:`solve_qp2` with the solve and certificate in the compiled kernel; validation and the rare
    paths as :func:`_solve_qp2_python` (the same checks, messages and results)."""
    a0, G, h, ax0, ay0, w11, w12, w21, w22, m = _checked_inputs(a0, G, h, W)
    if not m:
        return _no_rows_certificate(ax0, ay0)
    code, ax, ay, i1, lo1, i2, lo2, mv, st, co, obj = kernel(ax0, ay0, G.ravel(), h.ravel(), w11, w12, w21, w22,
                                                             _FAST_PATH)
    if code == 0:  # qp_kernel.K_OPTIMAL
        lam = np.zeros(m)
        if i1 >= 0:
            lam[i1] = lo1
            if i2 >= 0:
                lam[i2] = lo2
                active = (i1, i2) if i1 < i2 else (i2, i1)
            else:
                active = (i1,)
        else:
            active = ()
        return _make_certificate("optimal", np.array((ax, ay)), lam, active, mv, st, co, obj, np.zeros(m), 0.0)
    if code == 1:  # K_FEASIBLE_A0: a0 is feasible, the certificate is exactly zero
        return _make_certificate("optimal", np.array((ax0, ay0)), np.zeros(m), (), 0.0, 0.0, 0.0, 0.0,
                                 np.zeros(m), 0.0)
    if code == 3 and _nonfinite(G, h):  # K_NONFINITE: NaN/inf data, or else a violated zero row or an overflow
        raise ModelError("a0, G, h and W must be finite (got NaN or inf); every QP datum must be finite")
    if code == 2 or code == 3:  # K_INFEASIBLE (or a non-finite row pass of finite data): the Farkas search
        y = np.zeros(m)
        found, t, mv = _FARKAS(ax0, ay0, G.ravel(), h.ravel(), w11, w21, w22, y)
        if found:
            return _make_certificate("infeasible", np.array((ax0, ay0)), np.zeros(m), (), mv, 0.0, 0.0, 0.0, y, t)
        return _infeasible_scalar(a0, G, h, W, G.ravel().tolist(), h.tolist(), ax0, ay0, w11, w21, w22)
    if code == 5:  # K_SINGULAR_W
        raise ModelError("W must be positive definite (W[0, 0] > 0 and det(W) > 0); it is numerically singular")
    return _via_batch(a0, G, h, W)  # K_BATCH


def solve_qp2(a0, G, h, *, W=None) -> QPCertificate:
    """Solve one QP ``min (a - a0)^T W (a - a0) s.t. G a <= h`` exactly (the per-step latency path).

    Parameters: ``a0`` (2,) ft/frame, ``G`` (m, 2), ``h`` (m,), ``W`` (2, 2) SPD or None (identity);
    lists or arrays. Returns the :class:`QPCertificate` of the answer (optimal, or infeasible with its
    Farkas vector); raises :class:`~safeopt.errors.ModelError` on bad shapes, NaN/inf or a W that is not SPD.

    The dual active-set iterations of :func:`solve_qp2_batch` in Python floats (numpy only for the
    conversions and the output arrays). The rows are normalised once in the original variables,
    ``n_i = g_i / |g_i|``, ``e_i = h_i / |g_i|``, and every iterate ``a`` is checked against ALL rows
    through ``v_i = n_i a - e_i`` (the violation of row i at ``a`` as a distance, ft/frame). The most
    violated row j is added; the candidates {j}, {j, i1}, {j, i2} are computed in the Cholesky variables
    with the formulas of the vectorised solver (so the same final active set gives bitwise the same
    ``a`` and multipliers). The iterations stop when ``max_i v_i <= 1e-13 R`` (R the certificate's
    length scale); that last pass is the certificate's primal violation, and the stationarity and
    complementarity residuals are computed from (a, lambda) and G, h, W in the original variables, with
    the scalings of :func:`qp2_residuals`. ``a0`` already feasible (every ``v_i <= 0`` at ``a0``) returns
    at once with zero multipliers and zero residuals (the general path gives the same certificate).
    Infeasible instances get the Farkas search of :func:`_farkas_batch` in floats
    (:func:`_infeasible_scalar`, the same vector and relaxation); the rare instance that does not
    converge in ``4 m + 4`` steps, or has no certificate either way, goes to the vectorised code.

    Two implementations of this one algorithm: numba-compiled kernels (:mod:`~safeopt.merge.filters.qp_kernel`:
    the solve and certificate, and the Farkas search; used when numba is importable, compiled or loaded
    from numba's cache on the first call that needs them, never at import) and the pure-Python code
    (the fallback; forced by ``SAFEOPT_NO_NUMBA=1`` in the environment when this module is imported, or
    by setting ``qp_solver._USE_NUMBA = False``). They perform the same floating-point operations in the
    same order and return the same certificate bit for bit. Input validation is Python for both (the
    same checks and messages); the instances the kernels hand back (not converged in ``4 m + 4``
    steps, a row whose Cholesky-variable norm underflows, a numerically singular W) take the Python
    route described above.
    """
    if _USE_NUMBA:
        kernel = _KERNEL or _load_kernel()
        if kernel is not None:
            return _solve_qp2_compiled(kernel, a0, G, h, W)
    return _solve_qp2_python(a0, G, h, W)


def _solve_qp2_python(a0, G, h, W) -> QPCertificate:
    """:func:`solve_qp2` in Python floats (the fallback of the compiled kernel; the reference it is tested against)."""
    a0, G, h, ax0, ay0, w11, w12, w21, w22, m = _checked_inputs(a0, G, h, W)
    if not m:
        return _no_rows_certificate(ax0, ay0)
    hl = h.tolist()
    Gf = G.ravel().tolist()
    # unit rows (n_x, n_y, e) in the original variables; a zero row 0 <= h is (0, 0, 0) when h >= 0 (never
    # violated, no part of R) and (0, 0, -inf) otherwise (then infeasible: its Farkas search)
    it = iter(Gf)
    hypot = math.hypot
    try:
        N = [(gx / g, gy / g, hi / g) if (g := hypot(gx, gy)) else (0.0, 0.0, 0.0 if 0.0 <= hi < _INF else -_INF)
             for gx, gy, hi in zip(it, it, hl)]
        v = [x * ax0 + y * ay0 - e for x, y, e in N]
        finite = math.isfinite(sum(v))
    except (ValueError, TypeError):
        raise _shape_error(a0, G, h, W) from None
    if not finite:  # NaN/inf in G or h, a violated zero row 0 <= h < 0, or an overflow
        if _nonfinite(G, h):
            raise ModelError("a0, G, h and W must be finite (got NaN or inf); every QP datum must be finite")
        return _infeasible_scalar(a0, G, h, W, Gf, hl, ax0, ay0, w11, w21, w22)
    mx = max(v)
    if mx <= 0.0 and _FAST_PATH:  # a0 is feasible: no QP, and the certificate is exactly zero
        return _make_certificate("optimal", np.array((ax0, ay0)), np.zeros(m), (), 0.0, 0.0, 0.0, 0.0,
                                 np.zeros(m), 0.0)
    R = R0 = max(1.0, abs(ax0), abs(ay0), max(map(abs, map(_K2, N))))
    # W = L L^T in closed form (as _transform); T = L^{-T} = [[i11, t01], [0, i22]]
    l11 = math.sqrt(w11)
    l21 = w21 / l11
    l22 = w22 - l21 * l21
    if not l22 > 0.0:
        raise ModelError("W must be positive definite (W[0, 0] > 0 and det(W) > 0); it is numerically singular")
    l22 = math.sqrt(l22)
    i11, t01, i22 = 1.0 / l11, -l21 / (l11 * l22), 1.0 / l22
    # dual active-set iterations in z = L^T (a - a0): the active rows i1 (the last added) and i2 as z-space
    # unit rows (u_x, u_y, beta) with |c| = |L^{-1} g| and their unit-row multipliers l1, l2
    sqrt = math.sqrt
    sel_feas, sel_dual, det_eps = _SEL_FEAS, _SEL_DUAL, _DET_EPS
    ax, ay = ax0, ay0
    i1 = i2 = -1
    l1 = l2 = 0.0
    u1x = u1y = b1 = c1 = u2x = u2y = b2 = c2 = 0.0
    left = 4 * m + 4
    if mx > sel_feas * R:  # the first step: the projection onto the most violated row j (bj < 0)
        j = v.index(mx)
        gx, gy = Gf[j + j], Gf[j + j + 1]
        cx = gx * i11
        cy = gx * t01 + gy * i22
        c1 = sqrt(cx * cx + cy * cy)
        if c1 == 0.0:  # only an underflowing row: the vectorised code decides
            return _via_batch(a0, G, h, W)
        u1x, u1y, b1 = cx / c1, cy / c1, (hl[j] - gx * ax0 - gy * ay0) / c1
        bx, by, l1, i1 = b1 * u1x, b1 * u1y, -2.0 * b1, j
        if l1 < 0.0:
            return _via_batch(a0, G, h, W)
        ax = ax0 + i11 * bx + t01 * by
        ay = ay0 + i22 * by
        v = [x * ax + y * ay - e for x, y, e in N]
        mx = max(v)
        R = max(R0, abs(ax), abs(ay))
    while mx > 0.0 and mx > sel_feas * R:
        left -= 1
        if left < 0:
            return _via_batch(a0, G, h, W)
        j = v.index(mx)
        gx, gy = Gf[j + j], Gf[j + j + 1]
        cx = gx * i11
        cy = gx * t01 + gy * i22
        cj = sqrt(cx * cx + cy * cy)
        if cj == 0.0:
            return _via_batch(a0, G, h, W)
        ujx, ujy, bj = cx / cj, cy / cj, (hl[j] - gx * ax0 - gy * ay0) / cj
        best = 0
        # candidate {j} (drops i1 and i2)
        if bj <= 0.0 or 2.0 * bj <= sel_dual * max(1.0, bj):
            px, py = bj * ujx, bj * ujy
            r1 = u1x * px + u1y * py - b1
            r2 = u2x * px + u2y * py - b2 if i2 >= 0 else 0.0
            if r1 <= 0.0 and r2 <= 0.0 or max(r1, r2) <= sel_feas * max(1.0, abs(bj), abs(b1), abs(b2)):
                best = 1
                bo, bx, by, blj, bli = px * px + py * py, px, py, -2.0 * bj, 0.0
        if not best:  # ({j} is the nearest point of row j: when it is admissible, no pair is nearer)
            # candidate {j, i1} (drops i2)
            det = ujx * u1y - ujy * u1x
            if det > det_eps or det < -det_eps:
                px = (bj * u1y - b1 * ujy) / det
                py = (ujx * b1 - u1x * bj) / det
                lj = (-2.0 * px * u1y + 2.0 * py * u1x) / det
                li = (-2.0 * py * ujx + 2.0 * px * ujy) / det
                s = abs(px) + abs(py)
                dt = -sel_dual * (s if s > 1.0 else 1.0)
                if lj >= dt and li >= dt and (i2 < 0 or (r := u2x * px + u2y * py - b2) <= 0.0
                                              or r <= sel_feas * max(1.0, s, abs(b2))):
                    o = px * px + py * py
                    if not best or o < bo:
                        best = 2
                        bo, bx, by, blj, bli = o, px, py, lj, li
            # candidate {j, i2} (drops i1)
            if i2 >= 0:
                det = ujx * u2y - ujy * u2x
                if det > det_eps or det < -det_eps:
                    px = (bj * u2y - b2 * ujy) / det
                    py = (ujx * b2 - u2x * bj) / det
                    lj = (-2.0 * px * u2y + 2.0 * py * u2x) / det
                    li = (-2.0 * py * ujx + 2.0 * px * ujy) / det
                    s = abs(px) + abs(py)
                    dt = -sel_dual * (s if s > 1.0 else 1.0)
                    if lj >= dt and li >= dt and ((r := u1x * px + u1y * py - b1) <= 0.0
                                                  or r <= sel_feas * max(1.0, s, abs(b1))):
                        o = px * px + py * py
                        if not best or o < bo:
                            best = 3
                            bo, bx, by, blj, bli = o, px, py, lj, li
        if not best:  # the <= 3-row sub-problem is infeasible: so is the whole
            return _infeasible_scalar(a0, G, h, W, Gf, hl, ax0, ay0, w11, w21, w22)
        if best == 1:
            i2, l2 = -1, 0.0
            u2x = u2y = b2 = c2 = 0.0
        elif best == 2:
            i2, l2, u2x, u2y, b2, c2 = i1, (bli if bli > 0.0 else 0.0), u1x, u1y, b1, c1
        else:
            l2 = bli if bli > 0.0 else 0.0
        i1, l1, u1x, u1y, b1, c1 = j, (blj if blj > 0.0 else 0.0), ujx, ujy, bj, cj
        # the new iterate in the original variables (as solve_qp2_batch), and every row's violation there
        ax = ax0 + i11 * bx + t01 * by
        ay = ay0 + i22 * by
        v = [x * ax + y * ay - e for x, y, e in N]
        mx = max(v)
        R = max(R0, abs(ax), abs(ay))
    # --- the certificate in the original variables (qp2_residuals, in floats) -----------------------------
    dx, dy = ax - ax0, ay - ay0
    grx = 2.0 * (w11 * dx + w12 * dy)
    gry = 2.0 * (w21 * dx + w22 * dy)
    lam = np.zeros(m)
    if i1 >= 0:
        lo = l1 / c1
        lam[i1] = lo
        gx, gy = Gf[i1 + i1], Gf[i1 + i1 + 1]
        rx, ry = grx + gx * lo, gry + gy * lo
        lam_g = lo * hypot(gx, gy)
        comp = lo * abs(hl[i1] - gx * ax - gy * ay)
        if i2 >= 0:
            lo = l2 / c2
            lam[i2] = lo
            gx, gy = Gf[i2 + i2], Gf[i2 + i2 + 1]
            rx += gx * lo
            ry += gy * lo
            lam_g += lo * hypot(gx, gy)
            c = lo * abs(hl[i2] - gx * ax - gy * ay)
            if c > comp:
                comp = c
            active = (i1, i2) if i1 < i2 else (i2, i1)
        else:
            active = (i1,)
    else:
        rx, ry, lam_g, comp, active = grx, gry, 0.0, 0.0, ()
    D = max(1.0, abs(grx), abs(gry), lam_g)
    return _make_certificate("optimal", np.array((ax, ay)), lam, active, (mx if mx > 0.0 else 0.0) / R,
                             max(abs(rx), abs(ry)) / D, comp / (D * R), 0.5 * (dx * grx + dy * gry), np.zeros(m),
                             0.0)


def _infeasible_scalar(a0, G, h, W, Gf, hl, ax0, ay0, w11, w21, w22) -> QPCertificate:
    """The certificate of an instance without a KKT point, in Python floats: the Farkas search of
    :func:`_farkas_batch` (zero rows, then every triple, then antiparallel pairs, over the unit rows of the
    Cholesky variables; the same formulas, so the same ``farkas`` and ``infeasibility``), and the residuals
    of :func:`qp2_residuals` at ``a = a0``, ``lambda = 0``. Without a certificate the vectorised code decides."""
    sqrt = math.sqrt
    m = len(hl)
    l11 = sqrt(w11)
    l21 = w21 / l11
    l22 = sqrt(w22 - l21 * l21)
    t00, t01, t11 = 1.0 / l11, -l21 / (l11 * l22), 1.0 / l22
    UX, UY, B, S = [], [], [], []
    for k in range(m):
        gx, gy = Gf[k + k], Gf[k + k + 1]
        cx = gx * t00
        cy = gx * t01 + gy * t11
        b = hl[k] - gx * ax0 - gy * ay0
        c = sqrt(cx * cx + cy * cy)
        if c == 0.0:
            UX.append(cx), UY.append(cy), B.append(b), S.append(0.0)
        else:
            UX.append(cx / c), UY.append(cy / c), B.append(b / c), S.append(c)
    t_best, y_best = 0.0, {}
    kz = -1
    for k in range(m):  # a zero row 0 <= b < 0 (the most negative)
        if S[k] == 0.0 and B[k] < 0.0 and (kz < 0 or B[k] < B[kz]):
            kz = k
    if kz >= 0:
        t_best, y_best = -B[kz], {kz: 1.0}
    tb, yb = -_INF, None
    # X[i][j] = u_i x u_j for i < j (u_k x u_i = -(u_i x u_k) exactly)
    X = [[UX[i] * UY[j] - UX[j] * UY[i] for j in range(m)] for i in range(m)]
    for i, j, k in itertools.combinations(range(m), 3):
        y0 = X[j][k]
        y1 = -X[i][k]
        y2 = X[i][j]
        s = y0 + y1 + y2
        if s < 0.0:
            y0, y1, y2, s = -y0, -y1, -y2, -s
        thr = -1e-15 * s
        if s > _DET_EPS and y0 >= thr and y1 >= thr and y2 >= thr:
            y0 = (y0 if y0 > 0.0 else 0.0) / s
            y1 = (y1 if y1 > 0.0 else 0.0) / s
            y2 = (y2 if y2 > 0.0 else 0.0) / s
            t = -(y0 * B[i] + y1 * B[j] + y2 * B[k])
            if t > tb:
                tb, yb = t, {i: y0, j: y1, k: y2}
    if tb > t_best:
        t_best, y_best = tb, yb
    tb, yb = -_INF, None
    for i, j in itertools.combinations(range(m), 2):
        if S[i] != 0.0 and S[j] != 0.0 and abs(UX[i] + UX[j]) <= 1e-14 and abs(UY[i] + UY[j]) <= 1e-14:
            t = -0.5 * (B[i] + B[j])
            if t > tb:
                tb, yb = t, {i: 0.5, j: 0.5}
    if tb > t_best:
        t_best, y_best = tb, yb
    if not t_best > 0.0:
        return _via_batch(a0, G, h, W)
    farkas = np.zeros(m)
    for k, y in y_best.items():
        farkas[k] = y / S[k] if S[k] != 0.0 else y
    # the residuals of a = a0, lambda = 0 (qp2_residuals): only the primal violation can be non-zero
    R, viol = max(1.0, abs(ax0), abs(ay0)), 0.0
    for k in range(m):
        gx, gy = Gf[k + k], Gf[k + k + 1]
        g = sqrt(gx * gx + gy * gy)
        if g > 0.0:
            R = max(R, abs(hl[k]) / g)
            viol = max(viol, -(hl[k] - gx * ax0 - gy * ay0) / g)
        else:
            viol = max(viol, -hl[k])
    return _make_certificate("infeasible", np.array((ax0, ay0)), np.zeros(m), (), viol / R, 0.0, 0.0, 0.0, farkas,
                             t_best)


def _via_batch(a0, G, h, W) -> QPCertificate:
    sol = solve_qp2_batch(np.asarray(a0, float)[None], np.asarray(G, float).reshape(-1, 2)[None],
                          np.asarray(h, float)[None], W=None if W is None else np.asarray(W, float))
    return sol.certificate(0)


# ----------------------------------------------------------------------------------------------------
# reference instances (tests and benchmarks)
# ----------------------------------------------------------------------------------------------------
def random_qp2_instances(rng: np.random.Generator, n: int, *, m_rows: int = 4,
                         infeasible_share: float = 0.1):
    """n random instances shaped like the filter's QP: ``m_rows`` random rows plus 4 box-bound rows.

    Feasible instances: rows through random points around a random interior point (so the polygon is
    non-empty) with a0 drawn to violate some rows; a share ``infeasible_share`` gets one extra
    contradiction (a row's reversal shifted past it), so the polygon is empty. Returns
    ``(a0 (n, 2), G (n, m_rows + 5, 2), h (n, m_rows + 5), W (n, 2, 2), infeasible (n,) bool)``;
    feasible instances carry a zero padding row ``0 <= 1`` in the last slot.
    """
    p = rng.normal(0.0, 1.0, (n, 2))  # an interior point
    ang = rng.uniform(0.0, 2 * np.pi, (n, m_rows))
    Gr = np.stack([np.cos(ang), np.sin(ang)], axis=-1) * rng.uniform(0.2, 5.0, (n, m_rows, 1))
    hr = np.einsum("nmd,nd->nm", Gr, p) + rng.exponential(0.5, (n, m_rows))
    lo, hi = p - rng.uniform(0.5, 3.0, (n, 2)), p + rng.uniform(0.5, 3.0, (n, 2))
    Gb = np.broadcast_to(np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]), (n, 4, 2))
    hb = np.stack([hi[:, 0], -lo[:, 0], hi[:, 1], -lo[:, 1]], axis=1)
    infeasible = rng.random(n) < infeasible_share
    k = rng.integers(0, m_rows, n)
    g_extra = -Gr[np.arange(n), k]
    h_extra = -(hr[np.arange(n), k] + rng.uniform(0.01, 1.0, n) * np.linalg.norm(g_extra, axis=1))
    G_pad = np.where(infeasible[:, None], g_extra, 0.0)
    h_pad = np.where(infeasible, h_extra, 1.0)
    G = np.concatenate([Gr, Gb, G_pad[:, None, :]], axis=1)
    h = np.concatenate([hr, hb, h_pad[:, None]], axis=1)
    a0 = p + rng.normal(0.0, 2.5, (n, 2))
    A = rng.normal(0.0, 1.0, (n, 2, 2))
    W = np.einsum("nij,nkj->nik", A, A) + 0.1 * np.eye(2)
    return a0, G, h, W, infeasible
