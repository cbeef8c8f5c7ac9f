"""What a backend hands back before safeopt certifies it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RawResult", "OPTIMAL", "INFEASIBLE", "UNBOUNDED", "FAILED"]

#: safeopt's status vocabulary; each backend maps its native codes onto these.
OPTIMAL, INFEASIBLE, UNBOUNDED, FAILED = "optimal", "infeasible", "unbounded", "failed"


@dataclass(frozen=True, eq=False)
class RawResult:
    """A backend's answer in safeopt's sign conventions (see :mod:`safeopt.solvers.lp`).

    ``outcome`` is one of :data:`OPTIMAL`, :data:`INFEASIBLE`, :data:`UNBOUNDED`, :data:`FAILED`;
    ``status`` is the backend's own word for it. ``x``/``y_eq``/``y_ub`` may be ``None`` unless optimal.
    """

    outcome: str
    status: str
    x: np.ndarray | None = None
    y_eq: np.ndarray | None = None
    y_ub: np.ndarray | None = None
    iterations: int = -1
