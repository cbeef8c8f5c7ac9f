"""The primal (value) LP and the dual (occupancy-measure) LP of an MDP (thesis eqs. 3.8 and 3.12).

Dual LP (3.12, with the flow polytope of 3.11 or its SSP form)::

    maximise  sum_{s,a} mu(s, a) R(s, a)   s.t.  mu in K   (mu >= 0, flow constraints)

Primal LP (3.8). The thesis prints "maximise" with ``>=`` constraints, which is unbounded; the LP
whose optimum is ``V*`` *minimises*::

    minimise  b' V   s.t.  V(s) >= R(s, a) + gamma sum_s' P(s'|s, a) V(s')   for all (s, a)

with ``b = (1 - gamma) d0`` (discounted; the thesis's ``(1 - gamma) R`` scaling moved into ``b``, so ``V``
is the unnormalised value) or ``b = d0`` over transient states (SSP, ``V = 0`` on terminal states).
Both LPs have the same optimal objective (strong duality): ``(1 - gamma) d0 . V*`` (discounted) or
``d0 . V*`` (SSP). The dual variables of one LP are the solution of the other, so every result carries
``V`` and ``mu`` together with the certificate.

Backends: any of :func:`safeopt.solvers.available_backends`, or ``"structured"``: policy iteration
(exact sparse solves) produces ``V*`` and ``mu* = occupancy(pi*)``, which are then checked as a
primal-dual pair of this very LP by the same certificate as every other backend (primal and dual
feasibility, duality gap). It exploits the MDP structure and scales to 10^5 states.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from safeopt.errors import InfeasibleError, ModelError, SolverError
from safeopt.mdp.model import MDP
from safeopt.mdp.occupancy import FlowPolytope, flow_constraints, occupancy
from safeopt.mdp.planning import greedy_policy, policy_iteration
from safeopt.mdp.properness import check_every_policy_proper, check_termination_reachable
from safeopt.solvers import DEFAULT_TOL, LinearProgram, LPSolution, solve_lp, verified_solution

__all__ = ["MDPLPResult", "dual_lp", "primal_lp", "solve_dual_lp", "solve_primal_lp"]

STRUCTURED = "structured"
#: backends whose variables must be bounded below: they solve the primal LP through the dual LP
BOUNDED_BACKENDS = ("ipm",)


@dataclass(frozen=True, eq=False)
class MDPLPResult:
    """Solution of the primal or dual planning LP.

    Attributes
    ----------
    V:
        ``(S,)`` optimal values (unnormalised; 0 on SSP terminal states), from the primal variables or
        the dual prices.
    mu:
        ``(S, A)`` optimal occupancy measure (discounted: sums to 1; SSP: expected visits).
    policy:
        ``(S,)`` deterministic policy greedy for ``V`` (on states that ``mu`` visits it is an argmax of
        ``mu``, Theorem 3.1.2).
    objective:
        The LP optimum: ``sum mu * R`` = ``(1 - gamma) d0 . V`` (discounted) or ``d0 . V`` (SSP).
    solution:
        The verified :class:`~safeopt.solvers.LPSolution` of the LP actually solved (its certificate).
    which:
        ``"primal"`` or ``"dual"``.
    """

    V: np.ndarray
    mu: np.ndarray
    policy: np.ndarray
    objective: float
    solution: LPSolution
    which: str

    def certificate(self) -> dict:
        return {"lp": self.which, **self.solution.certificate()}


def dual_lp(mdp: MDP, flow: FlowPolytope | None = None) -> LinearProgram:
    """The dual LP (3.12) as ``min -R . mu`` over the flow polytope; variables ``flow.pairs``."""
    F = flow_constraints(mdp) if flow is None else flow
    return LinearProgram(c=-mdp.R.ravel()[F.pairs], A_eq=F.A_eq, b_eq=F.b_eq, lb=0.0)


def primal_lp(mdp: MDP, flow: FlowPolytope | None = None) -> LinearProgram:
    """The primal LP (3.8, as a minimisation); variables ``V`` over ``flow.states``, free.

    Its constraint matrix is ``-A_eq'`` of the flow polytope: row ``(s, a)`` reads
    ``-(V(s) - gamma P(.|s, a) . V) <= -R(s, a)``.
    """
    F = flow_constraints(mdp) if flow is None else flow
    return LinearProgram(c=F.b_eq, A_ub=-F.A_eq.T.tocsr(), b_ub=-mdp.R.ravel()[F.pairs], lb=-np.inf)


def _diagnose_infeasible(mdp: MDP, exc: SolverError, which: str) -> InfeasibleError:
    """Turn a backend's infeasible/unbounded verdict into a reason stated in MDP terms."""
    reason = str(exc)
    if mdp.is_episodic:
        try:
            check_termination_reachable(mdp)
        except ModelError as me:
            reason = f"{me} The flow polytope is empty, so the dual LP is infeasible."
        else:
            try:
                check_every_policy_proper(mdp)
            except ModelError as me:
                reason = (f"{me} Under such an improper policy with nonnegative reward the value is "
                          "unbounded above, so the dual LP is unbounded and the primal LP infeasible. "
                          "Make transient rewards strictly negative.")
    return InfeasibleError(f"{which} LP of {mdp!r}: {reason}", solver=exc.solver, status=exc.status)


def _scale(b: np.ndarray) -> float:
    """Factor that brings the right-hand side ``(1 - gamma) d0`` to max 1 (tiny rhs hurt IPMs)."""
    m = float(np.max(np.abs(b), initial=0.0))
    return m if m > 0 else 1.0


def _structured(mdp: MDP, lp: LinearProgram, F: FlowPolytope, which: str, tol: float) -> LPSolution:
    t0 = time.perf_counter()
    pi_res = policy_iteration(mdp)
    mu = occupancy(mdp, pi_res.policy)
    V = pi_res.V
    x_mu, y_V = F.from_full(mu), V[F.states]
    wall = time.perf_counter() - t0
    status = f"policy iteration converged in {pi_res.iterations} improvements"
    if which == "dual":
        return verified_solution(lp, x_mu, y_V, np.zeros(0), status=status, solver=STRUCTURED, wall_time=wall,
                                 iterations=pi_res.iterations, tol=tol)
    return verified_solution(lp, y_V, np.zeros(0), x_mu, status=status, solver=STRUCTURED, wall_time=wall,
                             iterations=pi_res.iterations, tol=tol)


def _solve(mdp: MDP, which: str, backend: str, tol: float, options: dict) -> MDPLPResult:
    F = flow_constraints(mdp)
    lp = dual_lp(mdp, F) if which == "dual" else primal_lp(mdp, F)
    if backend == STRUCTURED:
        sol = _structured(mdp, lp, F, which, tol)
    else:
        k = _scale(F.b_eq)
        # Solve with the right-hand side scaled to max 1 (x -> x / k for the dual LP, the objective
        # -> c / k for the primal), then certify the unscaled answer on the original LP. A backend that
        # needs bounded-below variables ("ipm") solves the primal LP through its dual: the pair
        # (V, mu) is the same, only the roles of the variables and the multipliers swap.
        solve_as = "dual" if backend in BOUNDED_BACKENDS else which
        if solve_as == "dual":
            scaled = LinearProgram(c=-mdp.R.ravel()[F.pairs], A_eq=F.A_eq, b_eq=F.b_eq / k, lb=0.0)
        else:
            scaled = LinearProgram(c=lp.c / k, A_ub=lp.A_ub, b_ub=lp.b_ub, lb=-np.inf)
        try:
            s = solve_lp(scaled, backend=backend, tol=tol, **options)
        except InfeasibleError as exc:
            raise _diagnose_infeasible(mdp, exc, which) from exc
        if solve_as == "dual":
            mu_vec, V_vec = s.x * k, s.y_eq
        else:
            V_vec, mu_vec = s.x, s.y_ub * k
        if which == "dual":
            x, y_eq, y_ub = mu_vec, V_vec, np.zeros(0)
        else:
            x, y_eq, y_ub = V_vec, np.zeros(0), mu_vec
        sol = verified_solution(lp, x, y_eq, y_ub, status=s.status, solver=s.solver, wall_time=s.wall_time,
                                iterations=s.iterations, tol=tol)
    if which == "dual":
        mu_vec, V_vec = sol.x, sol.y_eq
    else:
        V_vec, mu_vec = sol.x, sol.y_ub
    mu = F.to_full(np.maximum(mu_vec, 0.0))
    V = np.zeros(mdp.n_states)
    V[F.states] = V_vec
    policy = greedy_policy(mdp, V)
    objective = float((mu * mdp.R).sum()) if which == "dual" else float(F.b_eq @ V_vec)
    return MDPLPResult(V, mu, policy, objective, sol, which)


def solve_dual_lp(mdp: MDP, *, backend: str = "clarabel", tol: float = DEFAULT_TOL, **options) -> MDPLPResult:
    """Solve the occupancy-measure LP (thesis eq. 3.12), discounted or SSP, with a verified certificate.

    ``backend``: ``"structured"`` or any LP backend of :mod:`safeopt.solvers` (``options`` go to it).
    Raises :class:`InfeasibleError` with the reason in MDP terms (for an SSP: which states have no
    proper policy, or which can loop forever with nonnegative reward), :class:`SolverError` otherwise.
    """
    return _solve(mdp, "dual", backend, tol, options)


def solve_primal_lp(mdp: MDP, *, backend: str = "clarabel", tol: float = DEFAULT_TOL, **options) -> MDPLPResult:
    """Solve the value LP (thesis eq. 3.8, as a minimisation) with a verified certificate.

    Same backends and errors as :func:`solve_dual_lp`; ``mu`` is read from the LP's dual variables.
    """
    return _solve(mdp, "primal", backend, tol, options)
