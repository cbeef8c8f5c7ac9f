"""The answers of the two-variable QP solver: one instance (:class:`QP2Solution`) or n (:class:`QPBatchSolution`).

Both carry the primal point, the multipliers, the status and the three scaled KKT residuals of
:func:`safeopt.solvers.qp2.residuals.qp2_residuals` under safeopt's one naming (``primal_residual``: the
largest row violation; ``dual_residual``: stationarity and multiplier signs; ``gap``: complementarity),
so whoever holds an answer can check it; an action is used only where :meth:`~QPBatchSolution.accepted`
holds. :attr:`QP2Solution.certificate` is the :class:`~safeopt.solvers.certification.Certificate` of one
instance; the batch stores its statuses as ``int8`` codes of :class:`~safeopt.solvers.status.Status`
(:attr:`Status.code <safeopt.solvers.status.Status.code>`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.solvers.certification import Certificate
from safeopt.solvers.status import Status, status_of_code

__all__ = [
    "ACCEPT_TOL",
    "COND_FACTOR",
    "acceptance_tolerance",
    "QP2Solution",
    "QPBatchSolution",
]

#: An action is accepted only when all three scaled residuals are at most this (for a well-conditioned W); why
#: it differs from the LPs' 1e-7: :mod:`safeopt.solvers.certification` (tolerance convention).
ACCEPT_TOL = 1e-9
#: The acceptance tolerance grows to ``COND_FACTOR * eps * cond(W)`` where that is larger: a solve with a
#: weight of condition number kappa is exact only to about ``eps * kappa`` in its stationarity (measured:
#: at most 1.4 eps kappa on 40,000 instances with kappa in 1e7-1e9), so a fixed 1e-9 rejected correct
#: answers there. Below kappa ~ 2.8e5 the tolerance is ACCEPT_TOL itself.
COND_FACTOR = 16.0
_EPS = float(np.finfo(float).eps)


def acceptance_tolerance(tol, conditioning):
    """``max(tol, COND_FACTOR * eps * conditioning)``: the tolerance a residual is held to (float or array)."""
    return np.maximum(tol, COND_FACTOR * _EPS * np.asarray(conditioning, dtype=float))


@dataclass(frozen=True)
class QP2Solution:
    """The solution of one instance and its certificate.

    Attributes
    ----------
    status:
        :class:`~safeopt.solvers.status.Status`: ``OPTIMAL`` (a KKT point was found), ``INFEASIBLE`` (a
        Farkas certificate was found) or ``NUMERICAL`` (neither; never returned on well-posed input,
        kept so no path is silent).
    a:
        (2,) the minimiser (a_x, a_y), ft/frame; ``a0`` copied for infeasible/failed instances (a
        placeholder: callers must not apply it, see :meth:`accepted`).
    multipliers:
        (m,) lambda >= 0 of the rows of ``G a <= h`` (stationarity ``2 W (a - a0) + G^T lambda = 0``).
    active:
        Indices of the rows of the optimal active set (the candidate's defining rows).
    primal_residual, dual_residual, gap:
        The scaled residuals of :func:`~safeopt.solvers.qp2.residuals.qp2_residuals` (row violation,
        stationarity, complementarity).
    objective:
        ``(a - a0)^T W (a - a0)``.
    farkas:
        (m,) Farkas vector y (>= 0, ``G^T y = 0``, ``h^T y < 0``) for infeasible instances, else zeros.
    infeasibility:
        For infeasible instances the smallest uniform relaxation (ft/frame in the W metric, rows
        normalised to unit length) that would make the rows feasible, as certified by ``farkas``; 0
        otherwise.
    conditioning:
        cond(W), the ratio of its eigenvalues (sets the acceptance tolerance, :func:`acceptance_tolerance`).
    backend:
        Who produced the answer (``"qp2"``: the exact solver; ``"daqp"``).
    """

    status: Status
    a: np.ndarray
    multipliers: np.ndarray
    active: tuple[int, ...]
    primal_residual: float
    dual_residual: float
    gap: float
    objective: float
    farkas: np.ndarray
    infeasibility: float
    conditioning: float = 1.0
    backend: str = "qp2"

    def __post_init__(self) -> None:
        object.__setattr__(self, "status", Status(self.status))

    def accepted(self, tol: float = ACCEPT_TOL) -> bool:
        """True iff the status is optimal and every scaled residual is at most
        ``acceptance_tolerance(tol, conditioning)``."""
        t = float(acceptance_tolerance(tol, self.conditioning))
        return (
            self.status == Status.OPTIMAL
            and self.primal_residual <= t
            and self.dual_residual <= t
            and self.gap <= t
        )

    @property
    def certificate(self) -> Certificate:
        """The :class:`~safeopt.solvers.certification.Certificate` of this answer at :data:`ACCEPT_TOL`
        (raised for an ill-conditioned W); ``CERTIFICATE_FAILED`` if an optimal answer misses it."""
        t = float(acceptance_tolerance(ACCEPT_TOL, self.conditioning))
        status = self.status
        if status == Status.OPTIMAL and not self.accepted():
            status = Status.CERTIFICATE_FAILED
        reason = f"infeasibility {self.infeasibility:.3g} (Farkas)" if status == Status.INFEASIBLE else ""
        return Certificate(self.primal_residual, self.dual_residual, self.gap, t, status, self.backend, reason,
                           self.objective)


@dataclass(frozen=True)
class QPBatchSolution:
    """Solutions of n instances with m rows each; the fields of :class:`QP2Solution`, stacked.

    ``a`` (n, 2); ``status`` (n,) int8, the :attr:`~safeopt.solvers.status.Status.code` of
    ``Status.OPTIMAL``, ``INFEASIBLE`` or ``NUMERICAL``; ``multipliers`` (n, m); ``active`` (n, m) bool;
    ``primal_residual``, ``dual_residual``, ``gap``, ``objective``, ``infeasibility``, ``conditioning``
    (n,); ``farkas`` (n, m).
    """

    a: np.ndarray
    status: np.ndarray
    multipliers: np.ndarray
    active: np.ndarray
    primal_residual: np.ndarray
    dual_residual: np.ndarray
    gap: np.ndarray
    objective: np.ndarray
    farkas: np.ndarray
    infeasibility: np.ndarray
    conditioning: np.ndarray

    @property
    def n(self) -> int:
        return int(self.a.shape[0])

    def accepted(self, tol: float = ACCEPT_TOL) -> np.ndarray:
        """(n,) bool: optimal and every scaled residual at most ``acceptance_tolerance(tol, conditioning)``."""
        t = acceptance_tolerance(tol, self.conditioning)
        return (
            (self.status == Status.OPTIMAL.code)
            & (self.primal_residual <= t)
            & (self.dual_residual <= t)
            & (self.gap <= t)
        )

    def solution(self, i: int) -> QP2Solution:
        """The :class:`QP2Solution` of instance ``i``."""
        return QP2Solution(
            status=status_of_code(self.status[i]),
            a=self.a[i].copy(),
            multipliers=self.multipliers[i].copy(),
            active=tuple(int(k) for k in np.flatnonzero(self.active[i])),
            primal_residual=float(self.primal_residual[i]),
            dual_residual=float(self.dual_residual[i]),
            gap=float(self.gap[i]),
            objective=float(self.objective[i]),
            farkas=self.farkas[i].copy(),
            infeasibility=float(self.infeasibility[i]),
            conditioning=float(self.conditioning[i]),
        )

    @staticmethod
    def concatenate(parts) -> QPBatchSolution:
        """The solutions of consecutive blocks as one."""
        return QPBatchSolution(*(np.concatenate([getattr(p, f) for p in parts])
                                 for f in QPBatchSolution.__dataclass_fields__))
