"""Where the interior-point method of :mod:`safeopt.solvers.ipm_backend` starts, and how its last point is
polished: Mehrotra's starting point, a warm start from a guess, and a primal projection after an early stop.

All three work on the method's standard form ``A x = b, 0 <= x <= u`` (rows permuted, lower bounds shifted to
0; :func:`safeopt.solvers.ipm_backend._standard_form`) through its
:class:`~safeopt.solvers.normal_equations.NormalEquations` ``normal``; ``U`` is the mask of finite upper
bounds and ``uU`` the bounds (0 where infinite). None certifies anything: the caller certifies the answer.
"""

from __future__ import annotations

import numpy as np

from safeopt.errors import SolverError
from safeopt.solvers.lp import LinearProgram
from safeopt.solvers.status import Status

__all__ = ["WARM_SHIFT", "check_start", "mehrotra_start", "polish", "warm_start"]

NAME = "ipm"


def mehrotra_start(b, c, U, uU, normal):
    """Mehrotra's starting point (least-squares primal and dual, shifted into the interior), with the
    boxes respected: ``x`` at most ``0.9 u``, slacks ``s = u - x`` and their duals ``w`` positive."""
    lu = normal.factor(np.ones(c.shape[0]), 1e-12)
    x = normal.tdot(lu.solve(b))
    y = lu.solve(normal.dot(c))
    z = c - normal.tdot(y)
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


#: relative shift of a warm start into the interior (:func:`warm_start`): measured on the shortest-episode
#: face LP of the N = 100 imitation benchmark (16 features), started from the first LP's point and the
#: least-length values: 19, 15, 17 and 24 iterations for 1e-4, 1e-3, 1e-2 and 1e-1 (27 from Mehrotra's start)
WARM_SHIFT = 1e-3


def check_start(lp: LinearProgram, start) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``start`` as ``(x, y_eq, y_ub)`` float vectors of the sizes of ``lp``, finite; else SolverError."""
    try:
        x, y_eq, y_ub = (np.asarray(v, dtype=float).ravel() for v in start)
    except (TypeError, ValueError) as exc:
        raise SolverError(f"start must be a tuple (x, y_eq, y_ub) of real vectors; {exc}.", solver=NAME,
                          status=Status.UNSUPPORTED, reason="bad option") from exc
    for name, v, size in (("x", x, lp.n), ("y_eq", y_eq, lp.m_eq), ("y_ub", y_ub, lp.m_ub)):
        if v.size != size or not np.all(np.isfinite(v)):
            raise SolverError(f"start: {name} must be {size} finite numbers for this LP; got {v.size} entries"
                              f"{'' if np.all(np.isfinite(v)) else ' with NaN or inf'}.", solver=NAME,
                              status=Status.UNSUPPORTED, reason="bad option")
    return x, y_eq, y_ub


def warm_start(lp, start, c, lo, U, uU, perm, normal):
    """An interior starting point ``(x, y, z, s, w)`` of the method from a guess ``start = (x, y_eq, y_ub)``
    in ``lp``'s variables and safeopt's signs (any point: feasibility is not required).

    The guess is put in the method's standard form (lower bounds shifted to 0, inequality slacks
    ``b_ub - A_ub x``, rows permuted, ``y = -(y_eq, y_ub)``); the reduced costs ``c - A'y`` are split into
    ``z`` (lower bounds) and ``w`` (upper bounds). Every primal and dual entry is then shifted up by
    :data:`WARM_SHIFT` times its vector's mean and raised to at least a tenth of the mean complementarity
    over its partner (``x_j z_j >= 0.1 mu``), so that no pair starts far off the central path.
    """
    x0, y_eq0, y_ub0 = start
    x = x0 - lp.lb
    if lp.m_ub:
        x = np.concatenate([x, lp.b_ub - lp.A_ub @ x0])
    y = (-np.concatenate([y_eq0, y_ub0]))[perm]
    r = c - normal.tdot(y)
    z = np.maximum(r, 0.0)
    w = np.where(U, np.maximum(-r, 0.0), 0.0)
    x = np.where(U, np.clip(x, 0.0, uU), np.maximum(x, 0.0))
    s = np.where(U, uU - x, 1.0)

    def shifted(v, partner, mask):
        v = np.where(mask, v + WARM_SHIFT * max(float(v[mask].mean()), 1e-12), v)
        mu = float(v[mask] @ partner[mask]) / max(int(mask.sum()), 1)
        return v, mu

    every = np.ones(x.size, dtype=bool)
    x, _ = shifted(x, z, every)
    z, mu = shifted(z, x, every)
    x = np.maximum(x, 0.1 * mu / np.maximum(z, 1e-300))
    z = np.maximum(z, 0.1 * mu / np.maximum(x, 1e-300))
    if U.any():  # boxes: keep x strictly below u, and the slack pair (s, w) as centred as (x, z)
        x = np.where(U, np.minimum(x, uU * (1.0 - WARM_SHIFT)), x)
        s = np.where(U, uU - x, 1.0)
        w, _ = shifted(w, s, U)
        w = np.where(U, np.maximum(w, 0.1 * mu / np.maximum(s, 1e-300)), 0.0)
    return x, y, z, s, w


def polish(normal, x, b, c, U, uU, dobj, eps) -> np.ndarray:
    """``x`` moved onto ``A x = b`` by the least change in the ``x``-scaled norm (``dx = X A' (A X A')^{-1}
    (b - A x)``, one factor), if the moved point stays within its bounds and its relative gap to the dual
    objective ``dobj`` stays within ``max(eps, the old gap)``; else ``x`` unchanged. It removes the primal
    residual that an early stop leaves (N = 100 shortest face LP stopped at 1e-5: 3.4e-6 -> 1e-14)."""
    xs = np.maximum(x, 1e-300)
    r = b - normal.dot(x)
    moved = x + xs * normal.tdot(normal.factor(xs).solve(r))
    inside = np.all(moved >= 0) and np.all(moved[U] <= uU[U])

    def gap(v):
        p = float(c @ v)
        return abs(p - dobj) / (1.0 + abs(p) + abs(dobj))

    better = np.max(np.abs(b - normal.dot(moved)), initial=0.0) < np.max(np.abs(r), initial=0.0)
    return moved if inside and better and gap(moved) <= max(eps, gap(x)) else x
