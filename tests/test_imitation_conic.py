"""Exact MCE IRL and tabular GAIL as certified exponential-cone programs, and the soft forward passes."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

from safeopt.envs import GridWorld
from safeopt.errors import DataError, InfeasibleError, ModelError, SolverError
from safeopt.imitation import (
    Trajectory,
    causal_entropy,
    empirical_occupancy,
    feature_matrix,
    gail_tabular,
    js_divergence,
    maxent_irl,
    mce_irl_convex,
    random_features,
    sample_trajectories,
    soft_occupancy,
    soft_value_iteration,
    state_features,
)
from safeopt.imitation.maxent import finite_horizon_soft_policy
from safeopt.imitation.soft import _forward_counts, logsumexp_rows
from safeopt.mdp import occupancy, policy_iteration
from safeopt.solvers import conic
from safeopt.solvers.conic import (
    ConicProgram,
    certify_conic,
    dual_exp_cone_violation,
    exp_cone_violation,
    solve_conic,
)
from safeopt.solvers.status import Status
from safeopt.testing import random_mdp


def _grid(n: int, seed: int, gamma: float = 1.0, n_demos: int = 50):
    rng = np.random.default_rng(seed)
    grid = GridWorld(n, n)
    mdp = grid.to_mdp(grid.random_reward(rng), gamma=gamma)
    expert = policy_iteration(mdp).policy
    max_steps = None if gamma == 1.0 else 400
    demos = sample_trajectories(mdp, expert, n_demos, rng=rng, max_steps=max_steps)
    return mdp, demos


def _visited(mu):
    rho = mu.sum(axis=1)
    return rho > 1e-9 * rho.max()


def _soft_expert(seed=3, S=10, A=3, k=3, gamma=1.0):
    rng = np.random.default_rng(seed)
    kw = {"n_terminal": 2, "reward_range": (-1, -0.1)} if gamma == 1.0 else {}
    mdp = random_mdp(rng, S, A, gamma=gamma, **kw)
    phi = random_features(rng, mdp, k)
    Phi = feature_matrix(mdp, phi)
    R = np.asarray(Phi @ np.array([-1.0, -2.0, 0.5][:k])).reshape(S, A)
    if mdp.is_episodic:
        R[mdp.terminal] = 0.0
    pi = soft_value_iteration(mdp, R).policy
    return mdp, phi, Phi, occupancy(mdp, pi), pi


# ------------------------------------------------------------------------------------ conic certificate
def _max_entropy_program(n: int) -> ConicProgram:
    """max sum_j -x_j log x_j s.t. sum x = 1: cones (t_j, x_j, 1); optimum x = 1/n, value log n."""
    c = np.concatenate([np.zeros(n), -np.ones(n)])
    rows = [sp.hstack([sp.csr_matrix(np.ones((1, n))), sp.csr_matrix((1, n))])]
    b = [np.ones(1)]
    for j in range(n):
        r = sp.lil_matrix((3, 2 * n))
        r[0, n + j] = -1.0
        r[1, j] = -1.0
        rows.append(r.tocsr())
        b.append(np.array([0.0, 0.0, 1.0]))
    return ConicProgram(c=c, A=sp.vstack(rows), b=np.concatenate(b), n_zero=1, n_nonneg=0, n_exp=n)


def test_conic_certificate_on_a_reference_program_and_a_liar():
    prog = _max_entropy_program(4)
    sol = solve_conic(prog)
    assert sol.status == Status.OPTIMAL and sol.certificate.reason == "Solved" and sol.resolves == 0
    assert np.allclose(sol.x[:4], 0.25, atol=1e-8) and abs(-sol.objective - np.log(4)) < 1e-8
    assert max(sol.primal_residual, sol.dual_residual, sol.duality_gap) <= 1e-7
    cert = certify_conic(prog, sol.x, sol.z)  # recomputed from the points alone
    assert cert.gap == sol.duality_gap == sol.certificate.gap and cert.accepted()
    liar = sol.x.copy()
    liar[4:] += 0.1  # claims more entropy than the cones allow
    assert certify_conic(prog, liar, sol.z).primal_residual > 1e-3
    assert certify_conic(prog, sol.x, -sol.z).dual_residual > 1e-3
    assert certify_conic(prog, liar, sol.z).status == Status.CERTIFICATE_FAILED


def test_exp_cone_violations():
    inside = np.array([[-1.0, 1.0, 1.0], [0.0, 1.0, 1.0], [-5.0, 0.0, 0.0]])
    assert np.all(exp_cone_violation(inside) == 0.0)
    out = exp_cone_violation(np.array([[1.0, 1.0, 1.0], [0.0, -1.0, 1.0]]))
    assert out[0] == pytest.approx(1.0) and out[1] == pytest.approx(1.0)
    # (-1, 0, w) with w >= e^-1 is in K_exp*; (-1, -1, 1) needs v >= u (1 + log(w / -u)) = -1
    assert np.all(dual_exp_cone_violation(np.array([[-1.0, 0.0, 1.0], [-1.0, -1.0, 1.0], [0.0, 1.0, 1.0]])) == 0)
    assert dual_exp_cone_violation(np.array([[-1.0, -2.0, 1.0]]))[0] == pytest.approx(1.0)


class _FakeSol:
    def __init__(self, status, x, z, iterations=7):
        self.status, self.x, self.z, self.iterations = status, x, z, iterations


def test_almost_solved_is_resolved_and_a_wrong_solved_answer_is_refused(monkeypatch):
    import clarabel

    prog = _max_entropy_program(3)
    good = solve_conic(prog)
    calls = []

    def almost_then_solved(p, inner, max_iter, verbose, step=0.99):
        calls.append((inner, max_iter, step))
        st_ = clarabel.SolverStatus.AlmostSolved if len(calls) == 1 else clarabel.SolverStatus.Solved
        return _FakeSol(st_, good.x, good.z), str(st_).split(".")[-1]

    monkeypatch.setattr(conic, "_clarabel_once", almost_then_solved)
    sol = solve_conic(prog)
    assert sol.resolves == 1 and sol.status == Status.OPTIMAL and sol.certificate.reason == "Solved"
    assert calls[1][0] < calls[0][0] and calls[1][1] > calls[0][1]  # tighter tolerance, more iterations

    def liar(p, inner, max_iter, verbose, step=0.99):
        return _FakeSol(clarabel.SolverStatus.Solved, good.x + 0.2, good.z), "Solved"

    monkeypatch.setattr(conic, "_clarabel_once", liar)
    with pytest.raises(SolverError, match="did not solve the conic program to a certified optimum"):
        solve_conic(prog)

    monkeypatch.setattr(conic, "_clarabel_once", lambda p, i, m, v, step=0.99: (
        _FakeSol(clarabel.SolverStatus.Solved, good.x, good.z), "Solved"))
    checks = iter([3e-5, 1e-5, 2e-5])  # an accuracy check that never passes: the best certified answer
    with pytest.warns(UserWarning, match="its accuracy 1e-05 exceeds 2e-06 after 2 re-solves"):
        best = solve_conic(prog, check=lambda x, z: next(checks), check_name="accuracy")
    assert best.to_dict()["accuracy"] == 1e-5 and best.resolves == 1


# ------------------------------------------------------------------------------- soft forward passes
def test_soft_value_iteration_methods_agree_and_logsumexp_is_exact():
    mdp, _, Phi, _, _ = _soft_expert(gamma=0.9)
    R = np.asarray(Phi @ np.array([1.0, -0.5, 0.2])).reshape(mdp.n_states, mdp.n_actions)
    a = soft_value_iteration(mdp, R, method="policy")
    b = soft_value_iteration(mdp, R, method="value", tol=1e-13)
    assert np.allclose(a.policy, b.policy, atol=1e-10) and np.allclose(a.V, b.V, atol=1e-9)
    Q = np.random.default_rng(0).normal(size=(50, 4)) * 30
    assert np.allclose(logsumexp_rows(Q), logsumexp(Q, axis=1), rtol=1e-14, atol=1e-12)
    mu = soft_occupancy(mdp, R)
    assert np.allclose(mu, occupancy(mdp, a.policy)) and mu.sum() == pytest.approx(1.0)
    pi_t, _ = finite_horizon_soft_policy(mdp, R, 12)
    assert np.allclose(soft_occupancy(mdp, R, horizon=12), _forward_counts(mdp, pi_t)[0])
    with pytest.raises(ModelError, match="method must be 'policy' or 'value'"):
        soft_value_iteration(mdp, R, method="newton")
    with pytest.raises(ModelError, match=r"reward must have shape \(S, A\)"):
        soft_value_iteration(mdp, R[:, :1])


# ------------------------------------------------------------------------------------------ programs
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(3, 6), seed=st.integers(0, 10_000), gamma=st.sampled_from([1.0, 0.95]))
@example(n=5, seed=477, gamma=1.0)  # 1.1e-5 before the first solve's step fraction and eps_slack were changed
@example(n=3, seed=5148, gamma=1.0)  # eps_min = 0: the budget is the absolute slack alone
def test_soft_value_iteration_reproduces_both_programs_policies(n, seed, gamma):
    """Independent check of both programs on random grids: soft value iteration on the recovered reward
    gives the program's policy (to 1e-5 on every visited state), and the certificates hold."""
    mdp, demos = _grid(n, seed, gamma)
    mce = mce_irl_convex(mdp, demos, state_features(mdp))
    gail = gail_tabular(mdp, demos, lam=0.05)
    for res in (mce, gail):
        cert = res.certificate
        assert cert.worst <= 1e-7 and cert.accepted()
        vis = _visited(res.mu)
        pi = soft_value_iteration(mdp, res.reward).policy
        assert np.max(np.abs(pi - res.policy)[vis]) <= 1e-5
        assert res.policy_residual <= 2e-6  # the solver's own accuracy check, re-solving above it
        assert res.extraction_error <= 1e-6 * max(1.0, res.mu.sum())
    # the budget holds up to the certificate's primal residual (absolute here: eps is 4e-5 when eps_min = 0)
    assert mce.eps_min <= mce.eps and mce.feature_gap <= mce.eps * (1 + 1e-6) + 1e-9


@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_maxent_gradient_and_conic_agree_on_an_occupancy_target(gamma):
    """A soft expert for a reward in the feature span: the exact conic program and the L-BFGS fit (both
    given the exact occupancy target) return the same policy, features and entropy (maxent's dual
    objective is -H at the optimum)."""
    mdp, phi, Phi, mu_t, pi_exp = _soft_expert(gamma=gamma)
    conv = mce_irl_convex(mdp, mu_t, phi)
    grad = maxent_irl(mdp, mu_t, phi, grad_tol=1e-9)
    assert conv.eps is None and grad.converged
    vis = _visited(mu_t)
    assert np.max(np.abs(conv.policy - grad.policy)[vis]) <= 1e-5
    assert np.max(np.abs(conv.policy - pi_exp)[vis]) <= 1e-5
    assert conv.feature_gap <= 1e-7
    assert -grad.objective == pytest.approx(conv.entropy, rel=1e-7)
    assert np.isnan(grad.log_likelihood).all()  # no demonstrations, no likelihood


@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_programs_agree_with_the_textbook_cvxpy_models(gamma):
    import cvxpy as cp

    from safeopt.mdp import flow_constraints

    mdp, demos = _grid(4, 1, gamma)
    mu_hat = empirical_occupancy(mdp, demos)
    fl = flow_constraints(mdp)
    mh = fl.from_full(mu_hat)
    A = mdp.n_actions
    n = fl.n_variables
    E = sp.csr_matrix((np.ones(n), (np.arange(n), np.repeat(np.arange(n // A), A))))
    mu = cp.Variable(fl.n_variables, nonneg=True)
    rho = E @ (E.T @ mu)
    H = -cp.sum(cp.rel_entr(mu, rho))
    m = (mu + mh) / 2
    js = 0.5 * cp.sum(cp.rel_entr(mu, m)) + 0.5 * cp.sum(cp.rel_entr(mh, m))
    prob = cp.Problem(cp.Minimize(js - 0.1 * H), [fl.A_eq @ mu == fl.b_eq])
    prob.solve(solver="CLARABEL")
    gail = gail_tabular(mdp, mu_hat, lam=0.1)
    assert gail.objective == pytest.approx(prob.value, rel=1e-6, abs=1e-9)
    assert js_divergence(fl.to_full(mu.value), mu_hat) == pytest.approx(gail.js, rel=1e-4, abs=1e-8)

    PhiT = feature_matrix(mdp, state_features(mdp))[fl.pairs].T
    mce = mce_irl_convex(mdp, demos, state_features(mdp))
    prob = cp.Problem(cp.Maximize(H), [fl.A_eq @ mu == fl.b_eq, cp.norm1(PhiT @ mu - PhiT @ mh) <= mce.eps])
    prob.solve(solver="CLARABEL")
    assert mce.entropy == pytest.approx(prob.value, rel=1e-6)
    assert causal_entropy(fl.to_full(mu.value)) == pytest.approx(prob.value, rel=1e-6)


def test_exact_matching_to_demonstrations_is_infeasible_and_bad_input_is_named():
    mdp, demos = _grid(4, 2)
    mu_hat = empirical_occupancy(mdp, demos)
    phi = state_features(mdp)
    with pytest.raises(InfeasibleError, match="use eps='min'"):
        mce_irl_convex(mdp, mu_hat, phi)  # an occupancy array means exact matching by default
    relaxed = mce_irl_convex(mdp, mu_hat, phi, eps="min")
    assert relaxed.eps_min > 0 and len(relaxed.certificates) == 2
    fixed = mce_irl_convex(mdp, mu_hat, phi, eps=2 * relaxed.eps_min)
    assert fixed.entropy >= relaxed.entropy - 1e-9  # a larger budget: more entropy
    for bad in ("max", -1.0, np.inf):
        with pytest.raises(ModelError, match="eps must be"):
            mce_irl_convex(mdp, mu_hat, phi, eps=bad)
    with pytest.raises(ModelError, match="eps_slack must be a positive number"):
        mce_irl_convex(mdp, demos, phi, eps_slack=0.0)
    for bad in (-0.1, np.nan, "x"):
        with pytest.raises(ModelError, match="lam must be"):
            gail_tabular(mdp, demos, lam=bad)
    with pytest.raises(ModelError, match="nothing to imitate"), pytest.warns(UserWarning, match="mu_hat is zero"):
        gail_tabular(mdp, np.zeros_like(mu_hat))
    with pytest.raises(ModelError, match=r"mu_hat must have shape \(S, A\)"):
        gail_tabular(mdp, mu_hat.ravel())
    with pytest.warns(UserWarning, match=r"lam = 0.3 >= log 2 / \(2 log A\) = 0.215"):
        long = gail_tabular(mdp, demos, lam=0.3)  # SSP, 5 actions: entropy outgrows the JS cost per step
    assert long.episode_length > 1e3 * empirical_occupancy(mdp, demos).sum()
    mdp10, demos10 = _grid(10, 7)
    with pytest.raises(InfeasibleError, match=r"use lam < log 2 / \(2 log A\) = 0.215"), pytest.warns(UserWarning):
        gail_tabular(mdp10, demos10, lam=1.0)
    proj = gail_tabular(mdp, demos, lam=0.0)  # the JS projection: no entropy cones, no reward
    assert proj.reward is None and proj.js <= gail_tabular(mdp, demos, lam=0.1).js + 1e-9


def test_maxent_gaps_short_demonstrations_ridge_and_stall():
    mdp, phi, Phi, mu_t, pi_exp = _soft_expert()
    rng = np.random.default_rng(0)
    demos = sample_trajectories(mdp, pi_exp, 50, rng=rng, max_steps=4)
    cut = [d for d in demos if not d.terminated]
    assert cut
    with pytest.raises(DataError, match="shorter than horizon = 10 and did not terminate"):
        maxent_irl(mdp, demos, phi, horizon=10)
    full = sample_trajectories(mdp, pi_exp, 200, rng=rng)
    with pytest.warns(UserWarning, match="the ridge l2 = 0.1 leaves the feature expectations"):
        maxent_irl(mdp, full, phi, l2=0.1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tight = maxent_irl(mdp, mu_t, phi, grad_tol=1e-15, max_iter=500)
    assert not tight.converged and tight.iterations < 500  # stops at its floor instead of max_iter
    assert any("stalled" in str(w.message) or "line search" in str(w.message) for w in caught)
    # a finite-horizon occupancy target (the forward pass of a known reward) is matched over the horizon
    R = np.asarray(Phi @ np.array([-1.0, -2.0, 0.5])).reshape(mdp.n_states, mdp.n_actions)
    target = soft_occupancy(mdp, R, horizon=10)
    fit = maxent_irl(mdp, target, phi, horizon=10, grad_tol=1e-9)
    assert fit.converged and np.allclose(Phi.T @ fit.mu.ravel(), Phi.T @ target.ravel(), atol=1e-8)
    assert isinstance(Trajectory, type)


def test_a_failed_discounted_solve_names_the_scaling_problem(monkeypatch):
    import clarabel

    mdp, demos = _grid(3, 0, gamma=0.9)

    def stalls(p, inner, max_iter, verbose, step=0.99):
        return _FakeSol(clarabel.SolverStatus.InsufficientProgress, np.zeros(p.c.size), np.zeros(p.b.size)), \
            "InsufficientProgress"

    monkeypatch.setattr(conic, "_clarabel_once", stalls)
    for run in (lambda: gail_tabular(mdp, demos), lambda: mce_irl_convex(mdp, demos, state_features(mdp))):
        with pytest.raises(SolverError, match="absorbing state that collects most of the occupancy") as exc:
            run()
        assert exc.value.status == Status.NUMERICAL and exc.value.reason == "InsufficientProgress"
