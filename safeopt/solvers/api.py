"""One entry point for every LP backend: :func:`solve_lp` returns a verified :class:`LPSolution`.

Choosing a backend. ``backend="auto"`` (:data:`DEFAULT_BACKEND`, the default of every safeopt function
that solves an LP) applies one rule, :func:`choose_backend`: safeopt's normal-equation interior-point
method (``"ipm"``) for LPs in the standard form it is built for, Clarabel for everything else, and Clarabel
again if ``"ipm"`` fails. The answer is certified once, here (:func:`safeopt.solvers.certification.verified_solution`),
whoever produced it; a backend's infeasible or unbounded verdict becomes an
:class:`~safeopt.errors.InfeasibleError` here, in one place, worded with the caller's ``what`` and ``hint``
and judged by the caller's ``verdict`` when given.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from safeopt.errors import InfeasibleError, ModelError, SafeoptError, SolverError
from safeopt.solvers import clarabel_backend, cvxpy_backend, highs_backend, ipm_backend
from safeopt.solvers.backend_answer import BackendAnswer
from safeopt.solvers.certification import DEFAULT_TOL, check_tol, verified_solution
from safeopt.solvers.lp import LinearProgram, LPSolution
from safeopt.solvers.status import Status

__all__ = ["solve_lp", "choose_backend", "available_backends", "BACKENDS", "DEFAULT_BACKEND", "DEFAULT_TOL",
           "AUTO_IPM_MIN_VARIABLES"]


def _highs_ds(lp, *, tol, **opts):
    return highs_backend.solve(lp, tol=tol, method="highs-ds", **opts)


#: name -> (solve function, availability check, install hint)
BACKENDS: dict[str, tuple[Callable[..., BackendAnswer], Callable[[], bool], str]] = {
    "clarabel": (clarabel_backend.solve, clarabel_backend.available, "pip install clarabel"),
    "highs": (highs_backend.solve, highs_backend.available, "pip install scipy"),
    "highs-ds": (_highs_ds, highs_backend.available, "pip install scipy"),
    "cvxpy": (cvxpy_backend.solve, cvxpy_backend.available, "pip install cvxpy"),
    "ipm": (ipm_backend.solve, lambda: True, "built in"),
}


def available_backends() -> list[str]:
    """Names of the LP backends whose packages import on this machine.

    A Ctrl-C while the packages are imported is held back and raised once the probe is done: raised
    inside an extension's initialisation it would come out as an ``ImportError`` (pybind11 turns it into
    one; highspy, imported by cvxpy, does this), which the probes, and cvxpy's own, take for "not
    installed", so the Ctrl-C would be lost and the run would go on.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return [name for name, (_, ok, _) in BACKENDS.items() if ok()]
    pressed = []
    signal.signal(signal.SIGINT, lambda signum, frame: pressed.append(signum))
    try:
        names = [name for name, (_, ok, _) in BACKENDS.items() if ok()]
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if pressed:
        raise KeyboardInterrupt
    return names


#: The default ``backend`` of every safeopt function that solves an LP: the rule of :func:`choose_backend`.
DEFAULT_BACKEND = "auto"

#: ``"auto"`` hands an LP to ``"ipm"`` only from this many variables on. Measured (``benchmarks/lp_auto.py``,
#: CPU time per certified solve of gridworld flow LPs, both backends in the same run, under load): ipm /
#: Clarabel 3.4-4.5 at 15-120 variables, 1.6 at 715, 1.04 at 1,995, 0.67 at 4,495 and 0.58 at 10,120; the
#: l1 imitation LP with 16 features gave 2.9 (125 pairs), 2.0 (500) and 0.94 (2,000).
AUTO_IPM_MIN_VARIABLES = 2000


def choose_backend(lp: LinearProgram, options: dict | None = None) -> str:
    """The backend ``"auto"`` runs first on ``lp``: one rule, by structure and size.

    ``"ipm"`` when ``lp`` is in the standard form the normal-equation method is built for (every
    variable has a finite lower bound below its upper bound, and there are equality rows, as in the
    flow polytope of every occupancy LP) and has at least :data:`AUTO_IPM_MIN_VARIABLES` variables, and no
    ``options`` are given (options under ``"auto"`` are Clarabel settings); ``"clarabel"`` otherwise.
    :func:`solve_lp` falls back to Clarabel when ``"ipm"`` fails (it cannot prove infeasibility); the
    certificate's ``backend`` names the backend that produced the answer.
    """
    standard = lp.m_eq > 0 and bool(np.all(np.isfinite(lp.lb))) and bool(np.all(lp.lb < lp.ub))
    return "ipm" if standard and lp.n >= AUTO_IPM_MIN_VARIABLES and not options else "clarabel"


Verdict = Callable[[LinearProgram, InfeasibleError], SafeoptError]


def solve_lp(lp: LinearProgram, *, backend: str = DEFAULT_BACKEND, tol: float = DEFAULT_TOL, what: str = "",
             hint: str = "", verdict: Verdict | None = None, ipm_options: dict | None = None, **options) -> LPSolution:
    """Solve ``lp`` with ``backend`` and return it only if safeopt's own certificate verifies it.

    Parameters
    ----------
    backend:
        ``"auto"`` (the default, :data:`DEFAULT_BACKEND`: the rule of :func:`choose_backend`),
        ``"clarabel"`` (native API), ``"highs"`` (HiGHS interior point via scipy),
        ``"highs-ds"`` (HiGHS dual simplex), ``"cvxpy"`` (pass ``solver="CLARABEL"``, ``"ECOS"``, ...) or
        ``"ipm"`` (safeopt's normal-equation interior-point method, :mod:`safeopt.solvers.ipm_backend`:
        fast on flow polytopes; needs finite lower bounds and cannot prove infeasibility, so it raises
        :class:`SolverError` where the others raise :class:`InfeasibleError`).
    tol:
        Acceptance tolerance for the scaled primal residual, dual residual and duality gap
        (see :mod:`safeopt.solvers.certification`).
    what, hint:
        The LP's name and what the user should change; they word an infeasible/unbounded verdict.
    verdict:
        ``verdict(lp, error)`` returns the exception to raise for a backend's infeasible or unbounded
        verdict (for example one judged on the MDP's graph); default: the :class:`InfeasibleError` itself.
    ipm_options:
        Options for the ``"ipm"`` backend whenever it runs, named or chosen by ``"auto"`` (under ``"auto"``
        ``options`` are Clarabel's): a warm ``start``, ``inner_tol``, ``polish``, ...
        (:func:`safeopt.solvers.ipm_backend.solve`); the other backends ignore them. They change the
        path, never the acceptance: the answer is certified at ``tol`` as any other.
    options:
        Passed to the backend.

    Raises
    ------
    ModelError
        ``lp`` is not a :class:`LinearProgram`, ``tol`` is not a finite number ``> 0``, or the backend
        rejected an option.
    InfeasibleError
        The backend proved the program infeasible (or unbounded: its status says which), unless
        ``verdict`` judged otherwise.
    SolverError
        Any other non-optimal status, or an "optimal" answer whose recomputed certificate exceeds
        ``tol`` (the message gives the residuals, so a wrong answer is never returned silently).
    """
    if not isinstance(lp, LinearProgram):
        raise ModelError(f"solve_lp needs a safeopt.solvers.LinearProgram; got {type(lp).__name__}.")
    tol = check_tol(tol)
    with ipm_backend.pinned_blas():  # the certificate's products too (ipm_backend.pinned_blas)
        return _solve_lp(lp, backend, tol, what, hint, verdict, dict(ipm_options or {}), options)


def _solve_lp(lp, backend, tol, what, hint, verdict, warm, options) -> LPSolution:
    """:func:`solve_lp` after its arguments are checked."""
    if backend == DEFAULT_BACKEND and choose_backend(lp, options) == "ipm":
        try:
            return _solve_on("ipm", lp, tol, warm, what, hint, verdict)
        except InfeasibleError:
            raise
        except SolverError as exc:  # e.g. an infeasible LP, which only Clarabel can prove
            sol = _solve_on("clarabel", lp, tol, options, what, hint, verdict)
            why = f"auto: ipm stopped ({exc.reason or exc.status.value}), clarabel answered: {sol.certificate.reason}"
            return dataclasses.replace(sol, certificate=dataclasses.replace(sol.certificate, reason=why))
    if backend == "ipm":
        options = {**warm, **options}
    return _solve_on("clarabel" if backend == DEFAULT_BACKEND else backend, lp, tol, options, what, hint, verdict)


def _run(backend: str, lp: LinearProgram, tol: float, options: dict) -> tuple[BackendAnswer, float]:
    """The backend's uncertified answer and the seconds it took; its crashes as safeopt errors."""
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise SolverError(
            f"unknown LP backend {backend!r}; choose one of auto, {', '.join(BACKENDS)} "
            f"(installed: {', '.join(available_backends())}).",
            solver=str(backend), status=Status.UNSUPPORTED, reason="unknown backend",
        )
    fn, ok, hint = BACKENDS[backend]
    if not ok():
        raise SolverError(f"LP backend {backend!r} is not installed: {hint}.", solver=backend,
                          status=Status.UNSUPPORTED, reason="not installed")
    t0 = time.perf_counter()
    try:
        answer = fn(lp, tol=tol, **options)
    except SolverError:
        raise
    except TypeError as exc:  # an unknown or mistyped option (the backends' wording)
        raise ModelError(f"LP backend {backend!r} rejected its options {sorted(options)}: {exc}") from exc
    except Exception as exc:  # a backend crash becomes a SolverError, never a silent wrong answer
        raise SolverError(f"LP backend {backend!r} raised {type(exc).__name__}: {exc}", solver=backend,
                          status=Status.NUMERICAL, reason="exception") from exc
    return answer, time.perf_counter() - t0


def _solve_on(backend: str, lp: LinearProgram, tol: float, options: dict, what: str, hint: str,
              verdict: Verdict | None) -> LPSolution:
    """:func:`solve_lp` on one named backend: run, turn a verdict into an error, certify once."""
    raw, wall = _run(backend, lp, tol, options)
    name = backend if backend != "cvxpy" else f"cvxpy:{options.get('solver', 'CLARABEL').upper()}"
    prefix = f"{what}: " if what else ""
    if raw.status in (Status.INFEASIBLE, Status.UNBOUNDED):
        said = ("infeasible (status" if raw.status == Status.INFEASIBLE
                else "unbounded (its dual is infeasible; status")
        exc = InfeasibleError(f"{prefix}{name}: the LP is {said} {raw.reason})." + (f" {hint}" if hint else ""),
                              solver=name, status=raw.status, reason=raw.reason)
        raise (exc if verdict is None else verdict(lp, exc)) from None
    if raw.status != Status.OPTIMAL or raw.x is None:
        raise SolverError(
            f"{prefix}{name} did not reach an optimum (status {raw.reason}). Try another backend "
            f"({', '.join(b for b in available_backends() if b != backend)}) or rescale the problem.",
            solver=name, status=raw.status, reason=raw.reason,
        )
    return verified_solution(lp, raw.x, raw.y_eq, raw.y_ub, reason=raw.reason, solver=name, wall_time=wall,
                             iterations=raw.iterations, tol=tol)
