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


def _pattern_optima(a_bc, G, h, W, rho, q):
    """For each of the 2^q patterns S of violated distance rows, the optimum of the quadratic
    ``(a - c_S)^T W_S (a - c_S)`` over its region (rows in S reversed). Returns ``a (k, P, 2)``,
    multipliers ``(k, P, m)``, ``optimal (k, P)`` and the pattern rows ``Gp (k, P, m, 2)``."""
    k, m = h.shape
    pats = _patterns(q)
    P = pats.shape[0]
    gs, hs = G[:, :q], h[:, :q]
    S = np.broadcast_to(pats, (k, P, q))
    WS = W[None, None] + rho * np.einsum("kps,ksi,ksj->kpij", S.astype(float), gs, gs)
    rhs = (W @ a_bc.T).T[:, None, :] + rho * np.einsum("kps,ksi,ks->kpi", S.astype(float), gs, hs)
    c = np.linalg.solve(WS, rhs[..., None])[..., 0]
    sign = np.where(S, -1.0, 1.0)
    Gp = np.concatenate([gs[:, None] * sign[..., None], np.broadcast_to(G[:, None, q:], (k, P, m - q, 2))], axis=2)
    hp = np.concatenate([hs[:, None] * sign, np.broadcast_to(h[:, None, q:], (k, P, m - q))], axis=2)
    # a pattern that puts a slack on an absent vehicle's zero row is void (its region is empty)
    void = np.any(S & (np.abs(gs).sum(axis=2) == 0.0)[:, None, :], axis=2)
    live = np.flatnonzero(~void.ravel())
    part = solve_qp2_batch(c.reshape(-1, 2)[live], Gp.reshape(-1, m, 2)[live], hp.reshape(-1, m)[live],
                           W=WS.reshape(-1, 2, 2)[live], farkas=False)
    a_flat = np.zeros((k * P, 2))
    a_flat[live] = part.a
    lam_flat = np.zeros((k * P, m))
    lam_flat[live] = part.multipliers
    status_flat = np.full(k * P, Status.NUMERICAL.code, np.int8)
    status_flat[live] = part.status
    return a_flat.reshape(k, P, 2), lam_flat.reshape(k, P, m), (status_flat == Status.OPTIMAL.code).reshape(k, P), Gp


def soft_qp(a_bc: np.ndarray, G: np.ndarray, h: np.ndarray, W: np.ndarray, rho: float, *,
            n_soft: int | None = None) -> SoftQPResult:
    """Exact soft QP: ``min (a - a_bc)^T W (a - a_bc) + rho |s|^2`` s.t. ``G_i a <= h_i + s_i``, s >= 0
    on the first q = ``n_soft`` rows (the distance rows; default m - 5) and ``G_j a <= h_j`` on the later,
    hard rows (gap rule, bounds, and any rows appended after them).

    Eliminating s (s_i = max(0, G_i a - h_i)) leaves a convex piecewise quadratic in a. On the region
    where a pattern S of rows is violated it is the quadratic ``(a - c_S)^T W_S (a - c_S) + const``,
    ``W_S = W + rho sum_S g_i g_i^T``: for each of the 2^q patterns the exact solver minimises it over
    that region (rows in S reversed, rows outside S and the hard rows kept), and the best pattern is
    the global optimum: the one whose optimum carries no multiplier on a distance row (a KKT point of
    the soft QP). Its KKT conditions in (a, s) are then checked from scratch by the solver's residual
    function. ``a_bc`` (k, 2), ``G`` (k, m, 2), ``h`` (k, m), ``W`` (2, 2), ``rho`` > 0. Raises
    :class:`~safeopt.errors.ModelError` on misshapen or non-finite data, a W that is not SPD, a rho that
    is not a positive finite number or an n_soft outside [0, m].
    """
    a_bc, G, h, W, q = _checked(a_bc, G, h, W, rho, n_soft)
    k, m = h.shape
    a_all, lam_p, optimal, Gp = _pattern_optima(a_bc, G, h, W, rho, q)
    gs, hs = G[:, :q], h[:, :q]
    s_all = np.maximum(0.0, np.einsum("kpsd,kpd->kps", np.broadcast_to(gs[:, None], (k, a_all.shape[1], q, 2)),
                                      a_all) - hs[:, None])
    d = a_all - a_bc[:, None]
    obj = np.einsum("kpi,ij,kpj->kp", d, W, d) + rho * (s_all**2).sum(axis=2)
    # the right pattern is the one whose optimum is a KKT point of the soft QP: no distance row may
    # carry a multiplier in the pattern QP (a row outside S that binds means its slack should be > 0;
    # a reversed row in S that binds means its slack should be 0); rounding alone cannot tell patterns
    # apart by objective when a slack is ~1e-9
    gn_p = np.linalg.norm(Gp, axis=3)
    scale_p = np.maximum(1.0, (lam_p * gn_p).sum(axis=2))
    kkt_p = (lam_p[..., :q] * gn_p[..., :q]).max(axis=2, initial=0.0) <= 1e-10 * scale_p
    obj = np.where(optimal, obj, np.inf)
    best = np.argmin(np.where(kkt_p, obj, np.inf), axis=1)
    none_kkt = ~np.any(kkt_p & optimal, axis=1)
    best = np.where(none_kkt, np.argmin(obj, axis=1), best)  # then the certificate below says so
    rows = np.arange(k)
    a, s = a_all[rows, best], s_all[rows, best]
    lam = np.concatenate([2.0 * rho * s, lam_p[rows, best, q:]], axis=1)
    found = np.isfinite(obj[rows, best])
    # KKT of the soft QP in (a, s): the certificate's one residual function, with the slacks of the soft rows
    viol, stat, comp = kkt_residuals(a_bc, G, h, W, a, lam, slack=s, rho=rho)
    accepted = found & (viol <= ACCEPT_TOL) & (stat <= ACCEPT_TOL) & (comp <= ACCEPT_TOL)
    return SoftQPResult(a, s, lam, viol, stat, comp, accepted)
