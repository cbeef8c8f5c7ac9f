"""The compiled scalar path of :func:`safeopt.merge.filters.qp_solver.solve_qp2` (numba).

:func:`qp2_kernel` is the solve and certificate of ``solve_qp2`` (the pure-Python path of
:mod:`~safeopt.merge.filters.qp_solver`) statement for statement in float64: the same row pass in the
original variables, the same dual active-set steps in the Cholesky variables, the same candidate
tests and tolerances, the same certificate, in the same order of floating-point operations, so the two
paths give the same certificate bit for bit. ``math.hypot`` is CPython's (a correctly rounded
``vector_norm`` that differs from the C library's ``hypot`` in about 0.5% of the last bits), so it is
re-implemented here (:func:`py_hypot`) rather than taken from numba, which calls the C library.

:func:`farkas_kernel` is the Farkas search of ``qp_solver._infeasible_scalar`` (same formulas, same
order, same vector and relaxation) for the instances :func:`qp2_kernel` finds infeasible.

Input validation (shapes, dtypes, NaN/inf, W symmetric positive definite) stays in Python; the kernels
get finite a0 and W as floats and ``G`` (2 m,) and ``h`` (m,) as C-contiguous float64 arrays (one
specialisation each). The rare paths (NaN/inf data, non-converged iterations, an underflowing row norm,
a numerically singular W, no Farkas certificate) go back to the Python code through the returned code.
Importing this module imports numba but compiles nothing: ``@njit(cache=True)`` compiles (or loads from
numba's on-disk cache) on the first call. Bit-for-bit agreement is checked on CPython 3.11 (whose
``math.hypot`` :func:`py_hypot` reproduces); on other versions the two paths can differ in the last bit
of a row norm.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Codes returned by :func:`qp2_kernel` (the Python caller acts on them).
K_OPTIMAL = 0  # solved and certified (the tuple carries the answer)
K_FEASIBLE_A0 = 1  # a0 satisfies every row: a = a0, nothing active, zero certificate
K_INFEASIBLE = 2  # a <= 3-row sub-problem has no KKT point: the Python Farkas search decides
K_NONFINITE = 3  # a row pass was not finite (NaN/inf data, a violated zero row 0 <= h < 0, overflow)
K_BATCH = 4  # not converged / degenerate row: the vectorised code decides
K_SINGULAR_W = 5  # W numerically singular in its Cholesky factor: ModelError

_SEL_FEAS = 1e-13  # as qp_solver._SEL_FEAS, _SEL_DUAL, _DET_EPS (tests check they agree)
_SEL_DUAL = 1e-13
_DET_EPS = 1e-14


@njit(cache=True, inline="always")
def _dl_split(x):
    t = x * 134217729.0  # Veltkamp's constant 2^27 + 1
    hi = t - (t - x)
    return hi, x - hi


@njit(cache=True, inline="always")
def _dl_mul(x, y):
    """Dekker's exact product: hi + lo == x y."""
    xh, xl = _dl_split(x)
    yh, yl = _dl_split(y)
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


@njit(cache=True)
def _vector_norm2(x, y, mx):
    """CPython 3.11's ``vector_norm`` (Modules/mathmodule.c) for two finite non-negative numbers, max ``mx``."""
    if mx == 0.0:
        return mx
    _, max_e = math.frexp(mx)
    if max_e < -1023:  # ldexp(1.0, -max_e) would overflow: 3.11 divides by max, squares plainly
        csum, frac = 1.0, 0.0
        for v in (x, y):
            v /= mx
            v = v * v
            old = csum
            csum += v
            frac += (old - csum) + v
        return mx * math.sqrt(csum - 1.0 + frac)
    scale = math.ldexp(1.0, -max_e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (x, y):
        v *= scale  # lossless scaling
        phi, plo = _dl_mul(v, v)  # lossless squaring
        s = csum + phi  # lossless addition (dl_fast_sum)
        frac2 += (csum - s) + phi
        csum = s
        frac1 += plo
    hh = math.sqrt(csum - 1.0 + (frac1 + frac2))
    phi, plo = _dl_mul(-hh, hh)
    s = csum + phi
    frac2 += (csum - s) + phi
    csum = s
    frac1 += plo
    v = csum - 1.0 + (frac1 + frac2)
    hh += v / (2.0 * hh)  # differential correction
    return hh / scale


@njit(cache=True)
def py_hypot(x, y):
    """``math.hypot(x, y)`` as CPython computes it (inf beats NaN, then NaN, then the scaled norm)."""
    ax, ay = abs(x), abs(y)
    mx = 0.0
    if ax > mx:
        mx = ax
    if ay > mx:
        mx = ay
    if math.isinf(mx):
        return mx
    if math.isnan(x) or math.isnan(y):
        return math.nan
    return _vector_norm2(ax, ay, mx)


@njit(cache=True, inline="always")
def _vertex(ujx, ujy, bj, uix, uiy, bi, det_eps, sel_dual):
    """The intersection ``(px, py)`` of the unit rows j and i (z-space), its multipliers ``lj, li``, the
    size ``sa = |px| + |py|``, and whether the rows are not parallel and both multipliers are admissible."""
    det = ujx * uiy - ujy * uix
    if not (det > det_eps or det < -det_eps):
        return False, 0.0, 0.0, 0.0, 0.0, 0.0
    px = (bj * uiy - bi * ujy) / det
    py = (ujx * bi - uix * bj) / det
    lj = (-2.0 * px * uiy + 2.0 * py * uix) / det
    li = (-2.0 * py * ujx + 2.0 * px * ujy) / det
    sa = abs(px) + abs(py)
    dt = -sel_dual * (sa if sa > 1.0 else 1.0)
    return lj >= dt and li >= dt, px, py, lj, li, sa


@njit(cache=True, inline="always")
def _move(ax0, ay0, i11, t01, i22, bx, by, nx, ny, ne, m, R0):
    """The action of the step point ``(bx, by)`` (z-space), its most violated row ``j`` with violation
    ``mx`` (unit rows ``nx, ny, ne``) and the length scale ``R`` updated with ``|a|``."""
    ax = ax0 + i11 * bx + t01 * by
    ay = ay0 + i22 * by
    j = 0
    mx = -math.inf
    for i in range(m):
        vi = nx[i] * ax + ny[i] * ay - ne[i]
        if i == 0 or vi > mx:
            mx, j = vi, i
    R = R0
    if abs(ax) > R:
        R = abs(ax)
    if abs(ay) > R:
        R = abs(ay)
    return ax, ay, j, mx, R


@njit(cache=True)
def qp2_kernel(ax0, ay0, G, h, w11, w12, w21, w22, fast):
    """Solve and certify one instance as ``solve_qp2`` does (see the module docstring).

    ``ax0, ay0`` the unfiltered action (finite floats, ft/frame); ``G`` (2 m,) the rows flattened
    (``G[2 i], G[2 i + 1]`` = row i); ``h`` (m,), m >= 1; ``w11, w12, w21, w22`` a finite SPD weight;
    ``fast``: the "a0 already feasible" early return. Returns the tuple ``(code, ax, ay, i1, lam1, i2,
    lam2, max_violation, stationarity, complementarity, objective)``: ``code`` one of the ``K_*``
    constants, the rest meaningful for :data:`K_OPTIMAL` only (``i1, i2`` the active rows, -1 none,
    ``lam1, lam2`` their multipliers in the original variables).
    """
    m = h.shape[0]
    inf = math.inf
    # unit rows (n_x, n_y, e) in the original variables; a zero row 0 <= h is (0, 0, 0) when 0 <= h < inf,
    # else (0, 0, -inf) (a violated zero row: the row pass is not finite)
    nx = np.empty(m)
    ny = np.empty(m)
    ne = np.empty(m)
    v = np.empty(m)
    s = 0.0
    for i in range(m):
        gx, gy, hi = G[i + i], G[i + i + 1], h[i]
        g = py_hypot(gx, gy)
        if g != 0.0:  # (NaN counts as non-zero, as in Python's truth test)
            x, y, e = gx / g, gy / g, hi / g
        else:
            x, y, e = 0.0, 0.0, (0.0 if 0.0 <= hi < inf else -inf)
        nx[i], ny[i], ne[i] = x, y, e
        vi = x * ax0 + y * ay0 - e
        v[i] = vi
        s += vi
    if not math.isfinite(s):
        return K_NONFINITE, ax0, ay0, -1, 0.0, -1, 0.0, 0.0, 0.0, 0.0, 0.0
    j = 0
    mx = v[0]
    for i in range(1, m):
        if v[i] > mx:
            mx, j = v[i], i
    if mx <= 0.0 and fast:
        return K_FEASIBLE_A0, ax0, ay0, -1, 0.0, -1, 0.0, 0.0, 0.0, 0.0, 0.0
    R0 = 1.0
    if abs(ax0) > R0:
        R0 = abs(ax0)
    if abs(ay0) > R0:
        R0 = abs(ay0)
    for i in range(m):
        if abs(ne[i]) > R0:
            R0 = abs(ne[i])
    R = R0
    # W = L L^T in closed form; T = L^{-T} = [[i11, t01], [0, i22]]
    l11 = math.sqrt(w11)
    l21 = w21 / l11
    l22 = w22 - l21 * l21
    if not l22 > 0.0:
        return K_SINGULAR_W, ax0, ay0, -1, 0.0, -1, 0.0, 0.0, 0.0, 0.0, 0.0
    l22 = math.sqrt(l22)
    i11, t01, i22 = 1.0 / l11, -l21 / (l11 * l22), 1.0 / l22
    sel_feas, sel_dual, det_eps = _SEL_FEAS, _SEL_DUAL, _DET_EPS
    ax, ay = ax0, ay0
    i1 = i2 = -1
    l1 = l2 = 0.0
    u1x = u1y = b1 = c1 = u2x = u2y = b2 = c2 = 0.0
    left = 4 * m + 4
    if mx > sel_feas * R:  # the first step: the projection onto the most violated row j
        gx, gy = G[j + j], G[j + j + 1]
        cx = gx * i11
        cy = gx * t01 + gy * i22
        c1 = math.sqrt(cx * cx + cy * cy)
        if c1 == 0.0:
            return K_BATCH, ax0, ay0, -1, 0.0, -1, 0.0, 0.0, 0.0, 0.0, 0.0
        u1x, u1y, b1 = cx / c1, cy / c1, (h[j] - gx * ax0 - gy * ay0) / c1
        bx, by, l1, i1 = b1 * u1x, b1 * u1y, -2.0 * b1, j
        if l1 < 0.0:
            return K_BATCH, ax0, ay0, -1, 0.0, -1, 0.0, 0.0, 0.0, 0.0, 0.0
        ax, ay, j, mx, R = _move(ax0, ay0, i11, t01, i22, bx, by, nx, ny, ne, m, R0)
    while mx > 0.0 and mx > sel_feas * R:
        left -= 1
        if left < 0:
            return K_BATCH, ax0, ay0, -1, 0.0, -1, 0.0, 0.0, 0.0, 0.0, 0.0
        gx, gy = G[j + j], G[j + j + 1]
        cx = gx * i11
        cy = gx * t01 + gy * i22
        cj = math.sqrt(cx * cx + cy * cy)
        if cj == 0.0:
            return K_BATCH, ax0, ay0, -1, 0.0, -1, 0.0, 0.0, 0.0, 0.0, 0.0
        ujx, ujy, bj = cx / cj, cy / cj, (h[j] - gx * ax0 - gy * ay0) / cj
        best = 0
        bo = bx = by = blj = bli = 0.0
        # candidate {j} (drops i1 and i2)
        if bj <= 0.0 or 2.0 * bj <= sel_dual * max(1.0, bj):
            px, py = bj * ujx, bj * ujy
            r1 = u1x * px + u1y * py - b1
            r2 = u2x * px + u2y * py - b2 if i2 >= 0 else 0.0
            if (r1 <= 0.0 and r2 <= 0.0) or max(r1, r2) <= sel_feas * max(max(1.0, abs(bj)), max(abs(b1), abs(b2))):
                best = 1
                bo, bx, by, blj, bli = px * px + py * py, px, py, -2.0 * bj, 0.0
        if best == 0:
            # candidate {j, i1} (drops i2)
            adm, px, py, lj, li, sa = _vertex(ujx, ujy, bj, u1x, u1y, b1, det_eps, sel_dual)
            if adm:
                ok = i2 < 0
                if not ok:
                    r = u2x * px + u2y * py - b2
                    ok = r <= 0.0 or r <= sel_feas * max(max(1.0, sa), abs(b2))
                if ok:
                    o = px * px + py * py
                    if best == 0 or o < bo:
                        best = 2
                        bo, bx, by, blj, bli = o, px, py, lj, li
            # candidate {j, i2} (drops i1)
            if i2 >= 0:
                adm, px, py, lj, li, sa = _vertex(ujx, ujy, bj, u2x, u2y, b2, det_eps, sel_dual)
                if adm:
                    r = u1x * px + u1y * py - b1
                    if r <= 0.0 or r <= sel_feas * max(max(1.0, sa), abs(b1)):
                        o = px * px + py * py
                        if best == 0 or o < bo:
                            best = 3
                            bo, bx, by, blj, bli = o, px, py, lj, li
        if best == 0:  # the <= 3-row sub-problem is infeasible: so is the whole
            return K_INFEASIBLE, ax0, ay0, -1, 0.0, -1, 0.0, 0.0, 0.0, 0.0, 0.0
        if best == 1:
            i2, l2 = -1, 0.0
            u2x = u2y = b2 = c2 = 0.0
        elif best == 2:
            i2, l2, u2x, u2y, b2, c2 = i1, (bli if bli > 0.0 else 0.0), u1x, u1y, b1, c1
        else:
            l2 = bli if bli > 0.0 else 0.0
        i1, l1, u1x, u1y, b1, c1 = j, (blj if blj > 0.0 else 0.0), ujx, ujy, bj, cj
        ax, ay, j, mx, R = _move(ax0, ay0, i11, t01, i22, bx, by, nx, ny, ne, m, R0)
    # the certificate in the original variables (qp2_residuals, in floats)
    dx, dy = ax - ax0, ay - ay0
    grx = 2.0 * (w11 * dx + w12 * dy)
    gry = 2.0 * (w21 * dx + w22 * dy)
    lo1 = lo2 = 0.0
    if i1 >= 0:
        lo1 = l1 / c1
        gx, gy = G[i1 + i1], G[i1 + i1 + 1]
        rx, ry = grx + gx * lo1, gry + gy * lo1
        lam_g = lo1 * py_hypot(gx, gy)
        comp = lo1 * abs(h[i1] - gx * ax - gy * ay)
        if i2 >= 0:
            lo2 = l2 / c2
            gx, gy = G[i2 + i2], G[i2 + i2 + 1]
            rx += gx * lo2
            ry += gy * lo2
            lam_g += lo2 * py_hypot(gx, gy)
            c = lo2 * abs(h[i2] - gx * ax - gy * ay)
            if c > comp:
                comp = c
    else:
        rx, ry, lam_g, comp = grx, gry, 0.0, 0.0
    D = 1.0
    if abs(grx) > D:
        D = abs(grx)
    if abs(gry) > D:
        D = abs(gry)
    if lam_g > D:
        D = lam_g
    return (K_OPTIMAL, ax, ay, i1, lo1, i2, lo2, (mx if mx > 0.0 else 0.0) / R, max(abs(rx), abs(ry)) / D,
            comp / (D * R), 0.5 * (dx * grx + dy * gry))


@njit(cache=True)
def farkas_kernel(ax0, ay0, G, h, w11, w21, w22, y):
    """The Farkas search of ``qp_solver._infeasible_scalar`` (the same formulas, in the same order).

    Arguments as :func:`qp2_kernel`; ``y`` (m,) zeros, filled with the Farkas vector. Returns
    ``(found, infeasibility, max_violation)``; ``found`` False (a W numerically singular, or no certificate)
    leaves the instance to the Python code, which decides it as it always did.
    """
    m = h.shape[0]
    l11 = math.sqrt(w11)
    l21 = w21 / l11
    d22 = w22 - l21 * l21
    if not d22 > 0.0:
        return False, 0.0, 0.0
    l22 = math.sqrt(d22)
    t00, t01, t11 = 1.0 / l11, -l21 / (l11 * l22), 1.0 / l22
    UX = np.empty(m)
    UY = np.empty(m)
    B = np.empty(m)
    S = np.empty(m)
    for k in range(m):
        gx, gy = G[k + k], G[k + k + 1]
        cx = gx * t00
        cy = gx * t01 + gy * t11
        b = h[k] - gx * ax0 - gy * ay0
        c = math.sqrt(cx * cx + cy * cy)
        if c == 0.0:
            UX[k], UY[k], B[k], S[k] = cx, cy, b, 0.0
        else:
            UX[k], UY[k], B[k], S[k] = cx / c, cy / c, b / c, c
    # the best vector so far: kind 0 none, 1 a zero row (kz), 2 a triple (q0, q1, q2 with weights y0..y2),
    # 3 an antiparallel pair (q0, q1 with 1/2 each)
    t_best, kind, q0, q1, q2, v0, v1, v2 = 0.0, 0, -1, -1, -1, 0.0, 0.0, 0.0
    kz = -1
    for k in range(m):  # a zero row 0 <= b < 0 (the most negative)
        if S[k] == 0.0 and B[k] < 0.0 and (kz < 0 or B[k] < B[kz]):
            kz = k
    if kz >= 0:
        t_best, kind, q0 = -B[kz], 1, kz
    tb, ti, tj, tk, tv0, tv1, tv2 = -math.inf, -1, -1, -1, 0.0, 0.0, 0.0
    for i in range(m):
        for j in range(i + 1, m):
            for k in range(j + 1, m):
                y0 = UX[j] * UY[k] - UX[k] * UY[j]
                y1 = -(UX[i] * UY[k] - UX[k] * UY[i])
                y2 = UX[i] * UY[j] - UX[j] * UY[i]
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
                        tb, ti, tj, tk, tv0, tv1, tv2 = t, i, j, k, y0, y1, y2
    if tb > t_best:
        t_best, kind, q0, q1, q2, v0, v1, v2 = tb, 2, ti, tj, tk, tv0, tv1, tv2
    tb, ti, tj = -math.inf, -1, -1
    for i in range(m):
        for j in range(i + 1, m):
            if S[i] != 0.0 and S[j] != 0.0 and abs(UX[i] + UX[j]) <= 1e-14 and abs(UY[i] + UY[j]) <= 1e-14:
                t = -0.5 * (B[i] + B[j])
                if t > tb:
                    tb, ti, tj = t, i, j
    if tb > t_best:
        t_best, kind, q0, q1 = tb, 3, ti, tj
    if not t_best > 0.0:
        return False, 0.0, 0.0
    if kind == 1:
        y[q0] = 1.0
    elif kind == 2:
        y[q0] = v0 / S[q0] if S[q0] != 0.0 else v0
        y[q1] = v1 / S[q1] if S[q1] != 0.0 else v1
        y[q2] = v2 / S[q2] if S[q2] != 0.0 else v2
    else:
        y[q0] = 0.5 / S[q0]
        y[q1] = 0.5 / S[q1]
    # the residuals of a = a0, lambda = 0 (qp2_residuals): only the primal violation can be non-zero
    R, viol = 1.0, 0.0
    if abs(ax0) > R:
        R = abs(ax0)
    if abs(ay0) > R:
        R = abs(ay0)
    for k in range(m):
        gx, gy = G[k + k], G[k + k + 1]
        g = math.sqrt(gx * gx + gy * gy)
        if g > 0.0:
            r = abs(h[k]) / g
            if r > R:
                R = r
            r = -(h[k] - gx * ax0 - gy * ay0) / g
            if r > viol:
                viol = r
        elif -h[k] > viol:
            viol = -h[k]
    return True, t_best, viol / R
