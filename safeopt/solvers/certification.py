"""Certification: the one :class:`Certificate` type, and the LP certificate recomputed from the answer alone.

Every solve in safeopt (LP, the two-variable QP, the conic programs) ends in a :class:`Certificate`
that safeopt computed itself from the returned point and multipliers, never from what the solver said:

* ``primal_residual``: the largest constraint violation, scaled;
* ``dual_residual``: the largest violation of dual feasibility (stationarity and multiplier signs), scaled;
* ``gap``: the duality gap (LP, conic) or the complementarity ``max |lambda_i s_i|`` (QP), scaled;
* ``tol``: what all three were held to; ``status`` (:class:`~safeopt.solvers.status.Status`),
  ``backend`` (who produced the answer) and ``reason`` (the backend's own word, or why it failed);
* ``iterations`` and ``wall_time`` (seconds): the effort its producer reported (``-1``/NaN if unknown).

Tolerance convention. A residual is *relative*: divided by ``1 +`` the sup norms of the data it
involves (module :mod:`safeopt.solvers.lp` for the LP, :mod:`safeopt.solvers.qp2.residuals` for the QP).
The LPs are held to ``DEFAULT_TOL = 1e-7``; the QP to ``ACCEPT_TOL = 1e-9`` (raised to ``16 eps cond(W)``
for ill-conditioned weights). They differ by problem scale, not by meaning: the LPs have up to 10^5
variables and are solved by interior-point methods whose iterates reach relative accuracy 1e-8 to 1e-10
(a tighter acceptance would reject correct answers, measured on the gridworld LPs), while the QP has two
variables and is solved in closed form on its active set, exact to ``eps cond(W)``, so 1e-9 rejects
nothing correct and a filter action is certified to well below its physical resolution.

This module is the only place where an LP answer is certified (:func:`verified_solution`); a backend
returns a :class:`~safeopt.solvers.backend_answer.BackendAnswer` and :func:`safeopt.solvers.solve_lp`
certifies it once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.errors import ModelError, SolverError
from safeopt.solvers.lp import LinearProgram, LPSolution, floats
from safeopt.solvers.status import Status

__all__ = ["Certificate", "DEFAULT_TOL", "certify", "check_tol", "verified_solution"]

#: Default acceptance tolerance of the LP certificates (module docstring: tolerance convention).
DEFAULT_TOL = 1e-7


def check_tol(tol, name: str = "tol", *, allow_zero: bool = False) -> float:
    """``tol`` as a float; :class:`ModelError` unless it is a finite number ``> 0`` (``>= 0`` with
    ``allow_zero``): a NaN, infinite, zero or negative tolerance makes every acceptance test vacuous or
    impossible."""
    try:
        t = float(tol)
    except (TypeError, ValueError):
        t = float("nan")
    if not np.isfinite(t) or t < 0 or (t == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ModelError(f"{name} must be a finite number {bound} (a relative tolerance such as 1e-7); got {tol!r}.")
    return t


@dataclass(frozen=True, eq=False)
class Certificate:
    """What safeopt recomputed about one answer (module docstring), for an LP, a QP or a conic program.

    ``primal_objective``/``dual_objective`` are the objectives the gap compares (NaN where a program
    has no dual objective, as the QP's). ``accepted()`` is true iff ``status`` is optimal and all three
    residuals are at most ``tol``.
    """

    primal_residual: float
    dual_residual: float
    gap: float
    tol: float
    status: Status
    backend: str
    reason: str = ""
    primal_objective: float = float("nan")
    dual_objective: float = float("nan")
    iterations: int = -1
    wall_time: float = float("nan")

    def __post_init__(self) -> None:
        object.__setattr__(self, "status", Status(self.status))  # a loaded file stores the word

    @property
    def worst(self) -> float:
        """``max(primal_residual, dual_residual, gap)``."""
        return max(self.primal_residual, self.dual_residual, self.gap)

    def __eq__(self, other) -> bool:  # field by field, NaN equal to NaN (an unknown wall time, say)
        if type(other) is not Certificate:
            return NotImplemented
        return all(a == b or (a != a and b != b) for a, b in
                   ((getattr(self, f), getattr(other, f)) for f in self.__dataclass_fields__))

    __hash__ = object.__hash__

    def accepted(self) -> bool:
        """True iff the status is optimal and every residual is at most ``tol``."""
        return self.status == Status.OPTIMAL and self.worst <= self.tol

    def to_dict(self) -> dict:
        """The certificate as a plain dict (for printing or JSON; the CLI boundary)."""
        return {"backend": self.backend, "status": self.status.value, "reason": self.reason,
                "primal_residual": self.primal_residual, "dual_residual": self.dual_residual, "gap": self.gap,
                "tol": self.tol, "primal_objective": self.primal_objective, "dual_objective": self.dual_objective,
                "iterations": self.iterations, "wall_time_s": self.wall_time}


def _inf(v) -> float:
    return float(np.max(np.abs(v), initial=0.0))


def certify(lp: LinearProgram, x, y_eq, y_ub, *, tol: float = DEFAULT_TOL, backend: str = "",
            reason: str = "", iterations: int = -1, wall_time: float = float("nan")) -> tuple[Certificate, np.ndarray]:
    """Recompute primal/dual feasibility and the duality gap of ``(x, y_eq, y_ub)`` for ``lp``.

    Returns the :class:`Certificate` (status optimal if all three are ``<= tol``, else
    ``CERTIFICATE_FAILED``) and the reduced costs ``r = c + A_eq'y_eq + A_ub'y_ub`` (shape ``(n,)``).
    Pure; uses nothing a backend reported beyond the three vectors.
    """
    x = floats(x, "x").ravel()
    y_eq = floats(y_eq, "y_eq").ravel()
    y_ub = floats(y_ub, "y_ub").ravel()
    for name, v, size in (("x", x, lp.n), ("y_eq", y_eq, lp.m_eq), ("y_ub", y_ub, lp.m_ub)):
        if v.size != size:
            raise ModelError(f"{name} must have {size} entries for this LP; got {v.size}.")
    Ax_eq, Ax_ub = lp.A_eq @ x, lp.A_ub @ x
    b_scale = 1.0 + max(_inf(lp.b_eq), _inf(lp.b_ub), _inf(Ax_eq), _inf(Ax_ub))
    viol = [_inf(Ax_eq - lp.b_eq), np.max(Ax_ub - lp.b_ub, initial=0.0),
            np.max(lp.lb - x, initial=0.0), np.max(x - lp.ub, initial=0.0)]
    primal_residual = max(0.0, *viol) / b_scale

    Aty_eq, Aty_ub = lp.A_eq.T @ y_eq, lp.A_ub.T @ y_ub
    r = lp.c + Aty_eq + Aty_ub
    c_scale = 1.0 + max(_inf(lp.c), _inf(Aty_eq), _inf(Aty_ub))
    lb_fin, ub_fin = np.isfinite(lp.lb), np.isfinite(lp.ub)
    z_l = np.where(lb_fin, np.maximum(r, 0.0), 0.0)
    z_u = np.where(ub_fin, np.maximum(-r, 0.0), 0.0)
    dual_viol = np.abs(r - z_l + z_u)  # the part of r that no finite bound can absorb
    dual_residual = max(_inf(dual_viol), np.max(-y_ub, initial=0.0)) / c_scale

    primal_obj = float(lp.c @ x)
    dual_obj = float(-lp.b_eq @ y_eq - lp.b_ub @ np.maximum(y_ub, 0.0)
                     + np.dot(np.where(lb_fin, lp.lb, 0.0), z_l) - np.dot(np.where(ub_fin, lp.ub, 0.0), z_u))
    gap = abs(primal_obj - dual_obj) / (1.0 + abs(primal_obj) + abs(dual_obj))
    worst = max(primal_residual, dual_residual, gap)
    status = Status.OPTIMAL if worst <= tol else Status.CERTIFICATE_FAILED
    cert = Certificate(float(primal_residual), float(dual_residual), float(gap), float(tol), status, backend, reason,
                       primal_obj, dual_obj, int(iterations), float(wall_time))
    return cert, r


def verified_solution(lp: LinearProgram, x, y_eq, y_ub, *, reason: str, solver: str, wall_time: float,
                      iterations: int = -1, tol: float = DEFAULT_TOL) -> LPSolution:
    """Certify ``(x, y_eq, y_ub)`` for ``lp`` and wrap it as an :class:`LPSolution`.

    The one place where any candidate solution (from a backend, or built from the MDP's structure) is
    accepted; ``reason`` is the producer's own word for the answer (kept in the certificate). Raises
    :class:`SolverError` (status ``CERTIFICATE_FAILED``) with the residuals if the certificate exceeds
    ``tol``.
    """
    tol = check_tol(tol)
    cert, r = certify(lp, x, y_eq, y_ub, tol=tol, backend=solver, reason=reason, iterations=iterations,
                      wall_time=wall_time)
    if not cert.accepted():
        raise SolverError(
            f"{solver} reported {reason!r} but its answer fails safeopt's certificate at tol={tol:g}: "
            f"primal residual {cert.primal_residual:.2e}, dual residual {cert.dual_residual:.2e}, "
            f"duality gap {cert.gap:.2e}. Try another backend or a looser tol.",
            solver=solver, status=Status.CERTIFICATE_FAILED, reason=reason,
        )
    return LPSolution(x=np.asarray(x, dtype=float), y_eq=np.asarray(y_eq, dtype=float),
                      y_ub=np.asarray(y_ub, dtype=float), reduced_costs=r, certificate=cert)
