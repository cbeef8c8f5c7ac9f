"""The linear program, its solution and the certificate that safeopt computes itself.

A :class:`LinearProgram` is::

    minimise    c' x
    subject to  A_eq x  = b_eq          (dual y_eq, free)
                A_ub x <= b_ub          (dual y_ub >= 0)
                lb <= x <= ub           (bound duals from the reduced costs)

with the Lagrangian ``L = c'x + y_eq'(A_eq x - b_eq) + y_ub'(A_ub x - b_ub) - z_l'(x - lb) + z_u'(x - ub)``.
Stationarity reads ``c + A_eq' y_eq + A_ub' y_ub = r`` with *reduced costs* ``r = z_l - z_u``: ``r_j >= 0``
is allowed only where ``lb_j`` is finite, ``r_j <= 0`` only where ``ub_j`` is finite.

Whatever a backend reports, :func:`certify` recomputes from ``(x, y_eq, y_ub)`` alone:

* ``primal_residual``: the largest violation of the equality, inequality and bound constraints,
  divided by ``1 + max(||b_eq||, ||b_ub||, ||A_eq x||, ||A_ub x||)`` (sup norms);
* ``dual_residual``: the largest violation of dual feasibility (``y_ub >= 0`` and the sign rules of
  ``r``), divided by ``1 + max(||c||, ||A_eq' y_eq||, ||A_ub' y_ub||)``;
* ``duality_gap``: ``|c'x - d(y)| / (1 + |c'x| + |d(y)|)`` with the dual objective
  ``d(y) = -b_eq'y_eq - b_ub'y_ub + lb'z_l - ub'z_u``, ``z_l = max(r, 0)``, ``z_u = max(-r, 0)`` on
  finite bounds.

A solution is accepted only if all three are ``<= tol``. The computation lives in
:func:`safeopt.solvers.certification.certify`, the one place an LP answer is certified.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from safeopt.errors import ModelError

if TYPE_CHECKING:
    from safeopt.solvers.certification import Certificate
    from safeopt.solvers.status import Status

__all__ = ["LinearProgram", "LPSolution", "floats"]


def floats(v, name: str) -> np.ndarray:
    """``v`` as a float array; :class:`ModelError` naming ``name`` if it does not convert."""
    try:
        return np.asarray(v, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name} must hold real numbers; could not convert it ({exc}).") from exc


def _sparse_or_none(M, name: str, n: int | None):
    if M is None:
        return None
    try:
        M = sp.csr_matrix(M, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name} must be a real matrix; could not convert it ({exc}).") from exc
    if n is not None and M.shape[1] != n:
        raise ModelError(f"{name} has {M.shape[1]} columns but c has {n} entries.")
    if not np.all(np.isfinite(M.data)):
        raise ModelError(f"{name} has NaN or infinite entries.")
    return M


def _vector(v, name: str, m: int) -> np.ndarray:
    v = floats(v, name).ravel()
    if v.shape != (m,):
        raise ModelError(f"{name} must have {m} entries to match its matrix; got {v.shape[0]}.")
    if not np.all(np.isfinite(v)):
        raise ModelError(f"{name} has NaN or infinite entries.")
    return v


def _bounds(v, n: int, name: str) -> np.ndarray:
    v = floats(v, name)
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,):
        raise ModelError(f"{name} must be a scalar or have shape ({n},); got {v.shape}.")
    if np.any(np.isnan(v)):
        raise ModelError(f"{name} has NaN entries.")
    return v


@dataclass(frozen=True, eq=False)
class LinearProgram:
    """``min c'x`` s.t. ``A_eq x = b_eq``, ``A_ub x <= b_ub``, ``lb <= x <= ub`` (see module docstring).

    Matrices are stored as scipy.sparse CSR; ``lb``/``ub`` as ``(n,)`` arrays with ``-inf``/``inf``
    for free sides. Validated at construction (shapes, NaN, ``lb <= ub``).
    """

    c: np.ndarray
    A_eq: sp.csr_matrix | None = None
    b_eq: np.ndarray | None = None
    A_ub: sp.csr_matrix | None = None
    b_ub: np.ndarray | None = None
    lb: np.ndarray | float = 0.0
    ub: np.ndarray | float = np.inf

    def __post_init__(self) -> None:
        c = floats(self.c, "the objective c")
        if c.ndim > 1:
            raise ModelError(f"the objective c must be a vector of shape (n,); got shape {c.shape}. Flatten it "
                             "yourself (c.ravel()) if that is the order of your variables.")
        c = c.ravel()
        if not np.all(np.isfinite(c)):
            raise ModelError("the objective c has NaN or infinite entries.")
        n = c.size
        A_eq = _sparse_or_none(self.A_eq, "A_eq", n)
        A_ub = _sparse_or_none(self.A_ub, "A_ub", n)
        if (A_eq is None) != (self.b_eq is None):
            raise ModelError("A_eq and b_eq must be given together.")
        if (A_ub is None) != (self.b_ub is None):
            raise ModelError("A_ub and b_ub must be given together.")
        if A_eq is None:
            A_eq, b_eq = sp.csr_matrix((0, n)), np.zeros(0)
        else:
            b_eq = _vector(self.b_eq, "b_eq", A_eq.shape[0])
        if A_ub is None:
            A_ub, b_ub = sp.csr_matrix((0, n)), np.zeros(0)
        else:
            b_ub = _vector(self.b_ub, "b_ub", A_ub.shape[0])
        lb, ub = _bounds(self.lb, n, "lb"), _bounds(self.ub, n, "ub")
        if np.any(lb > ub):
            j = int(np.flatnonzero(lb > ub)[0])
            raise ModelError(f"variable {j} has lb = {lb[j]} > ub = {ub[j]}: the program is infeasible.")
        for name, val in (("c", c), ("A_eq", A_eq), ("b_eq", b_eq), ("A_ub", A_ub), ("b_ub", b_ub),
                          ("lb", lb), ("ub", ub)):
            object.__setattr__(self, name, val)

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.c.size

    @property
    def m_eq(self) -> int:
        return self.A_eq.shape[0]

    @property
    def m_ub(self) -> int:
        return self.A_ub.shape[0]


@dataclass(frozen=True, eq=False, repr=False)
class LPSolution:
    """A verified optimal solution of a :class:`LinearProgram` with its certificate.

    Attributes
    ----------
    x, y_eq, y_ub, reduced_costs:
        Primal point ``(n,)``, equality duals ``(m_eq,)``, inequality duals ``(m_ub,)`` (``>= 0``),
        reduced costs ``(n,)`` (sign conventions in the module docstring).
    certificate:
        The :class:`~safeopt.solvers.certification.Certificate` safeopt recomputed (residuals, gap, ``tol``,
        status, backend, the backend's own word as ``reason``, iterations, seconds spent in the backend);
        accepted, or the solve raised.

    ``objective`` (``c'x``), ``status``, ``solver``, ``tol``, ``primal_residual``, ``dual_residual``,
    ``duality_gap``, ``wall_time`` and ``iterations`` read the certificate.
    """

    x: np.ndarray
    y_eq: np.ndarray
    y_ub: np.ndarray
    reduced_costs: np.ndarray
    certificate: Certificate
    extra: dict = field(default_factory=dict)

    @property
    def wall_time(self) -> float:
        return self.certificate.wall_time

    @property
    def iterations(self) -> int:
        return self.certificate.iterations

    @property
    def objective(self) -> float:
        return self.certificate.primal_objective

    @property
    def status(self) -> Status:
        return self.certificate.status

    @property
    def solver(self) -> str:
        return self.certificate.backend

    @property
    def tol(self) -> float:
        return self.certificate.tol

    @property
    def primal_residual(self) -> float:
        return self.certificate.primal_residual

    @property
    def dual_residual(self) -> float:
        return self.certificate.dual_residual

    @property
    def duality_gap(self) -> float:
        return self.certificate.gap

    def to_dict(self) -> dict:
        """The certificate as a plain dict, with the objective (for output)."""
        return {**self.certificate.to_dict(), "objective": self.objective}

    def __repr__(self) -> str:
        c = self.certificate
        return (f"LPSolution(solver={c.backend!r}, status={c.status.value!r}, objective={self.objective:.6g}, "
                f"primal_residual={c.primal_residual:.3g}, dual_residual={c.dual_residual:.3g}, gap={c.gap:.3g}, "
                f"x=<array {self.x.shape}>)")
