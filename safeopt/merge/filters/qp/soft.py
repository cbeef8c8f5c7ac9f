"""The soft QP of the filter's first fallback, solved exactly and certified (docs/qp_filter.md, section 8).

``min (a - a_bc)^T W (a - a_bc) + rho |s|^2`` s.t. ``g_i a <= h_i + s_i``, ``s >= 0`` on the q distance
rows and ``g_j a <= h_j`` on every later (hard) row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from safeopt.errors import ModelError
from safeopt.solvers.qp2 import ACCEPT_TOL, solve_qp2_batch
from safeopt.solvers.qp2.residuals import kkt_residuals
from safeopt.solvers.qp2.validation import check_weight
from safeopt.solvers.status import Status

__all__ = ["SoftQPResult", "soft_qp", "N_HARD"]

#: Hard rows of the filter's QP: the gap row and the four bounds (the rows after the distance rows).
N_HARD = 5
#: A distance row that the whole box of the bounds satisfies by more than this (relative) is never violated.
_BOX_MARGIN = 1e-9


@lru_cache(maxsize=16)
def _patterns(m: int) -> np.ndarray:
    """(2^m, m) bool: every pattern of violated distance rows, fewest first (built once per m; read-only)."""
    pat = np.array([[(k >> i) & 1 for i in range(m)] for k in range(2**m)], bool)
    pat = pat[np.argsort(pat.sum(axis=1), kind="stable")]
    pat.flags.writeable = False
    return pat


@dataclass(frozen=True)
class SoftQPResult:
    """The soft QP of k merges: ``a`` (k, 2), ``slack`` (k, q) of the q distance rows, ft/frame;
    ``multipliers`` (k, m) (distance rows: ``2 rho s``; then the hard rows'); the scaled residuals
    ``max_violation``, ``stationarity``, ``complementarity`` (k,) of its KKT conditions in (a, s);
    ``accepted`` (k,) bool (all at most :data:`ACCEPT_TOL`)."""

    a: np.ndarray
    slack: np.ndarray
    multipliers: np.ndarray
    max_violation: np.ndarray
    stationarity: np.ndarray
    complementarity: np.ndarray
    accepted: np.ndarray


def _checked(a_bc, G, h, W, rho, n_soft):
    """Validated float arrays ``a_bc (k, 2), G (k, m, 2), h (k, m), W (2, 2)`` and ``q``."""
    a_bc, G, h, W = (np.asarray(x, dtype=float) for x in (a_bc, G, h, W))
    k = a_bc.shape[0] if a_bc.ndim == 2 else -1
    if a_bc.shape != (k, 2) or G.ndim != 3 or G.shape[0] != k or G.shape[2] != 2 or h.shape != G.shape[:2]:
        raise ModelError(f"soft_qp expects a_bc (k, 2), G (k, m, 2), h (k, m); got {a_bc.shape}, {G.shape}, {h.shape}")
    for name, x in (("a_bc", a_bc), ("G", G), ("h", h)):
        if not np.all(np.isfinite(x)):
            raise ModelError(f"soft_qp: {name} contains NaN or inf; every datum of the soft QP must be finite")
    if W.shape != (2, 2):
        raise ModelError(f"soft_qp: W must have shape (2, 2), got {W.shape}")
    check_weight(W[None])
    if isinstance(rho, bool) or not (isinstance(rho, (int, float, np.integer, np.floating)) and math.isfinite(rho)
                                     and rho > 0.0):
        raise ModelError(f"soft_qp: rho must be a positive finite number (the slack penalty), got {rho!r}")
    m = G.shape[1]
    q = m - N_HARD if n_soft is None else n_soft
    if isinstance(q, bool) or not isinstance(q, (int, np.integer)) or not 0 <= q <= m:
        raise ModelError(f"soft_qp: n_soft must be an integer in [0, m] = [0, {m}] (the distance rows), got {q!r}")
    return a_bc, G, h, W, int(q)


def _violable(G, h, q):
    """(k, q) bool: the distance rows that some point of the box of the axis-aligned hard rows (the
    bounds) can violate; a pattern that reverses any other row has an empty region (its QP is
    infeasible), and so has one that reverses an absent vehicle's zero row. A row is kept unless the
    whole box satisfies it by more than rounding (``_BOX_MARGIN``, relative), so no region with a
    point is ever dropped."""
    gs, hs, hard, hh = G[:, :q], h[:, :q], G[:, q:], h[:, q:]
    lo, hi = np.full((G.shape[0], 2), -np.inf), np.full((G.shape[0], 2), np.inf)
    for c in range(2):
        on_axis = hard[..., 1 - c] == 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = hh / hard[..., c]
        hi[:, c] = np.where(on_axis & (hard[..., c] > 0.0), bound, np.inf).min(axis=1, initial=np.inf)
        lo[:, c] = np.where(on_axis & (hard[..., c] < 0.0), bound, -np.inf).max(axis=1, initial=-np.inf)
    with np.errstate(invalid="ignore"):
        corner = np.where(gs == 0.0, 0.0, np.maximum(gs * hi[:, None], gs * lo[:, None]))
    most = corner.sum(axis=2)  # max of g_i a over the box (inf where unbounded)
    scale = 1.0 + np.abs(hs) + np.abs(corner).sum(axis=2)
    absent = np.abs(gs).sum(axis=2) == 0.0
    return ~absent & ~(most - hs < -_BOX_MARGIN * scale)


def _pattern_optima(a_bc, G, h, W, rho, q):
    """For each pattern S of violated distance rows whose region can hold a point (:func:`_violable`),
    the optimum of the quadratic ``(a - c_S)^T W_S (a - c_S)`` over its region (rows in S reversed).
    Returns, over the L such (merge, pattern) pairs in merge then pattern order: the merge ``kk (L,)``,
    the pattern ``S (L, q)``, ``a (L, 2)``, multipliers ``(L, m)``, ``optimal (L,)`` and the pattern rows
    ``Gp (L, m, 2)``. Every merge has the empty pattern (pattern 0)."""
    k, m = h.shape
    pats = _patterns(q)
    live = ~np.any(pats[None] & ~_violable(G, h, q)[:, None, :], axis=2)  # (k, P)
    kk, pp = np.nonzero(live)
    S = pats[pp]
    Sf = S.astype(float)
    gs, hs = G[kk, :q], h[kk, :q]
    WS = W[None] + rho * np.einsum("ls,lsi,lsj->lij", Sf, gs, gs)
    rhs = (W @ a_bc[kk].T).T + rho * np.einsum("ls,lsi,ls->li", Sf, gs, hs)
    c = np.linalg.solve(WS, rhs[..., None])[..., 0]
    sign = np.where(S, -1.0, 1.0)
    Gp = np.concatenate([gs * sign[..., None], G[kk, q:]], axis=1)
    hp = np.concatenate([hs * sign, h[kk, q:]], axis=1)
    part = solve_qp2_batch(c, Gp, hp, W=WS, farkas=False)
    return kk, S, part.a, part.multipliers, part.status == Status.OPTIMAL.code, Gp


def soft_qp(a_bc: np.ndarray, G: np.ndarray, h: np.ndarray, W: np.ndarray, rho: float, *,
            n_soft: int | None = None) -> SoftQPResult:
    """Exact soft QP: ``min (a - a_bc)^T W (a - a_bc) + rho |s|^2`` s.t. ``G_i a <= h_i + s_i``, s >= 0
    on the first q = ``n_soft`` rows (the distance rows; default m - 5) and ``G_j a <= h_j`` on the later,
    hard rows (gap rule, bounds, and any rows appended after them).

    Eliminating s (s_i = max(0, G_i a - h_i)) leaves a convex piecewise quadratic in a. On the region
    where a pattern S of rows is violated it is the quadratic ``(a - c_S)^T W_S (a - c_S) + const``,
    ``W_S = W + rho sum_S g_i g_i^T``: for each of the 2^q patterns the exact solver minimises it over
    that region (rows in S reversed, rows outside S and the hard rows kept; a pattern whose region is
    empty by :func:`_violable` is skipped, as it can hold no optimum), and the best pattern is
    the global optimum: the one whose optimum carries no multiplier on a distance row (a KKT point of
    the soft QP). Its KKT conditions in (a, s) are then checked from scratch by the solver's residual
    function. ``a_bc`` (k, 2), ``G`` (k, m, 2), ``h`` (k, m), ``W`` (2, 2), ``rho`` > 0. Raises
    :class:`~safeopt.errors.ModelError` on misshapen or non-finite data, a W that is not SPD, a rho that
    is not a positive finite number or an n_soft outside [0, m].
    """
    a_bc, G, h, W, q = _checked(a_bc, G, h, W, rho, n_soft)
    k, m = h.shape
    kk, S, a_all, lam_p, optimal, Gp = _pattern_optima(a_bc, G, h, W, rho, q)
    gs, hs = G[kk, :q], h[kk, :q]
    s_all = np.maximum(0.0, np.einsum("lsd,ld->ls", gs, a_all) - hs)
    d = a_all - a_bc[kk]
    obj = np.einsum("li,ij,lj->l", d, W, d) + rho * (s_all**2).sum(axis=1)
    # the right pattern is the one whose optimum is a KKT point of the soft QP: no distance row may
    # carry a multiplier in the pattern QP (a row outside S that binds means its slack should be > 0;
    # a reversed row in S that binds means its slack should be 0); rounding alone cannot tell patterns
    # apart by objective when a slack is ~1e-9
    gn_p = np.linalg.norm(Gp, axis=2)
    scale_p = np.maximum(1.0, (lam_p * gn_p).sum(axis=1))
    kkt_p = (lam_p[:, :q] * gn_p[:, :q]).max(axis=1, initial=0.0) <= 1e-10 * scale_p
    obj = np.where(optimal, obj, np.inf)
    # per merge, the cheapest KKT pattern (the first in pattern order among equals); where none is a
    # KKT point, the cheapest optimum (then the certificate below says so); where none is optimal,
    # the empty pattern
    none_kkt = ~np.bincount(kk, weights=kkt_p & optimal, minlength=k).astype(bool)
    key = np.where(kkt_p | none_kkt[kk], obj, np.inf)
    order = np.lexsort((np.arange(kk.size), key, kk))
    best = order[np.searchsorted(kk[order], np.arange(k))]
    a, s = a_all[best], s_all[best]
    lam = np.concatenate([2.0 * rho * s, lam_p[best, q:]], axis=1)
    found = np.isfinite(obj[best])
    # KKT of the soft QP in (a, s): the certificate's one residual function, with the slacks of the soft rows
    viol, stat, comp = kkt_residuals(a_bc, G, h, W, a, lam, slack=s, rho=rho)
    accepted = found & (viol <= ACCEPT_TOL) & (stat <= ACCEPT_TOL) & (comp <= ACCEPT_TOL)
    return SoftQPResult(a, s, lam, viol, stat, comp, accepted)
