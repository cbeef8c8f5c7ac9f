"""The episodic l1 minimax imitation LP (thesis eqs. 4.3-4.10) and distribution matching (eq. 3.17).

``imitate_l1`` solves

    min_{mu in K}  max_{||w||_inf <= 1}  w . Phi^T (mu - mu_hat)  =  min_{mu in K} ||Phi^T (mu - mu_hat)||_1

(the dual-norm identity eq. 4.8 turns the inner maximisation into the l1 norm, eq. 4.9), ``K`` the flow
polytope (eq. 4.10; discounted or SSP, :mod:`safeopt.mdp.occupancy`). The epigraph split is written in
equality form: with ``beta = Phi^T mu - Phi^T mu_hat = p - q``, ``p, q >= 0``,

    min 1'p + 1'q   s.t.   F mu = b,   Phi_K^T mu - p + q = Phi^T mu_hat,   mu, p, q >= 0,

``m + k`` equality rows and ``n + 2k`` variables, no inequality rows. ``distribution_matching`` is the
case ``Phi = I`` (eq. 3.17), which has a smaller special form: substituting ``mu = mu_hat + p - q`` with
``0 <= q <= mu_hat`` (a decrease can never exceed ``mu_hat``, which keeps ``mu >= 0`` without any
inequality row) gives

    min 1'p + 1'q   s.t.   F p - F q = b - F mu_hat,   p >= 0,   0 <= q <= mu_hat,

where ``q`` lives only on the support of ``mu_hat`` (a handful of pairs for a few demonstrations).

The optimal face. With few features the optimum is often 0 and the optimal face is large: policies on it
match the features but may differ wildly in value, and an interior-point solver returns a point near the
face's analytic centre, a simplex solver some vertex. safeopt resolves the tie by a second LP over the
face ``{objective <= optimum + slack}`` (``slack = face_tol * (1 + optimum + mean |rhs|)`` in scaled
units), chosen by ``tie_break``:

* ``"shortest"`` (SSP default): minimise the expected episode length ``sum(mu)``; it removes the nearly
  improper policies of long episodes, the failure mode seen on large gridworlds;
* ``"closest"`` (discounted default, where ``sum(mu) = 1``): minimise ``||mu - mu_hat||_1`` over the face,
  staying as near the demonstrated state-action distribution as the features allow;
* ``"none"``: return the first LP's point as the backend gives it (backend-dependent on a large face).

Shortest face first. With ``"shortest"`` and fewer features than flow rows, ``imitate_l1`` first tries
the two stages in the reverse order (:func:`_shortest_face_first`): the least-length face of the flow
polytope (a planning LP), then the l1 LP on that face, whose point is certified as an optimum of the
full l1 LP and whose length equals the least length. When the least-length face holds no l1 optimum
the two-stage path runs. Both give a point of the optimal face of least length (docs/imitation.md).
"""

from __future__ import annotations

import functools
import time

import numpy as np
import scipy.sparse as sp

from safeopt.errors import ModelError
from safeopt.imitation.empirical import demonstration_occupancy
from safeopt.imitation.features import feature_matrix
from safeopt.imitation.occupancy_lp import (
    certified_solve,
    check_tolerances,
    default_tie_break,
    extract_policy,
    face_slack,
    optimal_face,
    scaled_flow,
    solve_on_face,
)
from safeopt.imitation.results import L1Result
from safeopt.mdp.model import MDP
from safeopt.solvers import DEFAULT_TOL, LinearProgram

__all__ = ["imitate_l1", "distribution_matching", "inner_maximiser"]

_INFEASIBLE_HINT = (
    "Either the flow polytope is empty (safeopt.mdp.doomed_start_states names the states of d0 from which "
    "no policy terminates) or the backend failed numerically."
)


def _pinned(fn):
    """``fn`` run with the BLAS threads pinned (:func:`safeopt.solvers.ipm_backend.pinned_blas`): between its
    LPs it takes vector products of ``10^4`` to ``10^6`` entries (faces, certificates, the policy's
    evaluation), each of which would otherwise wake a spinning second OpenBLAS thread."""
    @functools.wraps(fn)
    def pinned(*args, **kwargs):
        from safeopt.solvers.ipm_backend import pinned_blas

        with pinned_blas():
            return fn(*args, **kwargs)
    return pinned


def inner_maximiser(beta, *, fallback=None, rtol: float = 1e-9) -> np.ndarray:
    """A maximiser ``w*`` of ``max_{||w||_inf <= 1} w . beta`` (eq. 4.8): ``sign(beta)``.

    Where ``|beta_i| <= rtol * max(1, ||beta||_inf)`` any ``w_i`` in ``[-1, 1]`` is optimal; the entry is then
    taken from ``fallback`` (clipped to ``[-1, 1]``; the LP's dual, a saddle-point adversary) or 0.
    """
    try:
        beta = np.asarray(beta, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"beta must be a numeric vector ({exc}).") from exc
    if beta.ndim != 1:
        raise ModelError(f"beta must be a vector of shape (k,); got shape {beta.shape}.")
    if not np.all(np.isfinite(beta)):
        raise ModelError("beta has NaN or infinite entries; the inner maximiser needs finite feature differences.")
    tiny = np.abs(beta) <= rtol * max(1.0, float(np.max(np.abs(beta), initial=0.0)))
    w = np.sign(beta)
    if fallback is None:
        w[tiny] = 0.0
    else:
        w[tiny] = np.clip(np.asarray(fallback, dtype=float)[tiny], -1.0, 1.0)
    return w


def _finish(mdp, *, method, mu, Phi, mu_hat, sol_first, sols, y_feat, tie_break, tie_obj, scale, t0):
    pi, ev, extraction_error = extract_policy(mdp, mu)
    beta = np.asarray(Phi.T @ (mu - mu_hat).ravel()).ravel()
    obj = float(np.abs(beta).sum())
    return L1Result(
        method=method,
        mu=mu,
        policy=pi,
        objective=obj,
        certificate=sols[-1].certificate,
        bound=obj,
        episode_length=ev.episode_length,
        wall_time=time.perf_counter() - t0,
        adversary=inner_maximiser(beta, fallback=y_feat),
        l1_optimum=float(sol_first.objective / scale),
        tie_break=tie_break,
        tie_break_objective=float(tie_obj),
        extraction_error=extraction_error,
        certificates=tuple(s.certificate for s in sols),
        scale=float(scale),
    )


def _least_length(mdp, plan: LinearProgram, fl, *, backend, tol, what, options):
    """The certified least-length LP ``plan`` (``min sum(mu)`` over the flow polytope): by policy iteration
    (:func:`safeopt.mdp.lp.solve_flow_lp_structured`, one sparse factor per improvement, exact duals on every
    state) under ``backend="auto"``, else (or if that fails) on ``backend``; ``None`` if no backend certifies it."""
    from safeopt.errors import SafeoptError, SolverError
    from safeopt.mdp.lp import solve_flow_lp_structured

    if backend == "auto" and not options:
        try:
            return solve_flow_lp_structured(mdp, plan, flow=fl.flow, tol=tol)
        except SafeoptError:
            pass
    try:
        return certified_solve(plan, backend=backend, tol=tol, what=what + " (least episode length)",
                               hint=_INFEASIBLE_HINT, **options)
    except SolverError:
        return None


def _shortest_face_first(mdp, lp1: LinearProgram, fl, *, backend, tol, tie_tol, face_tol, what, options):
    """The ``"shortest"`` tie-break in the reverse order, when it applies (module docstring).

    1. The planning LP ``min sum(mu)`` over the flow polytope gives the least expected episode length
       ``L*`` (certified dual bound) and its optimal face (the pairs that complementary slackness does not
       pin to 0, :func:`~safeopt.imitation.occupancy_lp.optimal_face`).
    2. The l1 LP ``lp1`` restricted to those pairs is solved; its point, scattered back, is certified as an
       optimum of the FULL ``lp1`` by :func:`~safeopt.solvers.verified_solution` with the restricted duals
       (their reduced costs on the excluded pairs included) or, when the optimum is 0, with the zero dual
       (``c >= 0``).
    3. Its episode length must equal ``L*`` to ``tie_tol`` (relative): then no point of the optimal face
       is shorter, and the point is the tie-break's answer.

    Returns ``(found, planning solution)``: ``found`` is ``(x, (full-LP solution, planning solution))``, or
    ``None`` when step 2 or 3 fails (the two-stage path then runs, its face LP warm-started from the
    planning solution's duals, :func:`_face_start`); the planning solution is ``None`` if no backend
    certified it. On the N = 100 benchmark with 16 features: 19 interior-point iterations for the planning
    LP and 8 for the restricted one (a third of the columns), against 10 + 27 for the two stages (the face
    LP is the slow one), 1.0 s against 2.6 s.
    """
    from safeopt.errors import SolverError
    from safeopt.solvers import verified_solution

    n = fl.n
    plan = LinearProgram(np.ones(n), A_eq=fl.A_eq, b_eq=fl.b_eq)
    sol_plan = _least_length(mdp, plan, fl, backend=backend, tol=tol, what=what, options=options)
    if sol_plan is None:
        return None, None
    # a vertex with nearly optimal duals (policy iteration stops at a Bellman residual ~1e-10 |V|): pin only
    # what clearly exceeds their dual infeasibility, so that tied actions stay on the face
    floor = max(1e-9, 100.0 * float(np.max(-sol_plan.reduced_costs, initial=0.0)))
    pinned, _, _ = optimal_face(plan, sol_plan, floor=floor)
    keep = np.flatnonzero(~pinned)
    cols = np.concatenate([keep, np.arange(n, lp1.n)])
    restricted = LinearProgram(lp1.c[cols], A_eq=lp1.A_eq[:, cols], b_eq=lp1.b_eq)
    try:
        sol_r = certified_solve(restricted, backend=backend, tol=tol, what=what + " (on the shortest face)",
                                hint=_INFEASIBLE_HINT, **options)
    except SolverError:
        return None, sol_plan
    x = np.zeros(lp1.n)
    x[cols] = sol_r.x
    info = dict(reason=sol_r.certificate.reason, solver=f"{sol_r.solver} (shortest face first)",
                wall_time=sol_r.wall_time,
                iterations=sol_r.iterations, tol=tol)
    full = None
    for y in (sol_r.y_eq, np.zeros(lp1.m_eq)):  # the restricted duals, then the zero dual (c >= 0)
        try:
            full = verified_solution(lp1, x, y, np.zeros(0), **info)
            break
        except SolverError:
            continue
    if full is None:
        return None, sol_plan
    length, least = float(x[:n].sum()), float(sol_plan.objective)
    if length - least > tie_tol * max(abs(least), 1.0) + face_slack(0.0, fl.b_eq, face_tol):
        return None, sol_plan
    return (x, (full, sol_plan)), sol_plan


#: Bellman-residual stop (relative, :func:`~safeopt.mdp.planning.solved_policy_iteration`) of the least-length
#: values that warm-start the face LP (:func:`_face_start`): a guess, not a certificate. N = 100 benchmark:
#: 14, 9, 8, 7 improvements at 1e-8, 1e-5, 1e-4, 1e-3, and 10, 10, 10, 11 face-LP iterations after them
_GUESS_RTOL = 1e-4


def _face_start(mdp, fl, lp1: LinearProgram, first, sol_plan, *, backend, options):
    """The warm start ``(x, y_eq)`` of the ``"shortest"`` face LP when it runs on the ``"ipm"`` backend (named,
    or chosen by ``"auto"``), else ``None``.

    ``x`` is the first LP's point (on the optimal face); the duals of the flow rows are the least-length
    values (``sol_plan``'s, from :func:`_shortest_face_first`, or else policy iteration on unit costs,
    stopped at a Bellman residual of :data:`_GUESS_RTOL`), those of the feature rows 0: nearly a dual-feasible
    point of the face LP (its reduced costs are the least-length LP's) whose objective is the least length,
    a lower bound of the face LP's optimum. On the N = 100 benchmark (16 features) the face LP then takes 15
    interior-point iterations instead of 27 (10 with the face LP's early stop, :func:`solve_on_face`); the
    least-length values alone, or the first LP's point alone, do not help (28 to 40 and 30 to 32 iterations:
    docs/mdp.md). A guess only: the face LP's answer is certified as any other.
    """
    from safeopt.errors import SafeoptError
    from safeopt.mdp.planning import solved_policy_iteration
    from safeopt.solvers import choose_backend

    if not (backend == "ipm" or (backend == "auto" and choose_backend(lp1, options) == "ipm")):
        return None
    if sol_plan is not None:
        y = sol_plan.y_eq
    else:
        R = np.zeros(mdp.n_states * mdp.n_actions)
        R[fl.pairs] = -1.0
        try:  # (the BLAS threads are pinned by imitate_l1)
            res, _ = solved_policy_iteration(mdp.with_rewards(R.reshape(mdp.n_states, mdp.n_actions)),
                                             stop_rtol=_GUESS_RTOL)
        except SafeoptError:  # no warm start: the face LP starts from Mehrotra's point
            return None
        y = res.V[fl.flow.states]
    return first.x, np.concatenate([y, np.zeros(lp1.m_eq - y.size)])


@_pinned
def imitate_l1(
    mdp: MDP,
    demos,
    phi,
    *,
    tie_break: str | None = None,
    backend: str = "auto",
    tol: float = DEFAULT_TOL,
    face_tol: float = 1e-6,
    tie_tol: float = 1e-4,
    two_stage: bool = False,
    **options,
) -> L1Result:
    """Minimise ``||Phi^T (mu - mu_hat)||_1`` over the flow polytope (eqs. 4.9-4.10, module docstring).

    Parameters
    ----------
    demos:
        The expert, as for every imitation method
        (:func:`~safeopt.imitation.empirical.demonstration_occupancy`): demonstrations (a sequence of
        :class:`~safeopt.imitation.trajectories.Trajectory`, whose empirical occupancy is ``mu_hat``), or
        an ``(S, A)`` occupancy target ``mu_hat`` in the scaling of :mod:`safeopt.mdp.occupancy` (0 on
        terminal states of an SSP).
    phi:
        Features ``(S, A, k)`` or ``(S*A, k)``, dense or sparse.
    tie_break:
        ``"shortest"``, ``"closest"`` or ``"none"``; default ``"shortest"`` for an SSP, ``"closest"``
        when discounted (module docstring).
    backend, tol, options:
        Any backend of :func:`safeopt.solvers.solve_lp` with its ``options``: ``"auto"`` (default, the rule
        of :func:`safeopt.solvers.choose_backend`: here safeopt's normal-equation interior-point method,
        :mod:`safeopt.solvers.ipm_backend`, with Clarabel as fallback), ``"ipm"``, ``"clarabel"``,
        ``"highs"``, ...; every LP's certificate is checked against ``tol``.
    face_tol:
        Relative slack of the optimal face searched by the tie-break LP.
    tie_tol:
        Certificate tolerance of the tie-break LP (the first LP's is ``tol``). The face LP is more
        degenerate: on a 200 x 200 grid the distribution-matching face is nearly a point, its duals
        reach 1.8e4, and the normal equations' primal residual (2e-12, scaled) leaves a relative gap
        of 4.5e-5 that no further iteration removes. Its secondary objective (the episode length or
        ``||mu - mu_hat||_1``) needs no more than 1e-4 relative accuracy, while primal feasibility of the returned
        ``mu`` is checked again by the exact evaluation of the extracted policy (``extraction_error``).
    two_stage:
        ``True``: skip the shortest-face-first attempt and always solve the two stages (the l1 LP, then the
        tie-break LP on its optimal face): the path taken when the least-length face holds no l1 optimum,
        forced for measurement and cross-checks. Both paths give a point of the optimal face of least length.

    Returns
    -------
    L1Result
        ``mu`` ``(S, A)``, the marginal ``policy``, ``objective = ||Phi^T (mu - mu_hat)||_1``, the
        ``adversary`` ``w*`` ``(k,)``, the certificates and the extracted policy's episode length.

    Raises
    ------
    ModelError
        Bad ``mu_hat`` or ``phi`` (shape, NaN, negative entries, mass on terminal states).
    InfeasibleError
        If the flow polytope is empty.
    SolverError
        If an LP is not certified optimal, or the extracted policy is improper.
    """
    t0 = time.perf_counter()
    tol, face_tol, tie_tol = check_tolerances(tol, face_tol, tie_tol)
    mu_hat = demonstration_occupancy(mdp, demos)
    Phi = feature_matrix(mdp, phi)
    tie_break = default_tie_break(mdp, tie_break)
    fl = scaled_flow(mdp)
    n, k, m = fl.n, Phi.shape[1], fl.A_eq.shape[0]
    PhiT = Phi[fl.pairs].T.tocsr()  # (k, n)
    mh = mu_hat.ravel()[fl.pairs] * fl.scale
    c_feat = PhiT @ mh  # Phi^T mu_hat, scaled (mu_hat vanishes off the LP's pairs)
    I_k = sp.identity(k, format="csr")
    A_eq = sp.bmat([[fl.A_eq, None, None], [PhiT, -I_k, I_k]], format="csr")
    b_eq = np.concatenate([fl.b_eq, c_feat])
    cost = np.concatenate([np.zeros(n), np.ones(2 * k)])
    what = "imitate_l1"
    lp1 = LinearProgram(cost, A_eq=A_eq, b_eq=b_eq)
    sol_plan = None
    if tie_break == "shortest" and k < m and not two_stage:
        found, sol_plan = _shortest_face_first(mdp, lp1, fl, backend=backend, tol=tol, tie_tol=tie_tol,
                                               face_tol=face_tol, what=what, options=options)
        if found is not None:
            x, sols = found
            mu = fl.to_full(x[:n])
            return _finish(mdp, method="imitate_l1", mu=mu, Phi=Phi, mu_hat=mu_hat, sol_first=sols[0], sols=sols,
                           y_feat=sols[0].y_eq[m:], tie_break=tie_break, tie_obj=float(x[:n].sum()) / fl.scale,
                           scale=fl.scale, t0=t0)
    first = certified_solve(lp1, backend=backend, tol=tol, what=what, hint=_INFEASIBLE_HINT, mdp=mdp, **options)
    y_feat = first.y_eq[m:]
    sols = [first]
    x = first.x
    tie_obj = float("nan")
    if tie_break != "none":
        slack = face_slack(first.objective, b_eq, face_tol)
        fixed, x_fixed, tight = optimal_face(lp1, first)
        kw = dict(slack=slack, backend=backend, tol=tie_tol, what=what + " (tie-break)", hint=_INFEASIBLE_HINT,
                  mdp=mdp)
        if tie_break == "shortest":
            c2 = np.concatenate([np.ones(n), np.zeros(2 * k)])
            warm = _face_start(mdp, fl, lp1, first, sol_plan, backend=backend, options=options)
            x, sol2 = solve_on_face(lp1, first.objective, fixed, x_fixed, c2, start=warm, **kw, **options)
            tie_obj = float(c2 @ x) / fl.scale
        else:  # closest: variables (u, v, p, q) with mu = mu_hat + u - v, 0 <= v <= mu_hat on its support
            supp = np.flatnonzero(mh > 0)
            ns = supp.size
            Z = sp.csr_matrix((m, k))
            A2 = sp.bmat([[fl.A_eq, -fl.A_eq[:, supp], Z, Z], [PhiT, -PhiT[:, supp], -I_k, I_k]], format="csr")
            b2 = np.concatenate([fl.b_eq - fl.A_eq @ mh, np.zeros(k)])
            ub = np.concatenate([np.full(n, np.inf), mh[supp], np.full(2 * k, np.inf)])
            lp2 = LinearProgram(np.concatenate([np.zeros(n + ns), np.ones(2 * k)]), A_eq=A2, b_eq=b2, ub=ub)
            # the face in these variables: mu_j pinned to 0 means u_j = 0 and v_j = mu_hat_j
            mu_zero = fixed[:n]
            v_fixed = mu_zero[supp]
            fixed2 = np.concatenate([mu_zero, v_fixed, fixed[n:]])
            x_fixed2 = np.zeros(n + ns + 2 * k)
            x_fixed2[n : n + ns][v_fixed] = mh[supp][v_fixed]
            x_fixed2[n + ns :] = x_fixed[n:]
            c2 = np.concatenate([np.ones(n + ns), np.zeros(2 * k)])
            z, sol2 = solve_on_face(lp2, first.objective, fixed2, x_fixed2, c2, **kw, **options)
            x = mh + z[:n]
            x[supp] -= z[n : n + ns]
            tie_obj = float(c2 @ z) / fl.scale
        sols.append(sol2)
    mu = fl.to_full(x[:n])
    return _finish(mdp, method="imitate_l1", mu=mu, Phi=Phi, mu_hat=mu_hat, sol_first=first, sols=sols,
                   y_feat=y_feat, tie_break=tie_break, tie_obj=tie_obj, scale=fl.scale, t0=t0)


@_pinned
def distribution_matching(
    mdp: MDP,
    demos,
    *,
    tie_break: str | None = None,
    backend: str = "auto",
    tol: float = DEFAULT_TOL,
    face_tol: float = 1e-6,
    tie_tol: float = 1e-4,
    **options,
) -> L1Result:
    """Distribution matching (eq. 3.17): ``min_{mu in K} ||mu - mu_hat||_1``, the ``Phi = I`` case of
    :func:`imitate_l1`, solved in its special form (module docstring).

    ``tie_break="closest"`` is the objective itself here, so for a discounted MDP the default adds no
    second LP. The ``adversary`` has one entry per state-action pair (shape ``(S*A,)``, row ``s*A + a``).
    ``demos``: demonstrations or an ``(S, A)`` occupancy target ``mu_hat``; parameters, returns and errors
    as for :func:`imitate_l1`.
    """
    t0 = time.perf_counter()
    tol, face_tol, tie_tol = check_tolerances(tol, face_tol, tie_tol)
    mu_hat = demonstration_occupancy(mdp, demos)
    tie_break = default_tie_break(mdp, tie_break)
    fl = scaled_flow(mdp)
    n = fl.n
    mh = mu_hat.ravel()[fl.pairs] * fl.scale
    supp = np.flatnonzero(mh > 0)
    F = fl.A_eq
    A_eq = sp.hstack([F, -F[:, supp]], format="csr")
    b_eq = fl.b_eq - F @ mh
    ub = np.concatenate([np.full(n, np.inf), mh[supp]])
    cost = np.ones(n + supp.size)
    what = "distribution_matching"
    lp1 = LinearProgram(cost, A_eq=A_eq, b_eq=b_eq, lb=0.0, ub=ub)
    first = certified_solve(lp1, backend=backend, tol=tol, what=what, hint=_INFEASIBLE_HINT, mdp=mdp, **options)
    sols = [first]
    x = first.x
    tie_obj = first.objective / fl.scale
    if tie_break == "shortest":
        fixed, x_fixed, tight = optimal_face(lp1, first)
        c2 = np.concatenate([np.ones(n), -np.ones(supp.size)])  # sum(mu) - sum(mu_hat)
        x, sol2 = solve_on_face(lp1, first.objective, fixed, x_fixed, c2,
                                slack=face_slack(first.objective, fl.b_eq, face_tol), backend=backend,
                                tol=tie_tol, what=what + " (tie-break)", hint=_INFEASIBLE_HINT, mdp=mdp, **options)
        sols.append(sol2)
        tie_obj = (float(c2 @ x) + mh.sum()) / fl.scale
    mu_x = mh + x[:n]
    mu_x[supp] -= x[n:]
    mu = fl.to_full(mu_x)
    # The saddle-point adversary from the duals: w = -F' y (module docstring of imitate_l1).
    w_dual = np.zeros(mdp.n_states * mdp.n_actions)
    w_dual[fl.pairs] = -(F.T @ first.y_eq)
    Phi = sp.identity(mdp.n_states * mdp.n_actions, format="csr")
    return _finish(mdp, method="distribution_matching", mu=mu, Phi=Phi, mu_hat=mu_hat, sol_first=first,
                   sols=sols, y_feat=w_dual, tie_break=tie_break, tie_obj=tie_obj, scale=fl.scale, t0=t0)
