"""Maximum causal entropy IRL solved exactly, as one exponential-cone program over the flow polytope.

The program (eq. 3.35 in occupancy form; causal entropy ``H`` as in :mod:`safeopt.imitation.causal_entropy`)::

    exact:       maximise H(mu)  s.t.  mu in K,  Phi^T mu = v_hat
    l1-relaxed:  maximise H(mu)  s.t.  mu in K,  ||Phi^T mu - v_hat||_1 <= eps

``K`` is the flow polytope (eq. 3.11, or its SSP form). Its Lagrange dual is the MaxEnt IRL dual of
:mod:`safeopt.imitation.maxent` (eq. 3.40): with ``w`` the multipliers of the feature rows and ``V`` those
of the flow rows, stationarity in ``mu(s, a)`` reads ``log pi(a|s) = w . phi(s, a) + gamma P V - V(s)``,
the soft Bellman equation of the reward ``R_w = Phi w``; the dual objective is
``b' V - w . v_hat (+ eps ||w||_inf)``. So the recovered reward is the dual of the feature constraints, and
the program's policy is the soft-optimal policy of that reward (checked by soft value iteration in the
tests). The l1 relaxation allows the learner's feature expectations to differ from the demonstrations'
by ``eps`` in l1, that is by at most ``eps`` in value for every reward ``Phi w`` with ``||w||_inf <= 1``
(eq. 4.8); its dual penalises the reward by ``eps ||w||_inf``. An empirical ``mu_hat`` lies outside
``K``, so exact matching to demonstrations is usually infeasible: ``eps="min"`` sets
``eps = (1 + eps_slack) eps_min + 1e-3 eps_slack ||v_hat||_1`` (default ``eps_slack = 1e-2``), with
``eps_min = min_{mu in K} ||Phi^T (mu - mu_hat)||_1`` from the l1 LP (certified). At ``eps = eps_min``
exactly, the feasible set is that LP's optimal face, which has no interior point and may force the dual
reward to infinity; the slack keeps it finite (measured on gridworlds: with a 0.8 % slack Clarabel, at
its default step, stalled on a 30 x 30 instance; on 5 x 5 and 6 x 6 grids ``eps_slack = 1e-3`` gave dual
rewards ``|w|`` of 65-99 and ``1e-2`` gave 11-41, with soft value iteration reproducing the policy 3 to
10 times more closely).

Variables ``x = [mu (n), t (n), p (k), q (k)]`` (``p, q``: the l1 split, only when relaxed), objective
``min -sum t``; cones: zero rows for the flow and feature constraints, nonnegative rows for
``p, q >= 0`` and the budget ``eps - 1'p - 1'q >= 0``, one exponential cone ``(t_j, mu_j, rho_s(j))`` per
pair. Solved by Clarabel's native API and certified by :func:`safeopt.solvers.conic.solve_conic`, with
``(d0, v_hat, eps)`` multiplied by ``scale = 1 / max(b_eq)`` (``H`` is positively homogeneous, so ``mu``
scales and the duals ``w, V`` do not).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from safeopt.errors import ModelError
from safeopt.imitation.causal_entropy import (
    MCEResult,
    causal_entropy,
    entropy_cone_rows,
    occupancy_target,
    policy_residual,
)
from safeopt.imitation.features import feature_matrix
from safeopt.imitation.occupancy_lp import certified_solve, extract_policy, scaled_flow
from safeopt.mdp.model import MDP
from safeopt.solvers import LinearProgram
from safeopt.solvers.conic import DISCOUNTED_HINT, ConicProgram, solve_conic

__all__ = ["mce_irl_convex", "min_feature_l1"]


def min_feature_l1(fl, PhiT: sp.csr_matrix, v_hat_scaled: np.ndarray, *, tol: float):
    """The l1 LP ``min ||Phi^T mu - v_hat||_1`` over the scaled flow polytope: ``(optimum, LPSolution)``.

    Variables ``[mu, p, q] >= 0`` with ``Phi^T mu - p + q = v_hat``; solved by Clarabel and certified
    (:func:`safeopt.imitation.occupancy_lp.certified_solve`). The optimum is in scaled units. (safeopt's
    normal-equation IPM, fast with few features, took 4 times Clarabel's time with the 2,500 state
    features of a 50 x 50 grid: its Schur complement is dense in the feature rows.)
    """
    k = PhiT.shape[0]
    I = sp.identity(k, format="csr")
    A_eq = sp.bmat([[fl.A_eq, None, None], [PhiT, -I, I]], format="csr")
    c = np.concatenate([np.zeros(fl.n), np.ones(2 * k)])
    lp = LinearProgram(c=c, A_eq=A_eq, b_eq=np.concatenate([fl.b_eq, v_hat_scaled]), lb=0.0)
    sol = certified_solve(lp, backend="clarabel", tol=tol, what="the l1 LP for eps_min",
                          hint="The flow polytope is empty: some state that d0 reaches cannot terminate.")
    return max(sol.objective, 0.0), sol


def _program(fl, PhiT, v_hat, eps) -> ConicProgram:
    """The scaled conic program of the module docstring (``eps=None``: exact matching)."""
    n, k = fl.n, PhiT.shape[0]
    relaxed = eps is not None
    n_cols = 2 * n + (2 * k if relaxed else 0)
    Z = sp.csr_matrix((fl.A_eq.shape[0], n))
    blocks = [sp.hstack([fl.A_eq, Z] + ([sp.csr_matrix((fl.A_eq.shape[0], 2 * k))] if relaxed else []))]
    Zk = sp.csr_matrix((k, n))
    if relaxed:
        I = sp.identity(k, format="csr")
        blocks.append(sp.hstack([PhiT, Zk, -I, I]))
        blocks.append(sp.hstack([sp.csr_matrix((2 * k, 2 * n)), -sp.identity(2 * k)]))
        blocks.append(sp.hstack([sp.csr_matrix((1, 2 * n)), sp.csr_matrix(np.ones((1, 2 * k)))]))
        b_nonneg = np.concatenate([np.zeros(2 * k), [eps]])
    else:
        blocks.append(sp.hstack([PhiT, Zk]))
        b_nonneg = np.zeros(0)
    blocks.append(entropy_cone_rows(fl, 0, n, n_cols))
    A = sp.vstack(blocks, format="csc")
    b = np.concatenate([fl.b_eq, v_hat, b_nonneg, np.zeros(3 * n)])
    c = np.concatenate([np.zeros(n), -np.ones(n), np.zeros(n_cols - 2 * n)])
    return ConicProgram(c=c, A=A, b=b, n_zero=fl.A_eq.shape[0] + k, n_nonneg=b_nonneg.size, n_exp=n)


def _resolve_eps(eps, eps_slack, fl, PhiT, v_hat_s, tol, from_demos):
    """``(eps_scaled | None, eps_min_scaled | None, lp_certificate | None)`` from the ``eps`` argument."""
    if eps is None:
        eps = "min" if from_demos else None
    if eps is None:
        return None, None, None
    if isinstance(eps, str):
        if eps != "min":
            raise ModelError(f"eps must be None (exact matching), 'min' or a number >= 0; got {eps!r}.")
        if not (np.isfinite(eps_slack) and eps_slack > 0):
            raise ModelError(f"eps_slack must be a positive number; got {eps_slack!r}.")
        eps_min, sol = min_feature_l1(fl, PhiT, v_hat_s, tol=tol)
        return (1.0 + eps_slack) * eps_min + 1e-3 * eps_slack * float(np.abs(v_hat_s).sum()), eps_min, sol.certificate
    eps = float(eps)
    if not (np.isfinite(eps) and eps >= 0):
        raise ModelError(f"eps must be a finite number >= 0 (or 'min'); got {eps}.")
    return eps * fl.scale, None, None


def mce_irl_convex(
    mdp: MDP,
    data,
    phi,
    *,
    eps: float | str | None = None,
    eps_slack: float = 1e-2,
    tol: float = 1e-7,
    max_iter: int = 200,
) -> MCEResult:
    """Maximum causal entropy IRL as one certified exponential-cone program (module docstring).

    Parameters
    ----------
    data:
        The expert: an ``(S, A)`` occupancy target (for example the exact occupancy of a policy), or
        demonstrations (a sequence of :class:`~safeopt.imitation.trajectories.Trajectory`), whose
        empirical occupancy ``mu_hat`` (eq. 3.15) is the target. ``v_hat = Phi^T mu_hat``.
    phi:
        Features, ``(S, A, k)`` or ``(S*A, k)`` (dense or sparse).
    eps:
        ``None``: exact matching for an occupancy target, ``"min"`` for demonstrations; ``"min"``: the
        smallest feasible l1 budget ``eps_min`` relaxed to ``(1 + eps_slack) eps_min + 1e-3 eps_slack
        ||v_hat||_1`` (module docstring); a number: that budget (the units of ``v_hat``).
    tol:
        Acceptance tolerance of the conic certificate (scaled residuals and relative gap).

    Raises
    ------
    InfeasibleError
        Exact matching (or the budget ``eps``) is infeasible: no point of the flow polytope has these
        feature expectations. The message suggests ``eps="min"``.
    SolverError
        No certified optimum after the re-solves of :func:`~safeopt.solvers.conic.solve_conic`.
    """
    t0 = time.perf_counter()
    mu_hat, from_demos = occupancy_target(mdp, data)
    Phi = feature_matrix(mdp, phi)
    fl = scaled_flow(mdp)
    PhiT = Phi[fl.pairs].T.tocsr()
    v_hat = np.asarray(Phi.T @ mu_hat.ravel()).ravel()
    v_hat_s = v_hat * fl.scale
    eps_s, eps_min_s, lp_cert = _resolve_eps(eps, eps_slack, fl, PhiT, v_hat_s, tol, from_demos)
    prog = _program(fl, PhiT, v_hat_s, eps_s)
    m, k, n = fl.A_eq.shape[0], PhiT.shape[0], fl.n

    def reward_of(z):  # R = Phi w, w = -z on the feature rows (module docstring); 0 on terminal states
        R = np.asarray(Phi @ -z[m:m + k]).reshape(mdp.n_states, mdp.n_actions)
        if mdp.is_episodic:
            R[mdp.terminal] = 0.0
        return R

    sol = solve_conic(prog, tol=tol, max_iter=max_iter, what="the max-causal-entropy program",
                      hint="" if mdp.is_episodic else DISCOUNTED_HINT, check_name="policy_residual",
                      verdict_hint=" No point of the flow polytope has these feature expectations"
                      + (" within the l1 budget eps" if eps_s is not None else "")
                      + "; use eps='min' (the smallest feasible l1 budget) or a larger eps.",
                      check=lambda x, z: policy_residual(mdp, fl.to_full(x[:n]), reward_of(z)))
    mu = fl.to_full(sol.x[:n])
    w = -sol.z[m:m + k]
    V = np.zeros(mdp.n_states)
    V[fl.flow.states] = sol.z[:m]
    reward = reward_of(sol.z)
    pi, ev, extraction_error = extract_policy(mdp, mu)
    H = causal_entropy(mu)
    certs = ((lp_cert,) if lp_cert is not None else ()) + (sol.certificate,)
    return MCEResult(
        method="mce_irl_convex", mu=mu, policy=pi, objective=H, certificate=sol.certificate, bound=None,
        episode_length=ev.episode_length, wall_time=time.perf_counter() - t0, w=w, reward=reward, V=V,
        entropy=H, eps=None if eps_s is None else eps_s / fl.scale,
        eps_min=None if eps_min_s is None else eps_min_s / fl.scale,
        feature_gap=float(np.abs(np.asarray(Phi.T @ mu.ravel()).ravel() - v_hat).sum()),
        extraction_error=extraction_error, certificates=certs, scale=fl.scale, resolves=sol.resolves,
        policy_residual=float(sol.extra["policy_residual"]),
    )
