"""MaxEnt IRL, max-margin and tabular behavioural cloning."""

from __future__ import annotations

import numpy as np
import pytest

from safeopt.envs import GridWorld
from safeopt.errors import ModelError, SolverError
from safeopt.imitation import (
    Trajectory,
    behavioral_cloning_tabular,
    empirical_occupancy,
    feature_matrix,
    max_margin,
    maxent_irl,
    project_onto_hull,
    random_features,
    sample_trajectories,
    soft_policy,
    state_features,
)
from safeopt.imitation.maxent import finite_horizon_soft_policy
from safeopt.mdp import MDP, is_proper, occupancy, value_iteration
from safeopt.testing import random_mdp, random_policy


def _ssp(seed=0, S=12, A=3):
    rng = np.random.default_rng(seed)
    return random_mdp(rng, S, A, gamma=1.0, n_terminal=2, reward_range=(-1, -0.1)), rng


# ------------------------------------------------------------------------------------------ MaxEnt
def test_soft_policy_satisfies_the_soft_bellman_equation():
    for mdp in (_ssp()[0], random_mdp(np.random.default_rng(1), 10, 3, gamma=0.9)):
        R = mdp.R
        pi, V = soft_policy(mdp, R)
        Q = R + mdp.gamma * (mdp.P @ V).reshape(mdp.n_states, mdp.n_actions)
        lse = np.log(np.exp(Q).sum(axis=1))
        T = mdp.transient if mdp.is_episodic else np.arange(mdp.n_states)
        assert np.allclose(V[T], lse[T], atol=1e-9)
        assert np.allclose(pi.sum(axis=1), 1.0)
        assert np.allclose(pi[T], np.exp(Q[T] - lse[T, None]), atol=1e-9)


def test_finite_horizon_soft_policy_tends_to_the_stationary_one():
    mdp = random_mdp(np.random.default_rng(2), 8, 2, gamma=0.8)
    pi_t, V0 = finite_horizon_soft_policy(mdp, mdp.R, 200)
    pi, V = soft_policy(mdp, mdp.R)
    assert pi_t.shape == (200, 8, 2)
    assert np.allclose(pi_t[0], pi, atol=1e-8) and np.allclose(V0, V, atol=1e-8)


@pytest.mark.parametrize("horizon", [None, 15])
def test_maxent_recovers_a_soft_expert_and_matches_features(horizon):
    """Demonstrations from the soft-optimal policy of a known reward w_true . phi: the fit matches the
    demonstrated features (gradient tolerance) and its policy is close to the expert's."""
    mdp, rng = _ssp(3, S=10, A=3)
    phi = random_features(rng, mdp, 3)
    Phi = feature_matrix(mdp, phi)
    w_true = np.array([-1.0, -2.0, 0.5])
    R = np.asarray(Phi @ w_true).reshape(10, 3)
    R[mdp.terminal] = 0.0
    if horizon is None:
        expert, _ = soft_policy(mdp, R)
        demos = sample_trajectories(mdp, expert, 3000, rng=rng)
    else:
        pi_t, _ = finite_horizon_soft_policy(mdp, R, horizon)
        demos = _sample_time_dependent(mdp, pi_t, 3000, rng)
    res = maxent_irl(mdp, demos, phi, horizon=horizon, grad_tol=1e-7)
    assert res.converged and res.gradient_norm <= 1e-7
    v_hat = Phi.T @ empirical_occupancy(mdp, demos, horizon=horizon).ravel()
    assert np.allclose(Phi.T @ res.mu.ravel(), v_hat, atol=1e-6)
    assert np.all(np.diff(res.dual_history) >= -1e-10)  # the line search only ascends
    assert res.log_likelihood[-1] >= res.log_likelihood[0]
    assert np.allclose(res.w, w_true, atol=0.35)
    if horizon is None:
        assert res.policy.shape == (10, 3)
    else:
        assert res.policy.shape == (horizon, 10, 3)


def _sample_time_dependent(mdp, pi_t, n, rng):
    out = []
    H = pi_t.shape[0]
    for _ in range(n):
        s = rng.choice(mdp.n_states, p=mdp.d0)
        states, actions = [s], []
        for t in range(H):
            if mdp.terminal[s]:
                break
            a = rng.choice(mdp.n_actions, p=pi_t[t, s])
            s = rng.choice(mdp.n_states, p=mdp.P[s * mdp.n_actions + a].toarray().ravel())
            states.append(s)
            actions.append(a)
        out.append(Trajectory(states, actions, terminated=bool(mdp.terminal[s]), truncated=not mdp.terminal[s]))
    return out


def test_maxent_discounted_with_l2_and_unvisited_features():
    grid = GridWorld()
    rng = np.random.default_rng(0)
    mdp = grid.to_mdp(grid.random_reward(rng))
    demos = sample_trajectories(mdp, value_iteration(mdp).policy, 30, rng=rng)
    with pytest.warns(UserWarning, match="the ridge l2 = 0.01 leaves the feature expectations"):
        res = maxent_irl(mdp, demos, state_features(mdp), l2=1e-2)
    assert res.converged
    assert is_proper(mdp, res.policy)
    with pytest.warns(UserWarning, match="maxent_irl stopped after 2 iterations"):
        stopped = maxent_irl(mdp, demos, state_features(mdp), max_iter=2)
    assert not stopped.converged


def test_maxent_bad_input_and_divergence():
    mdp, rng = _ssp()
    demos = sample_trajectories(mdp, random_policy(rng, 12, 3), 5, rng=rng)
    phi = random_features(rng, mdp, 2)
    with pytest.raises(ModelError, match="horizon must be a positive"):
        maxent_irl(mdp, demos, phi, horizon=0)
    with pytest.raises(ModelError, match="l2 must be >= 0"):
        maxent_irl(mdp, demos, phi, l2=-1.0)
    with pytest.raises(ModelError, match=r"w0 must have shape \(2,\)"):
        maxent_irl(mdp, demos, phi, w0=np.zeros(3))
    # a state whose action 0 loops forever: with zero reward the entropy bonus makes the soft value infinite
    P = np.zeros((2, 2, 2))
    P[0, 0, 0] = 1.0
    P[0, 1, 1] = 1.0
    P[1, :, 1] = 1.0
    loop = MDP.from_dense(P, [[-1.0, -1.0], [0.0, 0.0]], [1.0, 0.0], 1.0, [False, True])
    with pytest.raises(ModelError, match="soft"):
        maxent_irl(loop, [Trajectory([0, 1], [1], terminated=True)], np.ones((4, 1)), w0=np.zeros(1))
    fitted = maxent_irl(loop, [Trajectory([0, 1], [1], terminated=True)], np.ones((4, 1)))  # default w0 < 0
    assert fitted.w[0] < 0
    pi, _ = soft_policy(loop, [[-5.0, -1.0], [0.0, 0.0]])  # negative enough: finite
    assert pi[0, 1] > pi[0, 0]


# ------------------------------------------------------------------------------------------ max-margin
def test_projection_qp_agrees_across_solvers_and_with_vertices():
    rng = np.random.default_rng(0)
    V = rng.normal(size=(5, 3))
    v_hat = rng.normal(size=3)
    lam_c, d_c, cert = project_onto_hull(V, v_hat, solver="clarabel")
    lam_d, d_d, _ = project_onto_hull(V, v_hat, solver="daqp")
    assert d_c == pytest.approx(d_d, rel=1e-6)
    assert lam_c.sum() == pytest.approx(1.0) and np.all(lam_c >= 0)
    assert d_c <= min(np.linalg.norm(V - v_hat, axis=1)) + 1e-12
    assert cert.gap <= 1e-6 and cert.primal_residual <= 1e-6 and cert.accepted()
    inside = V.T @ np.full(5, 0.2)
    assert project_onto_hull(V, inside)[1] == pytest.approx(0.0, abs=1e-5)
    with pytest.raises(SolverError, match="not installed"):
        project_onto_hull(V, v_hat, solver="no-such-solver")


def test_max_margin_reaches_a_feasible_expert():
    """With v_hat the exact expert's feature expectations (achievable), the margin falls below eps."""
    mdp = random_mdp(np.random.default_rng(5), 10, 3, gamma=0.9)
    rng = np.random.default_rng(1)
    phi = random_features(rng, mdp, 3)
    expert = value_iteration(mdp.with_rewards(np.asarray(feature_matrix(mdp, phi) @ [1.0, -1.0, 0.5])
                                              .reshape(10, 3))).policy
    mu_exp = occupancy(mdp, expert)
    res = max_margin(mdp, mu_exp, phi, eps=1e-4, rng=rng, max_iter=50)
    assert res.converged and res.bound <= 1e-4 + 1e-9
    assert res.weights.shape == (res.policies.shape[0],) and res.weights.sum() == pytest.approx(1.0)
    assert res.policies.shape[1:] == (10, 3)
    assert res.reward_weights.shape == (res.policies.shape[0] - 1, 3)


def test_max_margin_bad_input():
    mdp, rng = _ssp()
    phi = random_features(rng, mdp, 2)
    mu = occupancy(mdp, random_policy(rng, 12, 3))
    with pytest.raises(ModelError, match="rng must be"):
        max_margin(mdp, mu, phi, rng=1)
    with pytest.raises(ModelError, match="eps must be > 0"):
        max_margin(mdp, mu, phi, eps=0.0, rng=rng)
    with pytest.warns(UserWarning, match="max_margin stopped after 1 policies"):
        res = max_margin(mdp, mu, phi, eps=1e-12, rng=rng, max_iter=1)
    assert not res.converged


# ------------------------------------------------------------------------------------------ BC
def test_behavioral_cloning_copies_visited_states_and_documents_the_rest():
    grid = GridWorld()
    rng = np.random.default_rng(0)
    mdp = grid.to_mdp(grid.random_reward(rng))
    expert = value_iteration(mdp).policy
    demos = sample_trajectories(mdp, expert, 3, rng=rng)
    res = behavioral_cloning_tabular(mdp, demos)
    v = res.visited
    assert np.all(res.policy[v].argmax(axis=1) == expert[v]) and np.allclose(res.policy[v].max(axis=1), 1.0)
    assert np.allclose(res.policy[~v], 1.0 / 5)
    assert res.counts.sum() == sum(len(t) for t in demos)
    assert res.objective == pytest.approx(0.0)  # deterministic expert: every demonstrated action has pi = 1
    proper = behavioral_cloning_tabular(mdp, demos, unvisited="proper")
    assert is_proper(mdp, proper.policy)
    fixed = behavioral_cloning_tabular(mdp, demos, unvisited=np.full(25, 3))
    assert np.all(fixed.policy[~v].argmax(axis=1) == 3)
    assert res.episode_length == pytest.approx(occupancy(mdp, res.policy).sum())
    with pytest.raises(ModelError, match="unvisited must be"):
        behavioral_cloning_tabular(mdp, demos, unvisited="nearest")
    disc = grid.to_mdp(grid.random_reward(rng), gamma=0.9)
    with pytest.raises(ModelError, match="SSPs only"):
        behavioral_cloning_tabular(disc, sample_trajectories(disc, expert, 2, rng=rng, max_steps=10),
                                   unvisited="proper")
