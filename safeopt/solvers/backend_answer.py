"""What an LP backend hands back before safeopt certifies it (:mod:`safeopt.solvers.certification`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.solvers.status import Status

__all__ = ["BackendAnswer"]


@dataclass(frozen=True, eq=False)
class BackendAnswer:
    """A backend's answer in safeopt's sign conventions (see :mod:`safeopt.solvers.lp`).

    ``status`` is the backend's verdict in safeopt's vocabulary (:class:`~safeopt.solvers.status.Status`,
    through the backend module's ``STATUS_MAP``); ``reason`` is the backend's own word for it.
    ``x``/``y_eq``/``y_ub`` may be ``None`` unless the status is optimal.
    """

    status: Status
    reason: str
    x: np.ndarray | None = None
    y_eq: np.ndarray | None = None
    y_ub: np.ndarray | None = None
    iterations: int = -1
