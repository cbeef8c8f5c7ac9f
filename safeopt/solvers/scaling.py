"""Right-hand-side scaling, in one place: the factor that brings a right-hand side to unit size.

The tabular LPs have right-hand sides ``(1 - gamma) d0`` or ``d0``, whose entries are ``~1 / S`` on an
``S``-state MDP: far below the backends' absolute tolerances, which hurts interior-point methods. Every
LP that safeopt scales is positively homogeneous in that right-hand side (the flow LPs in ``d0`` and the
target ``mu_hat``; the planning LPs in their state weight), so it is solved for ``b / k`` with
``k = rhs_scale(b)`` and the answer multiplied back by ``k``; duals are unchanged.
"""

from __future__ import annotations

import numpy as np

__all__ = ["rhs_scale"]


def rhs_scale(b) -> float:
    """``k = max_i |b_i|`` (1 when ``b`` is zero or empty): dividing ``b`` by ``k`` brings its largest
    entry to 1. ``b``: any array (its entries in the units of the LP's rows)."""
    k = float(np.max(np.abs(np.asarray(b, dtype=float)), initial=0.0))
    return k if k > 0 and np.isfinite(k) else 1.0
