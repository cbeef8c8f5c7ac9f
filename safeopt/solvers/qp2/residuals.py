"""The certificate of the two-variable QP: the scaled KKT residuals of (a, lambda), in the original variables.

One function computes them for every path (the vectorised solver, the scalar solver, the filter's
soft QP): :func:`instance_residuals`, plain Python that numba compiles (``compiled=True``, the
default: compiled on the first call or loaded from numba's on-disk cache, :mod:`~safeopt.solvers.qp2.jit`;
``import safeopt`` imports no numba) and that runs as it is with ``compiled=False`` (the same source,
no JIT). :func:`qp2_residuals` is the checked public entry; :func:`kkt_residuals` the unchecked one
that the solvers call on data they have validated.
"""

from __future__ import annotations

import math

import numpy as np

from safeopt.errors import ModelError
from safeopt.solvers.qp2 import jit

__all__ = ["qp2_residuals", "kkt_residuals"]


def instance_residuals(ax0, ay0, G, h, W, ax, ay, lam, slack, rho):
    """``(primal_residual, dual_residual, gap)`` of one instance (see :func:`qp2_residuals`):
    ``G`` (m, 2), ``h`` (m,), ``W`` (2, 2), ``lam`` (m,), ``slack`` (q,) the slacks of the first q rows."""
    m = h.shape[0]
    q = slack.shape[0]
    R = max(1.0, abs(ax0), abs(ay0), abs(ax), abs(ay))
    dx, dy = ax - ax0, ay - ay0
    grx = 2.0 * (W[0, 0] * dx + W[0, 1] * dy)
    gry = 2.0 * (W[1, 0] * dx + W[1, 1] * dy)
    rx, ry = grx, gry
    viol = lam_g = neg = comp = r_s = 0.0
    for i in range(m):
        gx, gy, hi, li = G[i, 0], G[i, 1], h[i], lam[i]
        # |g_i| without overflow or underflow, from basic operations only, so that the compiled and the
        # plain function agree bit for bit (the C library's hypot and CPython's differ in the last bit)
        g = max(abs(gx), abs(gy))
        if 0.0 < g < math.inf:
            g *= math.sqrt((gx / g) * (gx / g) + (gy / g) * (gy / g))
        s = hi - (gx * ax + gy * ay)
        if i < q:  # a soft row: g_i a <= h_i + s_i, its slack's stationarity 2 rho s_i - lambda_i
            s += slack[i]
            r_s = max(r_s, abs(2.0 * rho * slack[i] - li))
        if g > 0.0:
            R = max(R, abs(hi) / g)
            viol = max(viol, -s / g)
        else:
            viol = max(viol, -hi)
        rx += gx * li
        ry += gy * li
        lam_g += li * g
        neg = max(neg, -li)
        comp = max(comp, abs(li) * abs(s))
    D = max(1.0, abs(grx), abs(gry), lam_g)
    return viol / R, (max(abs(rx), abs(ry), r_s) + neg) / D, comp / (D * R)


def residual_loop(a0, G, h, W, a, lam, slack, rho, out):
    """Fill ``out`` (3, n) with the residuals of n instances (:func:`instance_residuals` of each)."""
    for k in range(h.shape[0]):
        out[0, k], out[1, k], out[2, k] = instance_residuals(a0[k, 0], a0[k, 1], G[k], h[k], W[k], a[k, 0], a[k, 1],
                                                             lam[k], slack[k], rho)


_KERNELS = ("instance_residuals", "residual_loop")


def kernels(compiled: bool):
    """``{name: function}`` of this module's kernels: compiled by numba, or the plain functions."""
    fns = jit.compiled(__name__, _KERNELS) if compiled else None
    return fns if fns is not None else {name: globals()[name] for name in _KERNELS}


def kkt_residuals(a0, G, h, W, a, lam, *, slack=None, rho: float = 0.0, compiled: bool = True):
    """:func:`qp2_residuals` without its input checks (float64 arrays of the stated shapes)."""
    n, m = h.shape
    slack = np.zeros((n, 0)) if slack is None else slack
    out = np.empty((3, n))
    if W.shape != (n, 2, 2) or not W.flags.c_contiguous:
        W = np.ascontiguousarray(np.broadcast_to(W, (n, 2, 2)))
    kernels(compiled)["residual_loop"](a0, G, h, W, a, lam, slack, float(rho), out)
    return out[0], out[1], out[2]


def _real(name: str, x, shape) -> np.ndarray:
    try:
        if np.iscomplexobj(x):
            raise ModelError(f"{name} must be real, got complex values; pass the real part if that is what you mean")
        arr = np.asarray(x, dtype=float)
    except ModelError:
        raise
    except (TypeError, ValueError):
        raise ModelError(f"{name} must be an array of real numbers of shape {shape}") from None
    if arr.shape != shape:
        raise ModelError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{name} contains NaN or inf; every datum of the certificate must be finite")
    return np.ascontiguousarray(arr)


def qp2_residuals(a0, G, h, W, a, lam, *, slack=None, rho: float = 0.0, compiled: bool = True):
    """Scaled KKT residuals of (a, lambda) for n instances, computed in the original variables.

    Parameters: ``a0`` (n, 2), ``G`` (n, m, 2), ``h`` (n, m), ``W`` (n, 2, 2), ``a`` (n, 2),
    ``lam`` (n, m); for a soft QP ``slack`` (n, q): the slacks s >= 0 of its first q rows
    (``g_i a <= h_i + s_i``) and ``rho`` >= 0 their penalty ``rho |s|^2``. ``compiled``: numba (default)
    or the same loop in plain Python. Returns three (n,) arrays, named as every safeopt certificate
    (:class:`~safeopt.solvers.certification.Certificate`):

    - ``primal_residual`` (the row violation) ``= max(0, max_i (g_i a - h_i - s_i) / |g_i|) / R``: the
      largest violation as a distance in ft/frame, over the length scale
      ``R = max(1, |a0|_inf, |a|_inf, max_i |h_i| / |g_i|)`` (a zero row reads ``0 <= h_i`` and counts
      ``max(0, -h_i) / R``);
    - ``dual_residual`` (stationarity)
      ``= max(|2 W (a - a0) + G^T lambda|_inf, max_i |2 rho s_i - lambda_i|) / D`` with
      ``D = max(1, |2 W (a - a0)|_inf, sum_i lambda_i |g_i|)``, plus ``max(0, -min lambda) / D`` so
      that a negative multiplier can never pass;
    - ``gap`` (complementarity) ``= max_i |lambda_i| |h_i + s_i - g_i a| / (D R)``.

    Raises :class:`~safeopt.errors.ModelError` on complex, NaN/inf or misshapen data and on a
    negative or non-finite ``rho``.
    """
    a0 = np.asarray(a0) if np.iscomplexobj(a0) else np.asarray(a0, dtype=float)
    if a0.ndim != 2:
        raise ModelError(f"a0 must have shape (n, 2), got {a0.shape}")
    n = a0.shape[0]
    G_arr = np.asarray(G)
    m = G_arr.shape[1] if G_arr.ndim == 3 else -1
    if m < 0:
        raise ModelError(f"G must have shape (n, m, 2) = ({n}, m, 2), got {G_arr.shape}")
    a0 = _real("a0", a0, (n, 2))
    G = _real("G", G, (n, m, 2))
    h = _real("h", h, (n, m))
    W = _real("W", np.broadcast_to(W, (n, 2, 2)) if np.shape(W) == (2, 2) else W, (n, 2, 2))
    a = _real("a", a, (n, 2))
    lam = _real("lam", lam, (n, m))
    if slack is not None:
        q = np.shape(slack)[1] if np.ndim(slack) == 2 else -1
        if not 0 <= q <= m:
            raise ModelError(f"slack must have shape (n, q) = ({n}, q) with q <= m = {m}, got {np.shape(slack)}")
        slack = _real("slack", slack, (n, q))
    if isinstance(rho, bool) or not (isinstance(rho, (int, float, np.integer, np.floating)) and math.isfinite(rho)
                                      and rho >= 0.0):
        raise ModelError(f"rho must be a finite number >= 0 (the slack penalty), got {rho!r}")
    return kkt_residuals(a0, G, h, W, a, lam, slack=slack, rho=rho, compiled=compiled)
