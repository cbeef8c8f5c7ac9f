"""The vectorised exact solver of n two-variable QPs, with its own certificate.

The problem (n instances at once)::

    minimise    (a - a0)^T W (a - a0)          a in R^2, W (2, 2) symmetric positive definite
    subject to  G a <= h                        G (m, 2), h (m,)  (box bounds are rows too)

Method (docs/qp_filter.md, section "The exact solver"). With the Cholesky factor W = L L^T and
``z = L^T (a - a0)`` the problem is the Euclidean projection of the origin onto the polygon
``{z : C z <= b}``, ``C = G L^{-T}``, ``b = h - G a0``. In the plane the optimum has an active set of
rank 0, 1 or 2, so it is one of the finitely many candidates: the origin, the projection onto one
row's line, or the intersection of two rows' lines. A candidate that is primal feasible AND has
non-negative multipliers satisfies the KKT conditions, which for a strictly convex QP are sufficient:
it is THE optimum. :func:`solve_qp2_batch` runs dual active-set iterations over these candidates
(Goldfarb-Idnani in the plane: add the row most violated in z, move to the minimiser over the active
rows plus that row, at most three candidates per step; ``|z|`` increases strictly, so no active set
repeats). ``method="enumerate"`` evaluates every candidate of every instance and takes the cheapest
KKT point (the reference, and the fallback for an instance that does not converge). Infeasibility is
certified by :func:`~safeopt.solvers.qp2.farkas.farkas_search`.

**Units do not matter.** Before solving, a row whose largest entry leaves [2^-200, 2^200] is divided
by the power of two that brings it into [1, 2), W by a power of four where its scale leaves
[2^-256, 2^256], and the z-space lengths by a power of two where their scale leaves [1, 2^64); powers
of two are exact, so a moderate instance is solved exactly as given, and an instance scaled by 10^k
(rows, W or units) keeps its status and its rescaled answer. The certificate (:mod:`~safeopt.solvers.qp2.residuals`) is
computed from (a, lambda) in the ORIGINAL variables, independently of how they were found.
"""

from __future__ import annotations

import numpy as np

from safeopt.errors import ModelError
from safeopt.solvers.qp2.farkas import farkas_search, pairs
from safeopt.solvers.qp2.residuals import kkt_residuals
from safeopt.solvers.qp2.solution import QPBatchSolution
from safeopt.solvers.qp2.validation import as_batch, check_chunk, normalised_weight
from safeopt.solvers.status import Status

__all__ = ["solve_qp2_batch", "conditioning"]

# Candidate-selection tolerances (unit rows, the z-space of the docstring), relative to the problem's
# length scale; far below the acceptance tolerance so that selection never decides acceptance.
_SEL_FEAS = 1e-13
_SEL_DUAL = 1e-13
_DET_EPS = 1e-14
# A vertex of two rows at angle theta lies on its own rows only to about eps |z| / sin(theta): the
# feasibility tolerance at a vertex grows with 1/sin(theta) (a wedge of nearly antiparallel rows).
_WEDGE = 8.0 * float(np.finfo(float).eps)
_LENGTH_BAND = (1.0, 2.0**64)  # z-space length scales solved as they are


def _feas_tol(tol_f, zx, zy, sin):
    """The feasibility tolerance of a row at the point z (vertex of two rows at ``sin`` = sin(angle)):
    ``max(tol_f, |z|_1 max(_SEL_FEAS, _WEDGE / sin))``."""
    return np.maximum(tol_f, (np.abs(zx) + np.abs(zy)) * np.maximum(_SEL_FEAS, _WEDGE / sin))


def conditioning(W: np.ndarray) -> np.ndarray:
    """(n,) cond(W) = lambda_max / lambda_min of each SPD (2, 2) weight in ``W`` (n, 2, 2)."""
    return _conditioning(normalised_weight(W)[0])


def _conditioning(Wn: np.ndarray) -> np.ndarray:
    """:func:`conditioning` of weights already normalised (entries of moderate size)."""
    a, b, c = Wn[:, 0, 0], Wn[:, 0, 1], Wn[:, 1, 1]
    mean, r = 0.5 * (a + c), np.hypot(0.5 * (a - c), b)
    lo = (a * c - b * b) / (mean + r)  # lambda_min = det / lambda_max, without cancellation
    return (mean + r) / lo


def _row_scales(G: np.ndarray):
    """(n, m) the power of two that brings each row's largest entry into [1, 2), for the rows whose largest
    entry lies outside [2^-200, 2^200] (1 elsewhere, and for a zero row), or None when there is none:
    dividing a row by a power of two is exact and changes none of the solver's decisions, so only
    rows that could under- or overflow need it."""
    gmax = np.abs(G).max(axis=2)
    far = (gmax > 0.0) & ((gmax < 2.0**-200) | (gmax > 2.0**200))
    if not far.any():
        return None
    _, e = np.frexp(gmax)
    return np.where(far, np.ldexp(1.0, e - 1), 1.0)


def _length_exponent(beta: np.ndarray, zero: np.ndarray) -> np.ndarray:
    """(n,) the power of two j that brings the largest ``|beta|`` of the non-zero rows into [1, 2),
    where it lies outside :data:`_LENGTH_BAND` (0 inside, and for instances without such rows)."""
    S = np.where(zero, 0.0, np.abs(beta)).max(axis=1, initial=0.0)
    _, e = np.frexp(S)
    far = (S > 0.0) & ((S < _LENGTH_BAND[0]) | (S >= _LENGTH_BAND[1]))
    return np.where(far, e - 1, 0)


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
    """Intersection z of the lines u_i z = b_i, u_j z = b_j, the multipliers of 2 z + l_i u_i + l_j u_j = 0
    and ``|det| = sin(angle)`` of the two unit rows (1 where they are parallel)."""
    det = uix * ujy - uiy * ujx
    ok = np.abs(det) > _DET_EPS
    d = np.where(ok, det, 1.0)
    zx = (bi * ujy - bj * uiy) / d
    zy = (uix * bj - ujx * bi) / d
    li = (-2.0 * zx * ujy + 2.0 * zy * ujx) / d
    lj = (-2.0 * zy * uix + 2.0 * zx * uiy) / d
    return ok, zx, zy, li, lj, np.abs(d)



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
    kap = np.ones(n)  # sin(angle) of the active pair (1 with fewer than two active rows)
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
        conv = r[k, j] <= _feas_tol(tol_f[live], zl[:, 0], zl[:, 1], kap[live])
        state[live[conv]] = 0
        keep = ~conv
        live, j, Ul, bl, k = live[keep], j[keep], Ul[keep], bl[keep], np.arange(int(keep.sum()))
        if live.size == 0:
            break
        a1, a2 = act[live, 0], act[live, 1]
        ujx, ujy, bj = Ul[k, j, 0], Ul[k, j, 1], bl[k, j]
        dtol = _SEL_DUAL
        ftol = tol_f[live]

        def row_ok(zx, zy, idx, sin=1.0, Ul=Ul, bl=bl, k=k, ftol=ftol):
            if not np.any(idx >= 0):  # no such active row in the batch (the first two iterations)
                return True
            safe = np.maximum(idx, 0)
            v = Ul[k, safe, 0] * zx + Ul[k, safe, 1] * zy - bl[k, safe]
            return (idx < 0) | (v <= _feas_tol(ftol, zx, zy, sin))

        # candidate {j}
        z0x, z0y = bj * ujx, bj * ujy
        l0 = -2.0 * bj
        v0 = (l0 >= -dtol * np.maximum(1.0, np.abs(bj))) & row_ok(z0x, z0y, a1) & row_ok(z0x, z0y, a2)
        o0 = np.where(v0, z0x**2 + z0y**2, np.inf)
        cands = [(o0, z0x, z0y, l0, np.zeros_like(l0), np.full_like(j, -1), np.ones_like(l0))]
        for ia, ib in ((a1, a2), (a2, a1)):
            if not np.any(ia >= 0):  # no candidate {j, ia} in the batch
                continue
            s = np.maximum(ia, 0)
            ok, zx, zy, lj_, li_, sin = _solve_pair(ujx, ujy, bj, Ul[k, s, 0], Ul[k, s, 1], bl[k, s])
            dt = -dtol * np.maximum(1.0, np.abs(zx) + np.abs(zy))
            v = (ia >= 0) & ok & (lj_ >= dt) & (li_ >= dt) & row_ok(zx, zy, ib, sin)
            cands.append((np.where(v, zx**2 + zy**2, np.inf), zx, zy, lj_, li_, ia, sin))
        objs = np.stack([c[0] for c in cands])
        best = np.argmin(objs, axis=0)
        none = ~np.isfinite(objs[best, k])
        state[live[none]] = 1
        zx, zy, lj_, li_, other, sin = (np.choose(best, [c[t] for c in cands]) for t in range(1, 7))
        upd = ~none
        u = live[upd]
        z[u, 0], z[u, 1] = zx[upd], zy[upd]
        act[u, 0] = j[upd]
        act[u, 1] = other[upd]
        kap[u] = sin[upd]
        lam[u, 0] = np.maximum(lj_[upd], 0.0)
        lam[u, 1] = np.where(other[upd] >= 0, np.maximum(li_[upd], 0.0), 0.0)
        live = u
    return z, act, lam, state


def _enumerate(U, beta, zero, tol_f):
    """Every candidate (origin, m projections, m(m-1)/2 intersections) of every instance; the cheapest
    KKT point. Returns ``z, act, lam`` as :func:`_dual_active_set` and ``found`` (n,) bool."""
    n, m = beta.shape
    P = pairs(m)
    Zs = beta[..., None] * U
    lam_s = -2.0 * beta
    ok, zx, zy, li, lj, sin = _solve_pair(U[:, P[:, 0], 0], U[:, P[:, 0], 1], beta[:, P[:, 0]],
                                          U[:, P[:, 1], 0], U[:, P[:, 1], 1], beta[:, P[:, 1]])
    Z = np.concatenate([np.zeros((n, 1, 2)), Zs, np.stack([zx, zy], axis=-1)], axis=1)  # (n, K, 2)
    lam_min = np.concatenate([np.zeros((n, 1)), lam_s, np.minimum(li, lj)], axis=1)
    struct_ok = np.concatenate([np.ones((n, 1), bool), ~zero, ok & ~zero[:, P[:, 0]] & ~zero[:, P[:, 1]]],
                               axis=1)
    viol = (Z[:, :, None, 0] * U[:, None, :, 0] + Z[:, :, None, 1] * U[:, None, :, 1]
            - beta[:, None, :]).max(axis=2)
    znorm2 = (Z**2).sum(axis=2)
    sin_all = np.concatenate([np.ones((n, 1 + m)), sin], axis=1)
    ftol = _feas_tol(tol_f[:, None], Z[..., 0], Z[..., 1], sin_all)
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
        Instances per block (a positive integer; bounds the work arrays).
    farkas:
        Search a Farkas certificate for instances without a KKT point (status ``INFEASIBLE``
        when found). With False they are left ``NUMERICAL`` (unclassified), for callers that only
        use optimal instances.

    Returns
    -------
    QPBatchSolution
        Optimal instances carry multipliers and residuals; infeasible ones a Farkas vector.
        Raises :class:`~safeopt.errors.ModelError` on complex or NaN/inf data, wrong shapes, a W
        that is not SPD, a chunk that is not a positive integer or an unknown method.
    """
    if method not in ("active-set", "enumerate"):
        raise ModelError(f"unknown method {method!r}; use 'active-set' or 'enumerate'")
    chunk = check_chunk(chunk)
    a0, G, h, W = as_batch(a0, G, h, W)
    n, m = h.shape
    if n == 0:
        e = np.zeros(0)
        return QPBatchSolution(np.zeros((0, 2)), np.zeros(0, np.int8), np.zeros((0, m)),
                               np.zeros((0, m), bool), e, e, e, e, np.zeros((0, m)), e, e)
    parts = [_solve_block(a0[s : s + chunk], G[s : s + chunk], h[s : s + chunk], W[s : s + chunk], method, farkas)
             for s in range(0, n, chunk)]
    return parts[0] if len(parts) == 1 else QPBatchSolution.concatenate(parts)


def _normalised_rows(G: np.ndarray, h: np.ndarray):
    """Rows divided by :func:`_row_scales` (exact); a row whose bound overflows there is a zero row with
    the bound's sign (``0 <= +-1``: void, or infeasible alone). Returns ``(Gn, hn, scales)`` (scales None:
    no row needed it)."""
    rs = _row_scales(G)
    if rs is None:
        return G, h, None
    with np.errstate(over="ignore"):
        Gn, hn = G / rs[..., None], h / rs
    huge = np.isinf(hn)
    if np.any(huge):
        Gn = np.where(huge[..., None], 0.0, Gn)
        hn = np.where(huge, np.sign(hn), hn)
        rs = np.where(huge, 1.0, rs)
    return Gn, hn, rs


def _solve_z(U, beta, zero, tol_f, method):
    """The optimum in the normalised z-space: ``z (n, 2)``, active rows ``act (n, 2)``, unit-row
    multipliers ``lam2 (n, 2)`` and ``found (n,)`` (a KKT point)."""
    n, m = beta.shape
    zbad = (zero & (beta < 0.0)).any(axis=1)
    if m == 0:  # no row: a = a0
        return np.zeros((n, 2)), np.full((n, 2), -1), np.zeros((n, 2)), np.ones(n, bool)
    if method == "enumerate":
        z, act, lam2, found = _enumerate(U, beta, zero, tol_f)
        return z, act, lam2, found & ~zbad
    z, act, lam2, state = _dual_active_set(U, beta, tol_f, max_iter=4 * m + 4)
    state[zbad] = 1
    redo = np.flatnonzero(state == 2)
    if redo.size:
        zr, ar, lr, fr = _enumerate(U[redo], beta[redo], zero[redo], tol_f[redo])
        z[redo], act[redo], lam2[redo] = zr, ar, lr
        state[redo] = np.where(fr, 0, 1)
    return z, act, lam2, state == 0


def _solve_block(a0, G, h, W, method, want_farkas=True) -> QPBatchSolution:
    n, m = h.shape
    Gn, hn, rs = _normalised_rows(G, h)
    Wn, kw = normalised_weight(W)
    U, beta, scale, zero, (t00, t01, t11) = _transform(a0, Gn, hn, Wn)
    j = _length_exponent(beta, zero)
    scaled = bool(j.any() or kw.any())  # else every power of two below is 2^0: skipped, the same numbers
    if scaled:
        beta = np.ldexp(beta, -j[:, None])
    # the zero rows 0 <= h (padding) are no part of the length scale
    tol_f = _SEL_FEAS * np.maximum(1.0, np.where(zero, 0.0, np.abs(beta)).max(axis=1, initial=0.0))
    z, act, lam2, found = _solve_z(U, beta, zero, tol_f, method)
    zx, zy = (np.ldexp(z[:, 0], j), np.ldexp(z[:, 1], j)) if scaled else (z[:, 0], z[:, 1])
    a = np.stack([a0[:, 0] + t00 * zx + t01 * zy, a0[:, 1] + t11 * zy], axis=1)
    # back to the original rows: lambda_i = 2^(2 kw + j) mu_i / (|c_i| s_i) (docs/qp_filter.md, section 6)
    row_norm = scale if rs is None else scale * rs
    lam = np.zeros((n, m))
    active = np.zeros((n, m), bool)
    rows = np.arange(n)
    for c in range(2):
        has = found & (act[:, c] >= 0)
        r, k = rows[has], act[has, c]
        mu = lam2[has, c] / row_norm[r, k]
        lam[r, k] = np.ldexp(mu, 2 * kw[r] + j[r]) if scaled else mu
        active[r, k] = True
    status = np.where(found, Status.OPTIMAL.code, Status.NUMERICAL.code).astype(np.int8)
    a = np.where(found[:, None], a, a0)
    farkas = np.zeros((n, m))
    infeas = np.zeros(n)
    if want_farkas and np.any(~found):
        nf = np.flatnonzero(~found)
        y_u, t = farkas_search(U[nf], beta[nf], zero[nf])
        y = np.where(zero[nf], y_u, np.ldexp(y_u / row_norm[nf], kw[nf, None]))
        cert = t > 0.0
        status[nf[cert]] = Status.INFEASIBLE.code
        farkas[nf[cert]] = y[cert]
        infeas[nf[cert]] = np.ldexp(t[cert], kw[nf[cert]] + j[nf[cert]])
    mv, st, co = kkt_residuals(a0, G, h, W, a, lam)
    d = a - a0
    objective = W[:, 0, 0] * d[:, 0] ** 2 + 2.0 * W[:, 0, 1] * d[:, 0] * d[:, 1] + W[:, 1, 1] * d[:, 1] ** 2
    return QPBatchSolution(a, status, lam, active, mv, st, co, objective, farkas, infeas, _conditioning(Wn))
