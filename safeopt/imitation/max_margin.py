"""Max-margin feature matching (thesis Algorithm 4, the projection QP 3.32; Abbeel & Ng 2004).

Feature expectations ``v(pi) = Phi^T mu_pi`` (eq. 3.28, in the scaling of :mod:`safeopt.mdp.occupancy`).
Iteration ``i`` computes the margin

    t^(i) = max_{||w||_2 <= 1} min_{j < i} w . (v_hat - v^(j))  =  min_{lambda in simplex} ||v_hat - V lambda||_2

(the minimax theorem: the best separating direction is the normalised residual of the projection of
``v_hat`` onto the convex hull of the ``v^(j)``, QP 3.32), and adds the optimal policy ``pi^(i)`` for the
reward ``R = Phi w^(i)`` (policy iteration, exact). Since ``w^(i)`` is a unit vector and ``pi^(i)``
maximises ``w^(i) . v``, ``w^(i) . (v_hat - v(pi^(i)))`` is a lower bound on the distance from ``v_hat``
to the set of achievable feature expectations; with an empirical ``v_hat`` that distance is usually
positive, so Algorithm 4's test ``t <= eps`` alone may never hold. safeopt stops when ``t <= eps`` or
when ``t`` is within ``eps`` of the best lower bound seen (no mixture can get more than ``eps`` closer).
The returned mixture ``lambda`` solves QP 3.32 over all the policies found; its mixed occupancy
``sum_i lambda_i mu_i`` lies in the flow polytope, so its marginal policy (eq. 3.13) is a stationary
policy with exactly the mixed feature expectations (Theorem 3.1.2). By eq. 3.31,
``|J_w(pi) - J_w(expert, empirical)| <= t`` for every ``||w||_2 <= 1``.

The QP goes through qpsolvers (Clarabel by default, or daqp, ...); safeopt checks its status, primal and
dual residuals and duality gap itself (in units where the feature expectations are ``O(1)``).
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import scipy.sparse as sp

from safeopt.errors import ModelError, SolverError
from safeopt.imitation.features import feature_matrix
from safeopt.imitation.lpal import demonstration_occupancy
from safeopt.imitation.occupancy_lp import extract_policy
from safeopt.imitation.results import MaxMarginResult
from safeopt.mdp.model import MDP
from safeopt.solvers.certification import Certificate
from safeopt.solvers.status import Status

__all__ = ["max_margin", "project_onto_hull"]


#: Solver settings tighter than the defaults, so that the certificate check at 1e-6 passes.
_TIGHT = {"clarabel": {"tol_feas": 1e-9, "tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9}}


def project_onto_hull(
    V: np.ndarray, v_hat: np.ndarray, *, solver: str = "clarabel", tol: float = 1e-6, **options
):
    """QP 3.32: ``min ||v_hat - V' lambda||_2`` over the simplex, for ``V`` of shape ``(n, k)``.

    ``options`` go to the solver through qpsolvers. Returns ``(lambda, distance, certificate)``.
    Solved in residual form, ``min 1/2 ||r||^2`` s.t. ``V' lambda + r = v_hat``, ``sum lambda = 1``,
    ``lambda >= 0`` (plus ``1e-8 ||nu||^2`` on the equilibrated weights ``nu``, so that solvers needing a
    definite Hessian apply), in units scaled by ``max(1, max|v_hat|)``; the
    certificate (qpsolvers' primal residual, dual residual and duality gap, each divided by one plus the
    size of the terms it balances) is checked against ``tol``.

    Raises
    ------
    SolverError
        If qpsolvers reports no solution or the certificate exceeds ``tol``.
    """
    import qpsolvers

    V = np.asarray(V, dtype=float)
    v_hat = np.asarray(v_hat, dtype=float)
    n, k = V.shape
    scale = max(1.0, float(np.max(np.abs(v_hat), initial=0.0)))
    Vs, vs = V / scale, v_hat / scale
    if solver not in qpsolvers.available_solvers:
        raise SolverError(
            f"QP solver {solver!r} is not installed; available: {', '.join(qpsolvers.available_solvers)}.",
            solver=solver, status=Status.UNSUPPORTED, reason="not installed",
        )
    # variables (lambda, r): min 1/2 ||r||^2  s.t.  V' lambda + r = v_hat,  1' lambda = 1,  lambda >= 0
    # (the residual form keeps the conditioning of V instead of squaring it in V V')
    # and the columns are equilibrated, lambda_i = nu_i / c_i, so that far-away points (policies of very
    # long SSP episodes) do not ruin the conditioning
    c = np.maximum(1.0, np.abs(Vs).max(axis=1))
    P = np.diag(np.concatenate([np.full(n, 1e-8), np.ones(k)]))
    A = np.vstack([np.hstack([(Vs / c[:, None]).T, np.eye(k)]), np.concatenate([1.0 / c, np.zeros(k)])[None, :]])
    b = np.concatenate([vs, [1.0]])
    free = -np.inf if solver in qpsolvers.sparse_solvers else -1e30  # dense solvers (daqp) want finite
    lb = np.concatenate([np.zeros(n), np.full(k, free)])
    if solver in qpsolvers.sparse_solvers:
        P, A = sp.csc_matrix(P), sp.csc_matrix(A)
    problem = qpsolvers.Problem(P=P, q=np.zeros(n + k), A=A, b=b, lb=lb)
    t0 = time.perf_counter()
    opts = dict(_TIGHT.get(solver, {}))
    opts.update(options)
    sol = qpsolvers.solve_problem(problem, solver=solver, **opts)
    wall = time.perf_counter() - t0
    other = "daqp" if solver == "clarabel" else "clarabel"
    if not sol.found or sol.x is None:
        raise SolverError(f"the projection QP (3.32) was not solved by {solver}; try qp_solver={other!r}.",
                          solver=solver, status=Status.UNSUPPORTED, reason="not found")
    # qpsolvers' residuals are absolute; scale them by the size of the terms they balance
    Ad = A.toarray() if sp.issparse(A) else A
    x_inf = float(np.max(np.abs(sol.x)))
    p_scale = 1.0 + max(float(np.max(np.abs(b))), float(np.max(np.abs(Ad))) * x_inf)
    terms = [np.abs(P @ sol.x), np.abs(Ad.T @ sol.y)]
    if sol.z_box is not None:
        terms.append(np.abs(sol.z_box))
    d_scale = 1.0 + max(float(np.max(t)) for t in terms)
    obj = 0.5 * float(sol.x @ (P @ sol.x))
    p_res = float(sol.primal_residual()) / p_scale
    d_res = float(sol.dual_residual()) / d_scale
    gap = float(sol.duality_gap()) / (1.0 + obj + abs(float(b @ sol.y)))
    worst = max(p_res, d_res, gap)
    ok = bool(np.isfinite(worst) and worst <= tol)
    cert = Certificate(p_res, d_res, gap, float(tol), Status.OPTIMAL if ok else Status.CERTIFICATE_FAILED,
                       f"qpsolvers:{solver}", f"found (variables scaled by 1/{scale:.6g})", obj, wall_time=wall)
    if not ok:
        raise SolverError(
            f"{solver} returned a projection (QP 3.32) that fails safeopt's check at tol={tol:g}: primal "
            f"residual {p_res:.2e}, dual residual {d_res:.2e}, gap {gap:.2e}. Try another QP solver "
            f"(qp_solver={other!r}).", solver=solver, status=Status.CERTIFICATE_FAILED,
        )
    lam = np.clip(sol.x[:n] / c, 0.0, None)
    lam /= lam.sum()
    return lam, float(np.linalg.norm(v_hat - V.T @ lam)), cert


def _optimal_policy(mdp: MDP, R: np.ndarray) -> np.ndarray:
    from safeopt.mdp.planning import policy_iteration

    R = R.copy()
    R[mdp.terminal] = 0.0
    with warnings.catch_warnings():
        # the reward w . phi may be >= 0 somewhere; only the policy is used, not planning's value bound
        warnings.filterwarnings("ignore", message="SSP rewards are not strictly negative")
        return policy_iteration(mdp.with_rewards(R)).policy


def max_margin(
    mdp: MDP,
    demos,
    phi,
    eps: float = 1e-3,
    *,
    rng: np.random.Generator,
    max_iter: int = 100,
    qp_solver: str = "clarabel",
    qp_tol: float = 1e-6,
) -> MaxMarginResult:
    """Max-margin apprenticeship learning (Algorithm 4) with the mixing QP 3.32 (module docstring).

    Parameters
    ----------
    demos:
        Expert trajectories, or their empirical occupancy ``mu_hat`` ``(S, A)``.
    phi:
        Features ``(S, A, k)`` or ``(S*A, k)``.
    eps:
        Stop when the margin ``t <= eps`` or ``t - lower_bound <= eps`` (feature-expectation units).
    rng:
        Draws the random initial deterministic policy ``pi_0`` (replaced by a proper one in an SSP if it
        is improper).
    max_iter:
        Maximum number of policies added; if reached, ``converged`` is False and a ``UserWarning`` is
        issued.
    qp_solver, qp_tol:
        qpsolvers backend for QP 3.32 and the tolerance its certificate must meet.
    """
    t0 = time.perf_counter()
    if not isinstance(rng, np.random.Generator):
        raise ModelError("rng must be a numpy.random.Generator, e.g. numpy.random.default_rng(0).")
    if not eps > 0:
        raise ModelError(f"eps must be > 0; got {eps}.")
    mu_hat = demonstration_occupancy(mdp, demos)
    Phi = feature_matrix(mdp, phi)
    S, A = mdp.n_states, mdp.n_actions
    v_hat = np.asarray(Phi.T @ mu_hat.ravel()).ravel()
    from safeopt.mdp.occupancy import occupancy
    from safeopt.mdp.properness import improper_states, proper_policy

    pi0 = rng.integers(A, size=S)
    if mdp.is_episodic and improper_states(mdp, pi0).size:
        pi0 = proper_policy(mdp)
    policies = [pi0]
    mus = [occupancy(mdp, pi0)]
    vs = [np.asarray(Phi.T @ mus[0].ravel()).ravel()]
    margins, ws = [], []
    lower = 0.0
    converged = False
    for _ in range(max_iter + 1):
        lam, t, cert = project_onto_hull(np.array(vs), v_hat, solver=qp_solver, tol=qp_tol)
        margins.append(t)
        if t <= eps or t - lower <= eps:
            converged = True
            break
        if len(policies) > max_iter:
            break
        w = (v_hat - np.array(vs).T @ lam) / t
        ws.append(w)
        pi = _optimal_policy(mdp, np.asarray(Phi @ w).reshape(S, A))
        policies.append(pi)
        mus.append(occupancy(mdp, pi))
        vs.append(np.asarray(Phi.T @ mus[-1].ravel()).ravel())
        lower = max(lower, float(w @ (v_hat - vs[-1])))
    if not converged:
        warnings.warn(
            f"max_margin stopped after {len(policies) - 1} policies with margin t = {margins[-1]:.3g}, "
            f"{margins[-1] - lower:.3g} above the lower bound {lower:.3g} (eps = {eps:g}); raise max_iter or eps.",
            UserWarning,
            stacklevel=2,
        )
    mu = np.tensordot(lam, np.array(mus), axes=1)
    pi_mix, ev, _ = extract_policy(mdp, mu)
    one_hot = np.zeros((len(policies), S, A))
    for i, p in enumerate(policies):
        one_hot[i, np.arange(S), p] = 1.0
    return MaxMarginResult(
        method="max_margin",
        mu=mu,
        policy=pi_mix,
        objective=margins[-1],
        certificate=cert,
        bound=margins[-1],
        episode_length=ev.episode_length,
        wall_time=time.perf_counter() - t0,
        weights=lam,
        policies=one_hot,
        feature_expectations=np.array(vs),
        v_hat=v_hat,
        margins=np.array(margins),
        lower_bound=float(lower),
        reward_weights=np.array(ws).reshape(len(ws), Phi.shape[1]),
        converged=converged,
    )
