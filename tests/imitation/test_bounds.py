"""The theorem bounds of the imitation layer, reproduced (the proofs in proofs/ name these tests).

Every bound is checked against the EXACT expert occupancy ``mu_exp`` (a sparse solve from the expert's
policy), with values of the returned policies computed by policy evaluation, so a wrong policy extraction
fails the tests too. Worst cases over reward families are taken in closed form, not sampled.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from safeopt.envs import GridWorld
from safeopt.imitation import (
    distribution_matching,
    empirical_occupancy,
    feature_matrix,
    imitate_l1,
    inner_maximiser,
    lpal,
    max_margin,
    random_features,
    sample_trajectories,
    state_features,
)
from safeopt.mdp import occupancy, policy_evaluation, value_iteration
from safeopt.solvers import LinearProgram, solve_lp
from safeopt.testing import random_mdp, random_policy
from tests.support.problems import negative_ssp

SETTINGS = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def J(mdp, policy, R) -> float:
    """``sum_{s,a} mu_pi(s, a) R(s, a)`` by policy evaluation: ``(1 - gamma) d0 . V`` (discounted,
    matching the normalised occupancy) or ``d0 . V`` (SSP)."""
    R = np.asarray(R, dtype=float).reshape(mdp.n_states, mdp.n_actions).copy()
    R[mdp.terminal] = 0.0  # the SSP occupancy vanishes there (and the model requires it)
    factor = 1.0 if mdp.is_episodic else 1.0 - mdp.gamma
    return factor * float(mdp.d0 @ policy_evaluation(mdp.with_rewards(R), policy))


@st.composite
def problems(draw):
    """A random MDP (S <= 30, discounted or SSP), a stochastic expert and a number of demonstrations."""
    seed = draw(st.integers(0, 2**31 - 1))
    S = draw(st.integers(3, 30))
    A = draw(st.integers(2, 4))
    episodic = draw(st.booleans())
    rng = np.random.default_rng(seed)
    if episodic:
        mdp = negative_ssp(rng, S, A, n_terminal=max(1, S // 10))
    else:
        mdp = random_mdp(rng, S, A, gamma=draw(st.sampled_from([0.8, 0.9])))
    expert = random_policy(rng, S, A, concentration=0.5)
    n = draw(st.sampled_from([5, 20, 100, 400]))
    max_steps = None if episodic else 120
    demos = sample_trajectories(mdp, expert, n, rng=rng, max_steps=max_steps)
    return mdp, expert, demos, rng


def _mu_hat(mdp, demos):
    return empirical_occupancy(mdp, demos)


# ---------------------------------------------------------------------------------------------- eq. 4.8
@SETTINGS
@given(st.integers(1, 40), st.integers(0, 2**31 - 1))
def test_dual_norm_identity(k, seed):
    """Eq. 4.8: max_{||w||_inf <= 1} w . beta = ||beta||_1, the inner problem solved by an LP solver."""
    rng = np.random.default_rng(seed)
    beta = rng.normal(size=k) * rng.choice([1e-3, 1.0, 1e3])
    beta[rng.random(k) < 0.2] = 0.0
    for backend in ("clarabel", "highs"):
        sol = solve_lp(LinearProgram(-beta, lb=-1.0, ub=1.0), backend=backend)
        assert -sol.objective == pytest.approx(np.abs(beta).sum(), rel=1e-7, abs=1e-9)
        assert sol.duality_gap <= 1e-7
    w = inner_maximiser(beta)
    assert np.all(np.abs(w) <= 1.0)
    assert w @ beta == pytest.approx(np.abs(beta).sum(), rel=1e-12)


def test_dual_norm_identity_adversary_of_imitate_l1():
    """The adversary w* that imitate_l1 returns attains the dual norm at the returned mu."""
    rng = np.random.default_rng(3)
    mdp = negative_ssp(rng, 12, 3)
    demos = sample_trajectories(mdp, random_policy(rng, 12, 3), 30, rng=rng)
    phi = random_features(rng, mdp, 5)
    res = imitate_l1(mdp, empirical_occupancy(mdp, demos), phi)
    beta = feature_matrix(mdp, phi).T @ (res.mu - empirical_occupancy(mdp, demos)).ravel()
    assert np.all(np.abs(res.adversary) <= 1.0)
    # entries of beta at the solver's noise level (<= 1e-9) take the dual's value, which is also optimal
    assert res.adversary @ beta == pytest.approx(np.abs(beta).sum(), rel=1e-9, abs=1e-8)
    assert res.objective == pytest.approx(np.abs(beta).sum(), rel=1e-12)


# ---------------------------------------------------------------------------------------------- eq. 3.19
@SETTINGS
@given(problems())
def test_distribution_matching_bound(problem):
    """Eq. 3.19: with eps = ||mu_exp - mu_hat||_1, |J_R(pi_DM) - J_R(pi_exp)| <= 2 eps for every |R| <= 1.

    The worst reward is R* = sign(mu_DM - mu_exp) (closed form), mu_DM the exact occupancy of the
    extracted policy; both values are computed by policy evaluation.
    """
    mdp, expert, demos, _ = problem
    mu_exp = occupancy(mdp, expert)
    mu_hat = _mu_hat(mdp, demos)
    eps = np.abs(mu_exp - mu_hat).sum()
    res = distribution_matching(mdp, mu_hat)
    assert res.objective <= eps + 1e-7 * (1 + mu_exp.sum())  # mu_exp is feasible (eq. 3.20)
    mu_dm = occupancy(mdp, res.policy)
    R_worst = np.sign(mu_dm - mu_exp)
    gap = abs(J(mdp, res.policy, R_worst) - J(mdp, expert, R_worst))
    assert gap == pytest.approx(np.abs(mu_dm - mu_exp).sum(), rel=1e-6, abs=1e-9)
    assert gap <= 2 * eps + 1e-6 * (1 + mu_exp.sum())


# ---------------------------------------------------------------------------------------------- eq. 4.10
@SETTINGS
@given(problems(), st.integers(1, 8))
def test_minimax_feature_bound(problem, k):
    """Analogue of 4.10: eps = ||Phi^T (mu_exp - mu_hat)||_1 gives |J_w(pi_IL) - J_w(pi_exp)| <= 2 eps for all
    ||w||_inf <= 1; J_w by policy evaluation of the extracted policy, at the closed-form worst w and at
    random w."""
    mdp, expert, demos, rng = problem
    phi = random_features(rng, mdp, k)
    Phi = feature_matrix(mdp, phi)
    mu_exp = occupancy(mdp, expert)
    mu_hat = _mu_hat(mdp, demos)
    eps = np.abs(Phi.T @ (mu_exp - mu_hat).ravel()).sum()
    res = imitate_l1(mdp, mu_hat, phi)
    tol = 1e-5 * (1 + np.abs(Phi.T @ mu_exp.ravel()).sum())
    assert res.objective <= eps + tol
    assert res.value_gap_bound(eps) <= 2 * eps + tol
    mu_il = occupancy(mdp, res.policy)
    w_worst = np.sign(Phi.T @ (mu_il - mu_exp).ravel())
    for w in [w_worst, *rng.uniform(-1, 1, size=(3, k))]:
        R = np.asarray(Phi @ w)
        gap = abs(J(mdp, res.policy, R) - J(mdp, expert, R))
        assert gap <= 2 * eps + tol


def test_minimax_feature_bound_on_gridworld():
    """The same bound on the thesis's 5x5 gridworld with the optimal expert and 16 random features."""
    rng = np.random.default_rng(0)
    grid = GridWorld()
    mdp = grid.to_mdp(grid.random_reward(rng))
    expert = value_iteration(mdp).policy
    mu_exp = occupancy(mdp, expert)
    for n in (10, 100, 1000):
        mu_hat = empirical_occupancy(mdp, sample_trajectories(mdp, expert, n, rng=rng))
        phi = random_features(rng, mdp, 16)
        Phi = feature_matrix(mdp, phi)
        eps = np.abs(Phi.T @ (mu_exp - mu_hat).ravel()).sum()
        res = imitate_l1(mdp, mu_hat, phi)
        mu_il = occupancy(mdp, res.policy)
        w = np.sign(Phi.T @ (mu_il - mu_exp).ravel())
        gap = abs(J(mdp, res.policy, Phi @ w) - J(mdp, expert, Phi @ w))
        assert gap <= 2 * eps + 1e-5 * (1 + mu_exp.sum())


# ---------------------------------------------------------------------------------------------- eq. 3.31
@SETTINGS
@given(problems(), st.integers(2, 6))
def test_feature_expectation_bound(problem, k):
    """Eq. 3.31: ||v(pi) - v_hat||_2 <= t implies |J_w(pi) - w . v_hat| <= t for every ||w||_2 <= 1.

    For max-margin's mixed policy, v(pi) is recomputed from the exact occupancy of the returned policy,
    and the worst unit w = (v(pi) - v_hat) / ||.||_2 is evaluated by policy evaluation. Against the exact
    expert: |J_w(pi) - J_w(pi_exp)| <= t + ||v_hat - v(pi_exp)||_2.
    """
    mdp, expert, demos, rng = problem
    phi = random_features(rng, mdp, k)
    Phi = feature_matrix(mdp, phi)
    mu_hat = _mu_hat(mdp, demos)
    v_hat = Phi.T @ mu_hat.ravel()
    res = max_margin(mdp, mu_hat, phi, eps=1e-6 * (1 + np.abs(v_hat).max()), rng=rng, max_iter=40)
    v_pi = Phi.T @ occupancy(mdp, res.policy).ravel()
    assert np.allclose(v_pi, res.feature_expectations.T @ res.weights, rtol=1e-6, atol=1e-9)
    tol = 1e-6 * (1 + np.abs(v_hat).max())
    assert np.linalg.norm(v_pi - v_hat) <= res.bound + tol
    d = v_pi - v_hat
    w = d / np.linalg.norm(d) if np.linalg.norm(d) > 0 else np.zeros(k)
    assert abs(J(mdp, res.policy, Phi @ w) - w @ v_hat) <= res.bound + tol
    v_exp = Phi.T @ occupancy(mdp, expert).ravel()
    for u in [w, *(u / np.linalg.norm(u) for u in rng.normal(size=(3, k)))]:
        gap = abs(J(mdp, res.policy, Phi @ u) - J(mdp, expert, Phi @ u))
        assert gap <= res.bound + np.linalg.norm(v_hat - v_exp) + tol
    # a growing hull only gets closer (up to the QP's accuracy)
    assert np.all(np.diff(res.margins) <= 1e-5 * (1 + res.margins[0]))


# ----------------------------------------------------------------------------------- eps ~ n^(-1/2)
def test_gap_shrinks_with_demonstrations():
    """eps = ||mu_exp - mu_hat||_1 shrinks like n^(-1/2): the fitted log-log slope over n = 30 .. 3000
    episodes (mean of 6 seeds each) lies in [-0.62, -0.38]; the DM value gap shrinks with it."""
    grid = GridWorld()
    rng = np.random.default_rng(11)
    mdp = grid.to_mdp(grid.random_reward(rng))
    expert = random_policy(rng, mdp.n_states, mdp.n_actions, concentration=2.0)
    mu_exp = occupancy(mdp, expert)
    ns = np.array([30, 100, 300, 1000, 3000])
    eps = []
    for n in ns:
        eps.append(np.mean([
            np.abs(empirical_occupancy(mdp, sample_trajectories(mdp, expert, int(n), rng=rng)) - mu_exp).sum()
            for _ in range(6)
        ]))
    slope = np.polyfit(np.log(ns), np.log(eps), 1)[0]
    assert -0.62 <= slope <= -0.38, f"fitted slope {slope:.3f}"
    gaps = []
    for n in (30, 3000):
        res = distribution_matching(mdp, empirical_occupancy(mdp, sample_trajectories(mdp, expert, n, rng=rng)))
        gaps.append(np.abs(occupancy(mdp, res.policy) - mu_exp).sum())
    assert gaps[1] < gaps[0]


# ---------------------------------------------------------------------------------------------- eq. 3.24
@SETTINGS
@given(problems(), st.integers(1, 6))
def test_lpal_feature_margin(problem, k):
    """LPAL (Theorem 3c): the returned policy's feature expectations (from its exact occupancy) are at least
    the expert's empirical ones plus beta, feature by feature; beta >= the exact expert's own margin >= -eps;
    and the conclusion, with eps = max_i |v_E,i - v_hat_i| computed from the exact expert occupancy:
    J_w(mu_L) >= J_w(mu_exp) + beta - eps >= J_w(mu_exp) - 2 eps for every w in the simplex."""
    mdp, expert, demos, rng = problem
    phi = -random_features(rng, mdp, k)  # costs: bounded LP in an SSP
    Phi = feature_matrix(mdp, phi)
    mu_hat = _mu_hat(mdp, demos)
    res = lpal(mdp, mu_hat, phi)
    v_hat = Phi.T @ mu_hat.ravel()
    v_pi = Phi.T @ occupancy(mdp, res.policy).ravel()
    tol = 1e-6 * (1 + np.abs(v_hat).max())
    assert np.all(v_pi >= v_hat + res.beta - tol)
    assert np.allclose(res.margins, v_pi - v_hat, atol=tol)
    v_exp = Phi.T @ occupancy(mdp, expert).ravel()
    assert res.beta >= np.min(v_exp - v_hat) - tol  # the expert's occupancy is feasible
    eps = float(np.max(np.abs(v_exp - v_hat)))
    assert res.beta >= -eps - tol
    # J_w(mu) = w . v(mu) is linear in w, so its worst case over the simplex is at a vertex (closed form)
    worst = float(np.min(v_pi - v_exp))
    assert worst >= res.beta - eps - tol
    assert worst >= -2 * eps - tol
    # and at sampled interior w, with both values by policy evaluation of the reward R = Phi w
    for w in np.random.default_rng(k).dirichlet(np.ones(k), size=4):
        R = Phi @ w
        j_l, j_e = J(mdp, res.policy, R), J(mdp, expert, R)
        assert j_l >= j_e + res.beta - eps - tol
        assert j_l >= j_e - 2 * eps - tol


def test_lpal_feature_margin_gridworld_state_costs():
    """On the gridworld with one-hot state cost features, every convex combination of state costs is no
    worse for LPAL's policy than for the demonstrations, by the margin beta."""
    rng = np.random.default_rng(2)
    grid = GridWorld()
    mdp = grid.to_mdp(grid.random_reward(rng))
    expert = value_iteration(mdp).policy
    mu_hat = empirical_occupancy(mdp, sample_trajectories(mdp, expert, 200, rng=rng))
    phi = state_features(mdp, sign=-1)
    res = lpal(mdp, mu_hat, phi)
    Phi = sp.csr_matrix(phi)
    v_pi = Phi.T @ occupancy(mdp, res.policy).ravel()
    assert np.all(v_pi >= Phi.T @ mu_hat.ravel() + res.beta - 1e-6)
