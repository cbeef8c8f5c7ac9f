"""Conic programs over zero, nonnegative and exponential cones, solved by Clarabel and certified by safeopt.

A :class:`ConicProgram` is, in Clarabel's standard form::

    minimise    c' x
    subject to  A x + s = b,    s in K = {0}^m0 x R_+^m1 x K_exp^e

with the exponential cone ``K_exp = cl{(u, v, w) : v > 0, v exp(u / v) <= w}`` (rows in that order, three
per cone). Its dual is ``maximise -b' z  s.t.  c + A' z = 0,  z in K*``, with ``K* = R^m0 x R_+^m1 x
K_exp*`` and ``K_exp* = cl{(u, v, w) : u < 0, -u exp(v / u) <= e w}``.

Whatever Clarabel reports, :func:`certify_conic` recomputes from ``(x, z)`` alone:

* ``primal_residual``: the largest of ``|A0 x - b0|`` (the zero rows, for example flow constraints),
  ``max(0, -(b1 - A1 x))`` (nonnegative rows) and the exponential-cone violation of ``s = b - A x``,
  divided by ``1 + max(||b||_inf, ||A x||_inf)``. The cone violation of ``(u, v, w)`` is how far ``u``
  must decrease to enter the cone, ``max(0, u - v log(w / v))`` for ``v, w > 0`` (an upper bound on the
  Euclidean distance to the cone); on ``v <= 0`` or ``w <= 0`` it is ``max(0, -v, -w) + max(0, u)``;
* ``dual_residual``: the largest of ``|c + A' z|`` (stationarity), ``max(0, -z1)`` and the violation of
  ``z_exp in K_exp*`` (how far ``v`` must increase: ``max(0, u (1 + log(w / -u)) - v)`` for
  ``u < 0 < w``), divided by ``1 + max(||c||_inf, ||A' z||_inf)``;
* ``gap`` (the duality gap): ``|c'x + b'z| / (1 + |c'x| + |b'z|)``.

:func:`solve_conic` accepts an answer only if all three are ``<= tol``. Where Clarabel stops at
``AlmostSolved`` (its "optimal_inaccurate"), stalls or hits its iteration limit, the program is re-solved
with tighter tolerances, shorter steps and more iterations (``resolves`` counts them); an answer that
still fails the certificate raises :class:`~safeopt.errors.SolverError` carrying the certificate; it is
never returned as optimal.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from safeopt.errors import InfeasibleError, ModelError, SolverError
from safeopt.solvers.certification import Certificate
from safeopt.solvers.clarabel_backend import STATUS_MAP, status_of
from safeopt.solvers.status import Status

__all__ = ["ConicProgram", "ConicSolution", "certify_conic", "solve_conic", "exp_cone_violation",
           "dual_exp_cone_violation"]


@dataclass(frozen=True, eq=False)
class ConicProgram:
    """``min c'x  s.t.  A x + s = b,  s in {0}^n_zero x R_+^n_nonneg x K_exp^n_exp`` (module docstring).

    ``A`` is stored as scipy.sparse CSC of shape ``(n_zero + n_nonneg + 3 n_exp, n)``.
    """

    c: np.ndarray
    A: sp.csc_matrix
    b: np.ndarray
    n_zero: int
    n_nonneg: int
    n_exp: int

    def __post_init__(self) -> None:
        c = np.asarray(self.c, dtype=float).ravel()
        A = sp.csc_matrix(self.A, dtype=float)
        b = np.asarray(self.b, dtype=float).ravel()
        rows = self.n_zero + self.n_nonneg + 3 * self.n_exp
        if A.shape != (rows, c.size) or b.shape != (rows,):
            raise ModelError(f"conic program: A must be ({rows}, {c.size}) and b ({rows},) for the cone sizes "
                             f"given; got A {A.shape}, b {b.shape}.")
        for name, v in (("c", c), ("b", b), ("A", A.data)):
            if not np.all(np.isfinite(v)):
                raise ModelError(f"conic program: {name} has NaN or infinite entries.")
        object.__setattr__(self, "c", c)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)


@dataclass(frozen=True, eq=False)
class ConicSolution:
    """A certified solution: primal ``x`` ``(n,)``, slack ``s = b - A x`` and dual ``z`` (rows of ``A``).

    ``certificate`` is the :class:`~safeopt.solvers.certification.Certificate` of :func:`certify_conic` (its
    ``reason`` is Clarabel's own word, ``AlmostSolved`` where that was accepted; its ``iterations`` and
    ``wall_time`` are over all solves); ``resolves`` the number of re-solves, ``extra`` the optional accuracy
    check of :func:`solve_conic`. ``objective``, ``dual_objective``, ``status``, ``solver``, ``tol``, the
    residuals, ``wall_time`` and ``iterations`` read the certificate; :meth:`to_dict` is the output form.
    """

    x: np.ndarray
    z: np.ndarray
    s: np.ndarray
    certificate: Certificate
    resolves: int
    extra: dict = field(default_factory=dict)

    objective = property(lambda self: self.certificate.primal_objective)
    dual_objective = property(lambda self: self.certificate.dual_objective)
    status = property(lambda self: self.certificate.status)
    solver = property(lambda self: self.certificate.backend)
    tol = property(lambda self: self.certificate.tol)
    primal_residual = property(lambda self: self.certificate.primal_residual)
    dual_residual = property(lambda self: self.certificate.dual_residual)
    duality_gap = property(lambda self: self.certificate.gap)
    wall_time = property(lambda self: self.certificate.wall_time)
    iterations = property(lambda self: self.certificate.iterations)

    def to_dict(self) -> dict:
        """The certificate as a plain dict with the objective, iterations, re-solves and wall time (output)."""
        return {**self.certificate.to_dict(), "objective": self.objective, "resolves": self.resolves, **self.extra}


#: Appended to a failed solve of a discounted program (measured: 20 x 20 and 30 x 30 gridworlds with gamma >= 0.9,
#: where the absorbing goal holds 60-75 % of the occupancy and 1e4 times the mass of any other state).
DISCOUNTED_HINT = (" In a discounted MDP an absorbing state that collects most of the occupancy makes the program "
                   "badly scaled; an episodic (SSP, gamma = 1) model of the same task solves reliably.")


def exp_cone_violation(uvw: np.ndarray) -> np.ndarray:
    """Per-cone violation of ``(u, v, w) in K_exp`` for an ``(e, 3)`` array (0 inside; see module doc)."""
    u, v, w = uvw[:, 0], uvw[:, 1], uvw[:, 2]
    pos = (v > 0) & (w > 0)
    out = np.maximum(0.0, -v) + np.maximum(0.0, -w) + np.maximum(0.0, u)
    vp, wp = v[pos], w[pos]
    out[pos] = np.maximum(0.0, u[pos] - vp * np.log(wp / vp))
    return out


def dual_exp_cone_violation(uvw: np.ndarray) -> np.ndarray:
    """Per-cone violation of ``(u, v, w) in K_exp*`` for an ``(e, 3)`` array (0 inside; see module doc)."""
    u, v, w = uvw[:, 0], uvw[:, 1], uvw[:, 2]
    inner = (u < 0) & (w > 0)
    out = np.maximum(0.0, u) + np.maximum(0.0, -w) + np.maximum(0.0, -v)  # boundary u = 0: v, w >= 0
    ui, wi = u[inner], w[inner]
    out[inner] = np.maximum(0.0, ui * (1.0 + np.log(wi / -ui)) - v[inner])
    return out


def _inf(v) -> float:
    return float(np.max(np.abs(v), initial=0.0))


def certify_conic(prog: ConicProgram, x, z, *, tol: float = 1e-7, backend: str = "clarabel",
                  reason: str = "") -> Certificate:
    """Recompute the scaled primal residual, dual residual and duality gap of ``(x, z)`` (module doc).

    Pure: uses nothing a solver reported beyond the two vectors. Returns the
    :class:`~safeopt.solvers.certification.Certificate` (status optimal iff all three are ``<= tol``, else
    ``CERTIFICATE_FAILED``; ``backend``/``reason`` say who answered and what it said).
    """
    x, z = np.asarray(x, dtype=float), np.asarray(z, dtype=float)
    m0, m1 = prog.n_zero, prog.n_nonneg
    Ax = prog.A @ x
    s = prog.b - Ax
    p_viol = max(_inf(s[:m0]), float(np.max(-s[m0:m0 + m1], initial=0.0)),
                 float(np.max(exp_cone_violation(s[m0 + m1:].reshape(-1, 3)), initial=0.0)))
    Atz = prog.A.T @ z
    d_viol = max(_inf(prog.c + Atz), float(np.max(-z[m0:m0 + m1], initial=0.0)),
                 float(np.max(dual_exp_cone_violation(z[m0 + m1:].reshape(-1, 3)), initial=0.0)))
    pobj, dobj = float(prog.c @ x), float(-prog.b @ z)
    p_res = p_viol / (1.0 + max(_inf(prog.b), _inf(Ax)))
    d_res = d_viol / (1.0 + max(_inf(prog.c), _inf(Atz)))
    gap = abs(pobj - dobj) / (1.0 + abs(pobj) + abs(dobj))
    ok = max(p_res, d_res, gap) <= tol
    return Certificate(p_res, d_res, gap, float(tol), Status.OPTIMAL if ok else Status.CERTIFICATE_FAILED, backend,
                       reason, pobj, dobj)


#: Clarabel settings of the first solve and of each re-solve: (tolerance, max step fraction, iteration factor).
#: The first tolerance is tight because the policy ``mu / rho`` is only as accurate as the iterate: on
#: gridworlds 1e-9 left 3e-5 between the program's policy and the soft-optimal policy of its dual reward,
#: 1e-11 left 3e-6 (5 x 5) and 3e-8 (30 x 30). A step fraction below Clarabel's 0.99 keeps the iterates
#: away from the cone boundaries: at 0.99 Clarabel stalled (``InsufficientProgress``) on thin l1-relaxed
#: feasible sets and stopped at ``AlmostSolved`` on 50 x 50 grids; at 0.95 both 50 x 50 programs reached
#: ``Solved`` in 50 iterations. Re-solves tighten the tolerance and the step and allow more iterations;
#: 1e-13 is the one that brought the policy residual of a 3 x 3 discounted GAIL instance from 1.1e-5
#: (at 1e-12 and 1e-11) to 1.8e-7.
SCHEDULE = ((1e-11, 0.95, 1), (1e-13, 0.9, 2), (1e-12, 0.8, 4))


def _clarabel_once(prog: ConicProgram, tol_inner: float, max_iter: int, verbose: bool, step: float = 0.95):
    import clarabel

    cones = []
    if prog.n_zero:
        cones.append(clarabel.ZeroConeT(prog.n_zero))
    if prog.n_nonneg:
        cones.append(clarabel.NonnegativeConeT(prog.n_nonneg))
    cones += [clarabel.ExponentialConeT()] * prog.n_exp
    st = clarabel.DefaultSettings()
    st.verbose = verbose
    st.max_iter = max_iter
    st.max_step_fraction = step
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = tol_inner
    n = prog.c.size
    sol = clarabel.DefaultSolver(sp.csc_matrix((n, n)), prog.c, prog.A, prog.b, cones, st).solve()
    return sol, status_of(sol)[1]


def solve_conic(prog: ConicProgram, *, tol: float = 1e-7, max_iter: int = 200, verbose: bool = False,
                what: str = "the conic program", hint: str = "", verdict_hint: str = "", check=None,
                check_tol: float = 2e-6,
                check_name: str = "check") -> ConicSolution:
    """Solve ``prog`` with Clarabel (native API) and return it only if safeopt's certificate holds.

    The first solve uses Clarabel tolerances ``min(1e-11, tol / 100)``; on ``AlmostSolved``,
    ``InsufficientProgress``, ``MaxIterations`` or a failed certificate the program is solved again with
    the next settings of :data:`SCHEDULE` (tighter tolerances, shorter steps, more iterations). An answer
    is returned when Clarabel says ``Solved`` and the certificate holds at ``tol``; after the last
    re-solve an ``AlmostSolved`` answer is returned only if the certificate holds (the certificate's
    ``reason`` then says ``AlmostSolved``). ``resolves`` counts the re-solves. ``hint`` is appended to
    the message of a failed solve, ``verdict_hint`` to that of an infeasible or unbounded verdict (what the
    caller's user should change), so the verdict is worded here, once.

    ``check(x, z) -> float`` is an optional accuracy measure of a certified answer beyond the certificate
    (for the imitation programs: how far the policy of ``x`` is from the soft-optimal policy of the dual
    reward); an answer whose check exceeds ``check_tol`` is re-solved with the next, tighter settings, and
    if none passes, the certified answer with the smallest check is returned with a ``UserWarning``. The
    value is stored in the solution's ``extra`` under ``check_name``.

    Raises
    ------
    InfeasibleError
        Clarabel proved ``prog`` primal infeasible (or its dual infeasible: unbounded).
    SolverError
        No certified answer after the last re-solve; the message holds the last certificate.
    """
    t0 = time.perf_counter()
    iters_total, cert, word, best, status = 0, None, "not run", None, Status.NUMERICAL
    for attempt, (inner, step, factor) in enumerate(SCHEDULE):
        inner = min(inner, tol / 100)
        sol, word = _clarabel_once(prog, inner, max_iter * factor, verbose, step)
        status = STATUS_MAP.get(word, Status.NUMERICAL)
        iters_total += int(sol.iterations)
        if status in (Status.INFEASIBLE, Status.UNBOUNDED):
            said = ("infeasible (status" if status == Status.INFEASIBLE
                    else "unbounded (its dual is infeasible; status")
            raise InfeasibleError(f"clarabel: {what} is {said} {word}).{verdict_hint}", solver="clarabel",
                                  status=status, reason=word)
        x, z = np.asarray(sol.x, dtype=float), np.asarray(sol.z, dtype=float)
        if x.size != prog.c.size or not (np.all(np.isfinite(x)) and np.all(np.isfinite(z))):
            continue
        cert = certify_conic(prog, x, z, tol=tol, reason=word)
        last = attempt == len(SCHEDULE) - 1
        if cert.accepted() and (word == "Solved" or (last and word == "AlmostSolved")):
            r = float(check(x, z)) if check is not None else 0.0
            if best is None or r < best[0]:
                best = (r, x, z, cert, attempt)
            if r <= check_tol:
                break
    if best is not None:
        r, x, z, cert, attempt = best
        if r > check_tol:
            warnings.warn(f"{what}: certified, but its {check_name} {r:.2g} exceeds {check_tol:g} after "
                          f"{len(SCHEDULE) - 1} re-solves (the iterate's accuracy limits it).", UserWarning,
                          stacklevel=3)
        cert = dataclasses.replace(cert, iterations=iters_total, wall_time=time.perf_counter() - t0)
        return ConicSolution(x=x, z=z, s=prog.b - prog.A @ x, certificate=cert, resolves=attempt,
                             extra={} if check is None else {check_name: r})
    detail = ("no finite point" if cert is None else
              f"primal residual {cert.primal_residual:.2e}, dual residual {cert.dual_residual:.2e}, "
              f"duality gap {cert.gap:.2e}")
    raise SolverError(
        f"clarabel did not solve {what} to a certified optimum (last status {word!r}, {detail}, tol={tol:g}) "
        f"after {len(SCHEDULE) - 1} re-solves with tighter tolerances and shorter steps. Loosen tol, rescale "
        f"the problem, or raise max_iter.{hint}", solver="clarabel",
        status=_failure_status(status, cert), reason=word)


def _failure_status(last: Status, cert: Certificate | None) -> Status:
    """The status of a conic solve that returned nothing: Clarabel's own verdict where it was not
    optimal (``MAX_ITER``, ``NUMERICAL``), else the certificate's (``CERTIFICATE_FAILED``)."""
    if last != Status.OPTIMAL or cert is None:
        return last if last != Status.OPTIMAL else Status.NUMERICAL
    return cert.status if cert.status != Status.OPTIMAL else Status.NUMERICAL
