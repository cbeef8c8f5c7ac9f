"""Benchmark cells of the two exponential-cone programs (run by ``benchmarks/imitation_lps.py --programs conic``).

Instance per N: the same as the LP rows (episodic N x N gridworld, optimal expert, 100 demonstrations).

* ``mce``: exact max-causal-entropy IRL, l1-relaxed with state features and ``eps="min"`` (the l1 LP for
  ``eps_min``, then the conic program). Backends: ``safeopt`` (:func:`safeopt.imitation.mce_irl_convex`,
  Clarabel native, certified), ``cvxpy`` (the textbook model ``-sum rel_entr(mu, rho)`` with
  ``cp.norm1(...) <= eps``, both stages through cvxpy + Clarabel, same eps rule), and ``maxent_irl``
  (the L-BFGS fit of :func:`safeopt.imitation.maxent_irl`, stationary, ``l2 = 1e-2``: it solves the
  ridge-regularised dual rather than the l1 budget, so its policy differs).
* ``gail``: tabular GAIL with ``lam = 0.01``. Backends ``safeopt`` (:func:`safeopt.imitation.gail_tabular`)
  and ``cvxpy`` (``js - lam H`` with ``rel_entr``).

Row fields: ``total_s`` (the whole call, including the model build and policy extraction, not the
soft-value-iteration check; ``cpu_s`` the process CPU time of the same span, less sensitive to a shared
machine), ``objective`` (entropy for MCE,
``js - lam H`` for GAIL, recomputed by safeopt from the returned ``mu``), ``regret`` (``J(expert) - J(pi)``
by exact evaluation), ``gap`` (the conic certificate's relative gap, recomputed by safeopt; ``-`` for
cvxpy, whose dual points of the atoms are not exposed; its ``optimal_inaccurate`` is kept and named in
``info``), ``resolves`` and ``softvi`` (``max |pi - pi_soft|``
on visited states, ``pi_soft`` from soft value iteration on the program's recovered reward).
"""

from __future__ import annotations

import time
import warnings

import numpy as np

PROGRAMS = ("mce", "gail")
BACKENDS = {"mce": ("safeopt", "cvxpy", "maxent_irl"), "gail": ("safeopt", "cvxpy")}
LAM = 0.01


def _demos_instance(N: int, seed: int = 0):
    from safeopt.envs import GridWorld
    from safeopt.imitation import empirical_occupancy, sample_trajectories
    from safeopt.mdp import policy_evaluation, value_iteration

    rng = np.random.default_rng(seed)
    grid = GridWorld(N, N)
    mdp = grid.to_mdp(grid.random_reward(rng))
    expert = value_iteration(mdp, tol=1e-8).policy
    J_exp = float(mdp.d0 @ policy_evaluation(mdp, expert))
    demos = sample_trajectories(mdp, expert, 100, rng=rng)
    return mdp, demos, empirical_occupancy(mdp, demos), J_exp


def _cvxpy(mdp, mu_hat, program: str):
    """The textbook cvxpy + Clarabel models; returns the ``(S, A)`` mu (unscaled)."""
    import cvxpy as cp
    import scipy.sparse as sp

    from safeopt.imitation import feature_matrix, state_features
    from safeopt.mdp import flow_constraints

    fl = flow_constraints(mdp)
    scale = 1.0 / fl.b_eq.max()
    n, A = fl.n_variables, mdp.n_actions
    mh = fl.from_full(mu_hat) * scale
    E = sp.csr_matrix((np.ones(n), (np.arange(n), np.repeat(np.arange(n // A), A))))
    mu = cp.Variable(n, nonneg=True)
    H = -cp.sum(cp.rel_entr(mu, E @ (E.T @ mu)))
    flow = [fl.A_eq @ mu == fl.b_eq * scale]
    if program == "gail":
        m = (mu + mh) / 2
        js = 0.5 * cp.sum(cp.rel_entr(mu, m)) + 0.5 * cp.sum(cp.rel_entr(mh, m))
        prob = cp.Problem(cp.Minimize(js - LAM * H), flow)
    else:
        PhiT = feature_matrix(mdp, state_features(mdp))[fl.pairs].T.tocsr()
        v = PhiT @ mh
        lp = cp.Problem(cp.Minimize(cp.norm1(PhiT @ mu - v)), flow)
        lp.solve(solver="CLARABEL")
        if lp.status != "optimal":
            raise RuntimeError(f"cvxpy l1 LP status {lp.status}")
        eps = 1.01 * lp.value + 1e-5 * float(np.abs(v).sum())  # the eps="min" rule of mce_irl_convex
        prob = cp.Problem(cp.Maximize(H), flow + [cp.norm1(PhiT @ mu - v) <= eps])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # optimal_inaccurate is reported in the row instead
        prob.solve(solver="CLARABEL")
    if prob.status not in ("optimal", "optimal_inaccurate"):
        raise RuntimeError(f"cvxpy status {prob.status}")
    return fl.to_full(np.maximum(mu.value, 0.0) / scale), f"{prob.solver_stats.num_iters} it, {prob.status}"


def job_conic(N: int, program: str, backend: str) -> dict:
    """One benchmark cell: ``program`` in PROGRAMS, ``backend`` in BACKENDS[program]."""
    from safeopt.imitation import (
        causal_entropy,
        gail_tabular,
        js_divergence,
        maxent_irl,
        mce_irl_convex,
        soft_value_iteration,
        state_features,
    )
    from safeopt.imitation.occupancy_lp import extract_policy
    from safeopt.mdp import policy_evaluation

    t_build = time.perf_counter()
    mdp, demos, mu_hat, J_exp = _demos_instance(N)
    t0, c0 = time.perf_counter(), time.process_time()
    build = t0 - t_build
    gap, resolves, softvi, info = float("nan"), float("nan"), float("nan"), ""
    if backend == "cvxpy":
        mu, iters = _cvxpy(mdp, mu_hat, program)
        pi, _, _ = extract_policy(mdp, mu)
        total, cpu = time.perf_counter() - t0, time.process_time() - c0
        info = f"cvxpy+CLARABEL {iters}"
    elif backend == "maxent_irl":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # the ridge warning: expected, see the docstring
            res = maxent_irl(mdp, demos, state_features(mdp), l2=1e-2)
        total, cpu = time.perf_counter() - t0, time.process_time() - c0
        mu, pi = res.mu, res.policy
        info = f"L-BFGS {res.iterations} it, ||grad|| {res.gradient_norm:.1e}"
    else:
        if program == "mce":
            res = mce_irl_convex(mdp, demos, state_features(mdp))
        else:
            res = gail_tabular(mdp, demos, lam=LAM)
        total, cpu = time.perf_counter() - t0, time.process_time() - c0
        mu, pi, cert = res.mu, res.policy, res.certificate
        gap, resolves = cert.gap, res.resolves
        info = f"clarabel {cert.iterations} it, {cert.reason}"
        rho = mu.sum(axis=1)
        vis = rho > 1e-9 * rho.max()
        softvi = float(np.max(np.abs(soft_value_iteration(mdp, res.reward).policy - pi)[vis]))
    obj = causal_entropy(mu) if program == "mce" else js_divergence(mu, mu_hat) - LAM * causal_entropy(mu)
    regret = J_exp - float(mdp.d0 @ policy_evaluation(mdp, pi))
    return {"build_s": build, "solve_s": total, "total_s": total, "cpu_s": cpu, "objective": obj,
            "regret": regret, "gap": gap, "resolves": resolves, "softvi": softvi, "info": info}


def conic_jobs() -> list:
    """``(program, backend)`` pairs in table order."""
    return [(p, b) for p in PROGRAMS for b in BACKENDS[p]]


COLUMNS = ("N", "S", "program", "backend", "status", "total_s", "cpu_s", "x_cvxpy", "x_cvxpy_cpu", "objective",
           "regret", "gap", "resolves", "softvi", "info")
