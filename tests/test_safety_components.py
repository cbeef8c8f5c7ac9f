"""Artificial reward, safe policy, switching, certificates and the safe LP, each cross-checked."""

import cvxpy as cp
import numpy as np
import pytest

from safeopt.envs.gridworld import GridWorld
from safeopt.imitation.l1 import imitate_l1
from safeopt.imitation.trajectories import sample_trajectories
from safeopt.mdp.lp import solve_dual_lp
from safeopt.mdp.occupancy import flow_constraints, occupancy
from safeopt.mdp.planning import policy_iteration, value_iteration
from safeopt.safety import (
    artificial_reward,
    safe_imitation_lp,
    safe_policy,
    safety_report,
    safety_row,
    switching_policy,
    unsafe_states,
)
from safeopt.testing import random_policy


def _grid(seed=0, n=5, forbidden=None):
    g = GridWorld(n, n, forbidden=forbidden)
    return g, g.to_mdp(g.random_reward(np.random.default_rng(seed)))


def test_artificial_reward_follows_eq_4_13():
    g, mdp = _grid()
    R = artificial_reward(mdp, g.forbidden_mask, z=2.0, alpha=7.0)
    assert R.shape == (25, 5)
    assert np.all(R[g.terminal_mask] == 0.0)
    assert np.all(R[g.forbidden_mask] == -14.0)
    assert np.all(R[~g.forbidden_mask & ~g.terminal_mask] == -2.0)


def test_safe_policy_is_optimal_for_the_artificial_reward():
    g, mdp = _grid(forbidden=[(0, 4), (2, 2)])
    sp_ = safe_policy(mdp, g.forbidden_mask, alpha=50.0)
    art = mdp.with_rewards(sp_.reward)
    vi = value_iteration(art, tol=1e-10)
    lp = solve_dual_lp(art)
    np.testing.assert_allclose(sp_.planning.V, vi.V, atol=1e-8)
    assert float(art.d0 @ sp_.planning.V) == pytest.approx(lp.objective, rel=1e-6)
    assert sp_.planning.bound < 1e-6


def test_larger_alpha_is_no_less_safe_on_the_grid():
    g, mdp = _grid(n=6)
    fails = [safety_report(mdp, safe_policy(mdp, g.forbidden_mask, alpha=a).policy, g.forbidden_mask)
             .failure_from_d0 for a in (1.0, 10.0, 100.0, 1000.0)]
    assert all(b <= a + 1e-12 for a, b in zip(fails, fails[1:]))


def test_switching_policy_mixes_deterministic_and_stochastic():
    g, mdp = _grid()
    unsafe = unsafe_states(mdp, g.forbidden_mask, 0.05)
    pi_il = random_policy(np.random.default_rng(1), 25, 5)
    pi_safe = safe_policy(mdp, g.forbidden_mask).policy
    sw = switching_policy(pi_il, pi_safe, unsafe)
    assert sw.shape == (25, 5)
    for s in range(25):
        if unsafe.mask[s]:
            assert sw[s, pi_safe[s]] == 1.0 and sw[s].sum() == 1.0
        else:
            np.testing.assert_array_equal(sw[s], pi_il[s])
    det = switching_policy(np.zeros(25, dtype=int), pi_safe, unsafe.mask)
    np.testing.assert_array_equal(det, np.where(unsafe.mask, pi_safe, 0))
    assert unsafe.states.tolist() == np.flatnonzero(unsafe.mask).tolist()
    assert np.all((unsafe.margin >= 0) == unsafe.mask)


def test_certificate_matches_monte_carlo():
    g, mdp = _grid(seed=3)
    F = g.forbidden_mask
    pi = random_policy(np.random.default_rng(2), 25, 5, concentration=2.0)
    cert = safety_report(mdp, pi, F)
    n = 20_000
    trajs = sample_trajectories(mdp, pi, n, rng=np.random.default_rng(4), max_steps=5000)
    assert not any(t.truncated for t in trajs)
    failed = np.array([F[t.states].any() for t in trajs], dtype=float)
    entries = np.array([np.sum(F[t.states] & ~np.r_[False, F[t.states][:-1]]) for t in trajs], dtype=float)
    visits = np.array([F[t.states[:-1]].sum() for t in trajs], dtype=float)
    lengths = np.array([len(t) for t in trajs], dtype=float)
    for sample, exact in ((failed, cert.failure_from_d0), (entries, cert.entries_from_d0),
                          (visits, cert.visits_from_d0), (lengths, cert.episode_length_from_d0)):
        assert abs(sample.mean() - exact) <= 4.5 * sample.std() / np.sqrt(n) + 1e-12
    assert cert.is_proper and cert.improper_states.size == 0
    assert cert.residual < 1e-10 and cert.bound < 1e-10
    assert cert.summary()["failure_from_d0"] == cert.failure_from_d0


def test_certificate_of_an_improper_policy_reports_infinite_counts():
    g = GridWorld(3, 3, slip=0.0)
    mdp = g.to_mdp(g.random_reward(np.random.default_rng(0)))
    stay = np.full(9, 4)  # STAY forever: never terminates, never fails except from F
    cert = safety_report(mdp, stay, g.forbidden_mask)
    assert not cert.is_proper
    assert np.isinf(cert.expected_episode_length[0]) and cert.expected_episode_length[8] == 0.0
    assert cert.failure_probability[0] == 0.0 and cert.failure_probability[2] == 1.0


def _cvxpy_reference(mdp, mu_hat, Phi, F, delta):
    """The same program written directly in cvxpy (independent of safeopt's LP assembly)."""
    fl = flow_constraints(mdp)
    c, c0 = safety_row(mdp, F)
    x = cp.Variable(fl.n_variables, nonneg=True)
    PhiT = Phi[fl.pairs].T
    obj = cp.norm1(PhiT @ x - PhiT @ mu_hat.ravel()[fl.pairs])
    cons = [fl.A_eq @ x == fl.b_eq, c0 + c.ravel()[fl.pairs] @ x <= delta]
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver=cp.CLARABEL)
    return prob.value


def test_safe_lp_matches_a_direct_cvxpy_formulation_and_imitate_l1():
    g, mdp = _grid(seed=5)
    F = g.forbidden_mask
    safe_start = np.where(F | g.terminal_mask, 0.0, 1.0)
    mdp = mdp.with_initial(safe_start / safe_start.sum())
    expert = policy_iteration(mdp).policy
    trajs = sample_trajectories(mdp, expert, 100, rng=np.random.default_rng(6))
    from safeopt.imitation.empirical import empirical_occupancy

    mu_hat = empirical_occupancy(mdp, trajs)
    Phi = np.random.default_rng(7).normal(size=(25 * 5, 6))
    for phi in (None, Phi):
        Phi_dense = np.eye(125) if phi is None else Phi
        unconstrained = imitate_l1(mdp, mu_hat, np.eye(125) if phi is None else phi)
        free = safe_imitation_lp(mdp, mu_hat, phi, F, 1.0)
        assert free.objective == pytest.approx(unconstrained.l1_optimum, rel=1e-5, abs=1e-7)
        delta = 0.5 * (free.min_achievable + free.safety_value)
        assert free.safety_value > free.min_achievable + 1e-3
        res = safe_imitation_lp(mdp, mu_hat, phi, F, delta, margin=0.0)
        ref = _cvxpy_reference(mdp, mu_hat, Phi_dense, F, delta)
        assert res.objective == pytest.approx(ref, rel=1e-5, abs=1e-7)
        assert res.safety.failure_from_d0 <= delta + 1e-9
        assert res.objective >= free.objective - 1e-7  # the row can only cost imitation quality
        assert len(res.solutions) == 3 and all(s.duality_gap < 1e-6 for s in res.solutions)


def test_safe_lp_visits_bound_is_more_conservative():
    g, mdp = _grid(seed=8)
    F = g.forbidden_mask
    mu_hat = occupancy(mdp, policy_iteration(mdp).policy)
    ent = safe_imitation_lp(mdp, mu_hat, None, F, 0.08, count="entries")
    vis = safe_imitation_lp(mdp, mu_hat, None, F, 0.08, count="visits")
    assert vis.objective >= ent.objective - 1e-7
    assert vis.safety.visits_from_d0 <= 0.08 + 1e-9
    assert vis.count == "visits" and ent.count == "entries"
