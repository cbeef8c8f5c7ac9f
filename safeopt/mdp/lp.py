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
import warnings
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from safeopt.errors import InfeasibleError, ModelError, SolverError
from safeopt.mdp.model import MDP, require_mdp
from safeopt.mdp.occupancy import FlowPolytope, flow_constraints
from safeopt.mdp.planning import (
    PolicySystem,
    _ssp_bound,
    bellman_residual,
    greedy_policy,
    policy_system,
    q_values,
    solved_policy_iteration,
)
from safeopt.mdp.properness import (
    _list,
    check_ssp_assumptions,
    improper_states,
)
from safeopt.solvers import DEFAULT_TOL, LinearProgram, LPSolution, rhs_scale, solve_lp, verified_solution
from safeopt.solvers.certification import check_tol
from safeopt.solvers.ipm_backend import default_threads
from safeopt.solvers.status import Status

__all__ = ["MDPLPResult", "dual_lp", "primal_lp", "solve_dual_lp", "solve_flow_lp_structured", "solve_primal_lp"]

STRUCTURED = "structured"
#: the structured backend stops policy iteration at a Bellman residual of ``1e-8 (1 + ||R||)``
#: (:func:`~safeopt.mdp.planning.solved_policy_iteration`): a dual residual of about 5e-9, below the
#: certificate's 1e-7, where near-ties would otherwise cost many more iterations for no measurable gain (at
#: ``1e-9`` the least-length problem at N = 500 never got there: 128 iterations chasing round-off)
_STOP_RTOL = 1e-8
#: backends whose variables must be bounded below: they solve the primal LP through the dual LP
BOUNDED_BACKENDS = ("ipm",)


@dataclass(frozen=True, eq=False, repr=False)
class MDPLPResult:
    """Solution of the primal or dual planning LP, optimal on every state.

    The backend solves the LP with a state weight ``w = (d0 + uniform) / 2`` that is strictly positive on
    every (transient) state, in place of ``d0``: with ``d0`` alone the values of states that ``d0`` never
    reaches are not determined by the LP (any dual prices above ``V*`` there are optimal), while with
    ``w > 0`` the LP's unique value vector is ``V*`` on every state. The weighted LP's certificate is
    ``weighted``. The greedy policy of ``V`` is evaluated exactly on every state (and repaired by policy
    iteration if a step improves it), and ``(mu, V)``, with ``mu`` the exact occupancy of that policy from
    ``d0``, is certified as an optimal primal-dual pair of the LP with ``d0`` (``solution``).

    Attributes
    ----------
    V:
        ``(S,)`` optimal values on every state (unnormalised; 0 on SSP terminal states): the primal
        variables or dual prices of the weighted LP.
    Q:
        ``(S, A)`` ``R + gamma P V`` (:func:`~safeopt.mdp.planning.q_values` of ``V``).
    mu:
        ``(S, A)`` optimal occupancy measure from ``d0`` (discounted: sums to 1; SSP: expected visits): the
        exact occupancy of ``policy``.
    policy:
        ``(S,)`` deterministic optimal policy: greedy for ``V`` (ties to the lowest action), then repaired
        by policy iteration if that improves it on some state (``repairs`` steps).
    policy_value:
        ``(S,)`` the exact value of ``policy`` on every state (a sparse solve), a lower bound on ``V*``.
    bound:
        Certified bound on ``||V - V*||_inf`` over every state: ``||T V - V|| / (1 - gamma)`` (discounted);
        ``||V - V^pi|| + ||V^pi - V*||`` with the bound of :func:`~safeopt.mdp.planning.value_iteration`
        on the second term (SSP; ``inf`` unless transient rewards are strictly negative).
    objective:
        The LP optimum: ``sum mu * R`` = ``(1 - gamma) d0 . V`` (discounted) or ``d0 . V`` (SSP).
    solution:
        The verified :class:`~safeopt.solvers.LPSolution` of the LP with ``d0`` (its certificate).
    weighted:
        The verified solution of the weighted LP that the backend solved (its variables unscaled to the
        LP with right-hand side ``weight``).
    weight:
        ``(m,)`` the strictly positive right-hand side of the weighted LP (one entry per row of the flow
        polytope, the scaling of ``b = (1 - gamma) d0`` or ``d0``).
    which:
        ``"primal"`` or ``"dual"``.
    repairs:
        Policy-iteration steps that changed the greedy policy (0 when the LP's values were accurate).
    """

    V: np.ndarray
    Q: np.ndarray
    mu: np.ndarray
    policy: np.ndarray
    policy_value: np.ndarray
    bound: float
    objective: float
    solution: LPSolution
    weighted: LPSolution
    weight: np.ndarray
    which: str
    repairs: int = 0

    @property
    def certificate(self):
        """The :class:`~safeopt.solvers.certification.Certificate` of :attr:`solution` (the LP with ``d0``)."""
        return self.solution.certificate

    def to_dict(self) -> dict:
        """The certificate as a dict (output). ``objective`` is :attr:`objective` (the LP optimum, same
        sign); ``program_objective`` is ``c'x`` of the minimisation program the backend solved (for the
        dual LP, ``-sum mu * R``)."""
        cert = self.solution.to_dict()
        return {"lp": self.which, **cert, "objective": self.objective, "program_objective": cert["objective"],
                "bound": self.bound, "repairs": self.repairs, "weighted": self.weighted.to_dict()}

    def __repr__(self) -> str:
        from safeopt.summary import summary_repr

        return summary_repr(self)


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


def _diagnose_infeasible(mdp: MDP, exc: InfeasibleError, which: str) -> SolverError:
    """A backend's infeasible/unbounded verdict on a planning LP, judged. The SSP assumptions were
    checked on the graph before solving (:func:`~safeopt.mdp.properness.check_ssp_assumptions`), and a
    discounted LP always has an optimum, so the LP has one: the verdict is a numerical failure."""
    why = ("the SSP assumptions hold (checked on the transition graph), so a proper policy exists and every "
           "improper one has value -inf" if mdp.is_episodic else "a discounted MDP's LP is always feasible and bounded")
    return SolverError(
        f"{which} LP of {mdp!r}: {exc.solver} reported it infeasible or unbounded (status {exc.reason}), which is "
        f"false: {why}, so the LP has an optimum. This is a numerical failure of the backend; try another "
        "backend (or 'structured').", solver=exc.solver, status=Status.NUMERICAL, reason=exc.reason)


def _weight(F: FlowPolytope, gamma: float) -> np.ndarray:
    """The weighted right-hand side ``(1 - gamma) w`` or ``w``, ``w = (d0 / sum d0 + 1 / m) / 2`` over the
    ``m`` rows: strictly positive on every row, so the LP's values are ``V*`` on every state."""
    m = F.b_eq.size
    b = F.b_eq / max(float(F.b_eq.sum()), 1e-300)
    return (1.0 if gamma == 1.0 else 1.0 - gamma) * 0.5 * (b + 1.0 / m)


def _with_rhs(lp: LinearProgram, which: str, b: np.ndarray) -> LinearProgram:
    """``lp`` with the flow right-hand side ``b`` (dual LP) or the objective ``b`` (primal LP)."""
    if which == "dual":
        return LinearProgram(c=lp.c, A_eq=lp.A_eq, b_eq=b, lb=0.0)
    return LinearProgram(c=b, A_ub=lp.A_ub, b_ub=lp.b_ub, lb=-np.inf)


def _pair(which: str, V: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x, y_eq, y_ub)`` of the primal-dual pair ``(V, mu)`` in the variables of the ``which`` LP."""
    return (mu, V, np.zeros(0)) if which == "dual" else (V, np.zeros(0), mu)


def _structured(mdp: MDP, lp: LinearProgram, F: FlowPolytope, which: str,
                tol: float) -> tuple[LPSolution, PolicySystem]:
    """Policy iteration (exact on every state) and the occupancy under the weighted initial distribution
    (the transposed solve with the last policy's factor), certified on the weighted LP ``lp``; returns the
    solution and the final policy's :class:`~safeopt.mdp.planning.PolicySystem`."""
    t0 = time.perf_counter()
    with threadpool_limits(limits=default_threads(), user_api="blas"):  # as the ipm: no spinning second thread
        pi_res, system = solved_policy_iteration(mdp, stop_rtol=_STOP_RTOL)
    w0 = np.zeros(mdp.n_states)
    w0[F.states] = lp.b_eq if which == "dual" else lp.c
    mu_w = _measure(system, system.visits(w0), mdp.n_actions)
    wall = time.perf_counter() - t0
    reason = f"policy iteration converged in {pi_res.iterations} improvements"
    sol = verified_solution(lp, *_pair(which, pi_res.V[F.states], F.from_full(mu_w)), reason=reason,
                            solver=STRUCTURED, wall_time=wall, iterations=pi_res.iterations, tol=tol)
    return sol, system


def _measure(system: PolicySystem, rho: np.ndarray, n_actions: int) -> np.ndarray:
    """``(S, A)`` the measure ``rho(s)`` on the action ``system.policy[s]`` of each state."""
    mu = np.zeros((rho.size, n_actions))
    mu[np.arange(rho.size), system.policy] = rho
    return mu


def _occupancy(mdp: MDP, system: PolicySystem) -> np.ndarray:
    """The exact occupancy ``(S, A)`` from ``d0`` of ``system.policy`` by the transposed solve with its
    factor, negative round-off clipped with a warning (as :func:`~safeopt.mdp.occupancy.occupancy`)."""
    rho = system.visits(mdp.d0 if mdp.is_episodic else (1.0 - mdp.gamma) * mdp.d0)
    if np.any(rho < 0):
        warnings.warn(f"occupancy: the flow solve returned {int((rho < 0).sum())} negative state occupancies "
                      f"(the most negative {float(rho.min()):.3g}); they were clipped to 0.", RuntimeWarning,
                      stacklevel=3)
        rho = np.maximum(rho, 0.0)
    return _measure(system, rho, mdp.n_actions)


def solve_flow_lp_structured(mdp: MDP, lp: LinearProgram, *, flow: FlowPolytope | None = None,
                             tol: float = DEFAULT_TOL) -> LPSolution:
    """A certified optimum of ``lp = min c . mu  s.t.  F mu = b, mu >= 0`` over the flow polytope ``F`` of
    ``mdp`` (its variables ``flow.pairs``), by policy iteration on the reward ``-c``: the backend
    ``"structured"`` for any cost ``c`` ``(n,)`` and start weight ``b >= 0`` ``(m,)``, not only the planning LP.

    The MDP with reward ``-c`` (0 on terminal states) must meet the SSP assumptions (checked; with ``c > 0``,
    as the imitation LPs' episode length ``c = 1``, they reduce to a proper policy existing). Policy iteration
    gives ``V*`` on every state, the LP's dual, and the final policy's visits from ``b`` (one transposed solve
    with its factor), the primal; the pair is certified on ``lp`` like any backend's answer. The duals are an
    optimal dual of ``lp`` whatever ``b``, so complementary slackness with them describes the whole optimal
    face (:func:`safeopt.imitation.occupancy_lp.optimal_face`). Raises :class:`ModelError` when the
    assumptions fail and :class:`SolverError` when the certificate does.
    """
    F = flow_constraints(mdp) if flow is None else flow
    if lp.m_ub or lp.n != F.pairs.size or lp.m_eq != F.states.size or np.any(lp.lb != 0) or \
            np.any(np.isfinite(lp.ub)) or np.any(lp.b_eq < 0):
        raise ModelError("solve_flow_lp_structured needs min c . mu over the flow polytope of the MDP: one "
                         "variable per pair of flow.pairs, mu >= 0, no other row, a nonnegative right-hand side.")
    R = np.zeros(mdp.n_states * mdp.n_actions)
    R[F.pairs] = -lp.c
    cost_mdp = mdp.with_rewards(R.reshape(mdp.n_states, mdp.n_actions))  # PI checks its SSP assumptions
    return _structured(cost_mdp, lp, F, "dual", check_tol(tol))[0]


def _backend(mdp: MDP, lp_w: LinearProgram, F: FlowPolytope, which: str, backend: str, tol: float,
             options: dict) -> LPSolution:
    """Solve the weighted LP ``lp_w`` on ``backend`` with its right-hand side scaled to max 1
    (:func:`safeopt.solvers.rhs_scale`), then certify the unscaled answer on ``lp_w``. A backend that
    needs bounded-below variables (``"ipm"``, when named) solves the primal LP through its dual: the
    pair ``(V, mu)`` is the same, only the roles of the variables and the multipliers swap."""
    b = lp_w.b_eq if which == "dual" else lp_w.c
    k = rhs_scale(b)
    solve_as = "dual" if backend in BOUNDED_BACKENDS else which
    scaled = _with_rhs(dual_lp(mdp, F) if solve_as == "dual" else primal_lp(mdp, F), solve_as, b / k)
    s = solve_lp(scaled, backend=backend, tol=tol, verdict=lambda lp, exc: _diagnose_infeasible(mdp, exc, which),
                 **options)  # a verdict is judged, never believed: the assumptions were checked up front
    mu_vec, V_vec = (s.x * k, s.y_eq) if solve_as == "dual" else (s.y_ub * k, s.x)
    return verified_solution(lp_w, *_pair(which, V_vec, mu_vec), reason=s.certificate.reason, solver=s.solver,
                             wall_time=s.wall_time, iterations=s.iterations, tol=tol)


def _value_bound(mdp: MDP, V: np.ndarray, V_pi: np.ndarray) -> float:
    """Certified ``||V - V*||_inf`` (see :class:`MDPLPResult`)."""
    if not mdp.is_episodic:
        return bellman_residual(mdp, V) / (1.0 - mdp.gamma)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # bound = inf is the documented answer without negative rewards
        b_pi, _ = _ssp_bound(mdp, V_pi)
    return float(np.max(np.abs(V - V_pi))) + b_pi


def _solve(mdp: MDP, which: str, backend: str, tol: float, options: dict) -> MDPLPResult:
    require_mdp(mdp, f"solve_{which}_lp")
    tol = check_tol(tol)
    if backend == STRUCTURED and options:
        raise ModelError(f"backend 'structured' takes no options; got {', '.join(sorted(options))}.")
    check_ssp_assumptions(mdp)
    F = flow_constraints(mdp)
    lp = dual_lp(mdp, F) if which == "dual" else primal_lp(mdp, F)
    weight = _weight(F, mdp.gamma)
    lp_w = _with_rhs(lp, which, weight)
    system = None
    if backend == STRUCTURED:
        weighted, system = _structured(mdp, lp_w, F, which, tol)
    else:
        weighted = _backend(mdp, lp_w, F, which, backend, tol, options)
    V = np.zeros(mdp.n_states)
    V[F.states] = weighted.y_eq if which == "dual" else weighted.x
    system, repairs = _repaired_greedy(mdp, V, system)
    policy, V_pi = system.policy, system.values()
    mu = _occupancy(mdp, system)
    sol = verified_solution(lp, *_pair(which, V[F.states], F.from_full(mu)),
                            reason=f"{weighted.certificate.reason}; greedy policy evaluated on every state",
                            solver=weighted.solver, wall_time=weighted.wall_time, iterations=weighted.iterations,
                            tol=tol)
    objective = float((mu * mdp.R).sum()) if which == "dual" else float(F.b_eq @ V[F.states])
    return MDPLPResult(V, q_values(mdp, V), mu, policy, V_pi, _value_bound(mdp, V, V_pi), objective, sol,
                       weighted, weight, which, repairs)


def _repaired_greedy(mdp: MDP, V: np.ndarray, system: PolicySystem | None = None) -> tuple[PolicySystem, int]:
    """The greedy policy of ``V`` as a :class:`~safeopt.mdp.planning.PolicySystem` (its exact value on every
    state and its occupancy from one factor) and the policy-iteration steps needed to make it optimal (0
    when ``V`` is accurate). ``system``: the structured backend's final policy, reused when the greedy
    policy is that policy (the usual case: the same factor then serves every solve)."""
    policy = greedy_policy(mdp, V)
    if system is None or not np.array_equal(policy, system.policy):
        if mdp.is_episodic and improper_states(mdp, policy).size:
            raise SolverError(
                f"the LP's values are not V*: their greedy policy is improper from state(s) "
                f"{_list(improper_states(mdp, policy))}, which cannot be optimal under the SSP assumptions. "
                "Try another backend or a tighter tol.", solver="planning LP", status=Status.NUMERICAL,
                reason="improper greedy policy")
        system = policy_system(mdp, policy)
    if np.array_equal(greedy_policy(mdp, system.values(), current=policy), policy):
        return system, 0
    res, system = solved_policy_iteration(mdp, initial_policy=policy)
    return system, res.iterations - 1


def solve_dual_lp(mdp: MDP, *, backend: str = "auto", tol: float = DEFAULT_TOL, **options) -> MDPLPResult:
    """Solve the occupancy-measure LP (thesis eq. 3.12), discounted or SSP, with a verified certificate.

    ``backend``: ``"auto"`` (the default everywhere in safeopt, :func:`safeopt.solvers.choose_backend`:
    ``"ipm"`` for the dual LP from 2,000 state-action pairs on, Clarabel for the primal LP, whose values are
    free variables), ``"structured"`` or any LP backend of :mod:`safeopt.solvers` (``options`` go to it).
    Raises :class:`InfeasibleError` with the reason in MDP terms (for an SSP: which states have no
    proper policy, or which can loop forever with nonnegative reward), :class:`SolverError` otherwise.
    """
    return _solve(mdp, "dual", backend, tol, options)


def solve_primal_lp(mdp: MDP, *, backend: str = "auto", tol: float = DEFAULT_TOL, **options) -> MDPLPResult:
    """Solve the value LP (thesis eq. 3.8, as a minimisation) with a verified certificate.

    Same backends and errors as :func:`solve_dual_lp`; ``mu`` is read from the LP's dual variables.
    """
    return _solve(mdp, "primal", backend, tol, options)
