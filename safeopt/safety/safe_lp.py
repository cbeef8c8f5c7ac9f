"""``safe_imitation_lp``: the l1 imitation LP (thesis eqs. 4.9-4.10) with one more row for safety.

Beyond the thesis's switching policy: one convex program that imitates *and* certifies safety. Over the
SSP flow polytope ``K`` (``mu(s, a)`` = expected visits before termination, :mod:`safeopt.mdp.occupancy`)::

    minimise    || Phi^T (mu - mu_hat) ||_1                  (eq. 4.9, epigraph split: Phi^T (mu - mu_hat) = p - q)
    subject to  mu in K,  mu >= 0,  p, q >= 0
                d0(F) + sum_{s not in F, a} P(F | s, a) mu(s, a)  <=  delta        (expected entries into F)

The left side of the last row is the expected number of *entries* into ``F`` from ``d0`` (starting in
``F`` counts as an entry), linear in ``mu``. Since the number of entries is ``>= 1`` on the event "ever
enter ``F``", Markov's inequality gives ``P(ever enter F) <= E[entries] <= delta`` for the policy
``pi_mu(a|s) = mu(s,a) / sum_a' mu(s,a')`` extracted from any feasible ``mu`` (its true occupancy is
``<=`` ``mu`` state-wise, and the row's coefficients are nonnegative). ``count="visits"`` uses the
looser expected number of visits ``sum_{s in F, a} mu(s, a)`` instead (the natural first guess; visits
``>=`` entries). The row only bounds ``P(fail)`` from above, so ``delta`` can be infeasible for the LP
although a policy with ``P(fail) <= delta`` exists (``Pmin <= min E[entries]``); the error states the
smallest achievable value.

Ties (the l1 optimum's face can be large): a second LP minimises the expected episode length
``sum(mu)`` over the optimal face within ``face_tol`` (as in the imitation layer's ``"shortest"`` rule).
The constraint is tightened by ``margin`` so that solver tolerance cannot push the extracted policy
over ``delta``; its exact failure probability is then computed (:func:`safety_report`) and checked.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from safeopt.errors import InfeasibleError, ModelError, SolverError
from safeopt.imitation.empirical import check_occupancy
from safeopt.imitation.features import feature_matrix
from safeopt.imitation.occupancy_lp import certified_solve
from safeopt.mdp.model import MDP
from safeopt.mdp.occupancy import flow_constraints, policy_from_occupancy
from safeopt.safety.forbidden import check_delta, state_mask
from safeopt.safety.reach import reach_probability
from safeopt.safety.report import SafetyReport, safety_report
from safeopt.solvers import DEFAULT_TOL, LinearProgram, LPSolution, rhs_scale
from safeopt.solvers.status import Status

__all__ = ["SafeImitationResult", "safe_imitation_lp", "safety_row", "COUNTS"]

#: Which expected count the safety row constrains (``count=``): entries into the forbidden set, or visits.
COUNTS = ("entries", "visits")


@dataclass(frozen=True, eq=False)
class SafeImitationResult:
    """The solution of :func:`safe_imitation_lp` with its certificates (the LPs') and its safety report.

    Attributes
    ----------
    mu:
        ``(S, A)`` occupancy (expected visits) from the LP.
    policy:
        ``(S, A)`` the marginal policy of ``mu`` (eq. 3.13); unvisited states take the Pmin policy.
    objective:
        ``||Phi^T (mu - mu_hat)||_1`` at the optimum.
    safety_value:
        The constrained quantity (expected entries or visits from ``d0``) at ``mu``.
    min_achievable:
        The smallest value of that quantity over the flow polytope.
    delta, count:
        The threshold and which quantity was constrained (``"entries"`` or ``"visits"``).
    safety:
        :class:`~safeopt.safety.report.SafetyReport` of ``policy``: its exact failure
        probability from ``d0`` is ``<= delta`` (checked).
    solutions:
        The certified :class:`~safeopt.solvers.LPSolution` objects (minimum, main LP, tie-break).
    wall_time:
        Seconds for the whole call.
    """

    mu: np.ndarray
    policy: np.ndarray
    objective: float
    safety_value: float
    min_achievable: float
    delta: float
    count: str
    safety: SafetyReport
    solutions: tuple[LPSolution, ...]
    wall_time: float


def safety_row(mdp: MDP, forbidden, *, count: str = "entries") -> tuple[np.ndarray, float]:
    """Coefficients ``c`` ``(S, A)`` and constant ``c0`` with ``E[count from d0] = c0 + sum c * mu``.

    ``count="entries"``: ``c(s, a) = P(F | s, a)`` for ``s`` not in ``F`` (0 in ``F``), ``c0 = d0(F)``.
    ``count="visits"``: ``c(s, a) = 1`` for ``s`` in ``F``, ``c0 = 0``. ``mu`` is the SSP occupancy.
    """
    F = state_mask(mdp, forbidden)
    S, A = mdp.n_states, mdp.n_actions
    if count == "entries":
        c = np.asarray(mdp.P @ F.astype(float)).reshape(S, A) * (~F)[:, None]
        c0 = float(mdp.d0[F].sum())
    elif count == "visits":
        c = np.repeat(F.astype(float)[:, None], A, axis=1)
        c0 = 0.0
    else:
        raise ModelError(f"count must be one of {COUNTS}; got {count!r}.")
    c[mdp.terminal] = 0.0
    return c, c0


def _solve(lp: LinearProgram, *, backend: str, tol: float, what: str, mdp: MDP | None = None,
           **options) -> LPSolution:
    """:func:`safeopt.imitation.occupancy_lp.certified_solve` named for this LP; with ``mdp`` (an LP
    feasible whenever the flow polytope is nonempty) an infeasible verdict is judged on the graph."""
    return certified_solve(lp, backend=backend, tol=tol, what=f"safe_imitation_lp ({what})", hint="", mdp=mdp,
                           **options)


def safe_imitation_lp(
    mdp: MDP,
    mu_hat,
    phi,
    forbidden,
    delta,
    *,
    count: str = "entries",
    tie_break: str = "shortest",
    margin: float = 1e-6,
    face_tol: float = 1e-6,
    backend: str = "auto",
    tol: float = DEFAULT_TOL,
    **options,
) -> SafeImitationResult:
    """The l1 imitation LP with a certified failure bound (module docstring).

    Parameters
    ----------
    mdp:
        An episodic MDP (``gamma == 1``).
    mu_hat:
        ``(S, A)`` empirical occupancy in the SSP scaling (mean visit counts per episode, 0 on terminal
        states), e.g. from :func:`safeopt.imitation.empirical.empirical_occupancy`.
    phi:
        Features ``(S, A, k)`` or ``(S*A, k)`` (dense or sparse), or ``None`` for the identity
        (distribution matching, eq. 3.17).
    forbidden:
        Boolean mask ``(S,)`` or indices (nonempty, not terminal).
    delta:
        Bound in ``(0, 1]`` on the failure probability from ``d0``.
    count:
        ``"entries"`` (default, tighter) or ``"visits"``: which expected count is constrained.
    tie_break:
        ``"shortest"`` (second LP: shortest expected episode on the optimal face) or ``"none"``.
    margin:
        The row's right side is ``delta - margin * max(delta, 1e-3)``, absorbing solver tolerance.
    face_tol:
        Relative slack of the optimal l1 value allowed in the tie-break LP.
    backend, tol, options:
        Passed to :func:`safeopt.solvers.solve_lp` (default ``"auto"``, the default everywhere in safeopt,
        :func:`safeopt.solvers.choose_backend`); every solution's certificate is checked.

    Raises
    ------
    ModelError
        Bad input (discounted MDP, shapes, ``delta`` outside ``(0, 1]``, bad ``count``/``tie_break``).
    InfeasibleError
        If no occupancy meets ``delta``; the message states the smallest achievable value.
    SolverError
        If an LP is not certified optimal, or the extracted policy's exact failure probability
        exceeds ``delta`` (which the construction rules out up to solver tolerance).
    """
    t0 = time.perf_counter()
    F, delta = _checked_arguments(mdp, forbidden, delta, tie_break, margin)
    mu_hat = check_occupancy(mdp, mu_hat)
    S, A = mdp.n_states, mdp.n_actions
    Phi = sp.identity(S * A, format="csr") if phi is None else feature_matrix(mdp, phi)
    flow = flow_constraints(mdp)
    n = flow.n_variables
    scale = 1.0 / rhs_scale(flow.b_eq)  # d0 can be tiny: solve for mu * scale
    b_eq = flow.b_eq * scale
    c_full, c0 = safety_row(mdp, F, count=count)
    c_row = c_full.ravel()[flow.pairs]
    rhs = delta - float(margin) * max(delta, 1e-3) - c0

    # 1. the smallest achievable value of the safety quantity (an SSP with cost c_row, as an LP)
    sol_min, min_value = _minimum_safety_value(mdp, flow, b_eq, c_row, c0, rhs, scale, delta, count, margin,
                                               backend=backend, tol=tol, **options)

    # 2. the l1 imitation LP with the safety row; variables (x, p, q), Phi^T x - p + q = Phi^T mu_hat
    k = Phi.shape[1]
    PhiT = Phi[flow.pairs].T.tocsr()  # (k, n)
    target = PhiT @ (mu_hat.ravel()[flow.pairs] * scale)
    I_k = sp.identity(k, format="csr")
    A_eq = sp.bmat([[flow.A_eq, None, None], [PhiT, -I_k, I_k]], format="csr")
    beq = np.concatenate([b_eq, target])
    A_ub = sp.hstack([sp.csr_matrix(c_row[None, :]), sp.csr_matrix((1, 2 * k))], format="csr")
    cost = np.concatenate([np.zeros(n), np.ones(2 * k)])
    lp = LinearProgram(cost, A_eq=A_eq, b_eq=beq, A_ub=A_ub, b_ub=np.array([rhs * scale]))
    sol = _solve(lp, backend=backend, tol=tol, what="l1 imitation with the safety row", **options)
    sols = [sol_min, sol]
    x = sol.x
    if tie_break == "shortest":
        opt = sol.objective
        cap = opt + face_tol * max(abs(opt), 1.0)
        A_ub2 = sp.vstack([A_ub, sp.hstack([sp.csr_matrix((1, n)), sp.csr_matrix(np.ones((1, 2 * k)))])],
                          format="csr")
        lp2 = LinearProgram(np.concatenate([np.ones(n), np.zeros(2 * k)]), A_eq=A_eq, b_eq=beq,
                            A_ub=A_ub2, b_ub=np.array([rhs * scale, cap]))
        sol2 = _solve(lp2, backend=backend, tol=tol, what="tie-break: shortest episodes", **options)
        sols.append(sol2)
        x = sol2.x
    mu = flow.to_full(np.maximum(x[:n], 0.0) / scale)
    objective = float(np.abs(PhiT @ (mu.ravel()[flow.pairs] - mu_hat.ravel()[flow.pairs])).sum())
    safety_value = c0 + float(c_row @ mu.ravel()[flow.pairs])

    fill = reach_probability(mdp, F, mode="min").policy
    policy = policy_from_occupancy(mdp, mu, rule="marginal", fill=fill)
    cert = safety_report(mdp, policy, F)
    if cert.failure_from_d0 > delta + cert.bound:
        raise SolverError(
            f"safe_imitation_lp: the extracted policy fails with probability {cert.failure_from_d0:.6g} > "
            f"delta = {delta:g} (LP safety value {safety_value:.6g}); the LP solution is too inaccurate. "
            "Lower tol, raise margin, or try another backend.",
            solver=sol.solver,
            status=Status.CERTIFICATE_FAILED,
        )
    for arr in (mu, policy):
        arr.setflags(write=False)
    return SafeImitationResult(mu, policy, objective, safety_value, min_value, delta, count, cert,
                               tuple(sols), time.perf_counter() - t0)


def _minimum_safety_value(mdp: MDP, flow, b_eq, c_row, c0: float, rhs: float, scale: float, delta: float,
                          count: str, margin: float, *, backend: str, tol: float, **options):
    """Step 1 of :func:`safe_imitation_lp`: the smallest achievable expected count (``c0 + c_row . mu``)
    over the flow polytope, solved as an LP in the scaled variables ``mu * scale``. Returns the
    solution and the value; raises InfeasibleError (naming the value) when it exceeds ``rhs + c0``."""
    lp_min = LinearProgram(c_row, A_eq=flow.A_eq, b_eq=b_eq)
    sol_min = _solve(lp_min, backend=backend, tol=tol, what="minimum of the safety row", mdp=mdp, **options)
    min_value = c0 + max(sol_min.objective, 0.0) / scale
    if min_value > rhs + c0:
        raise InfeasibleError(
            f"no occupancy measure meets delta = {delta:g}: the smallest achievable expected number of "
            f"{count} into the forbidden set from d0 is {min_value:.6g} (the LP keeps a margin of "
            f"{float(margin) * max(delta, 1e-3):.2g}). Raise delta above {min_value:.6g}, or use "
            "count='entries' (tighter than 'visits') if you have not.",
            solver=sol_min.solver,
            status=Status.INFEASIBLE,
        )
    return sol_min, min_value


def _checked_arguments(mdp: MDP, forbidden, delta, tie_break: str, margin: float):
    """The forbidden mask ``(S,)`` and delta of :func:`safe_imitation_lp`, checked with its other
    arguments (an episodic MDP, a known tie-break, margin in [0, 1)); ModelError otherwise."""
    if not mdp.is_episodic:
        raise ModelError(
            "safe_imitation_lp needs an episodic MDP (gamma == 1, terminal states): its safety row counts "
            "expected entries into the forbidden set before termination."
        )
    F = state_mask(mdp, forbidden)
    delta = check_delta(delta, name="delta")
    if tie_break not in ("shortest", "none"):
        raise ModelError(f"tie_break must be 'shortest' or 'none'; got {tie_break!r}.")
    if not (0.0 <= float(margin) < 1.0):
        raise ModelError(f"margin must lie in [0, 1); got {margin}.")
    return F, delta
