"""Value iteration, policy iteration, the primal LP and the dual LP agree; bounds are real bounds."""


import numpy as np
import pytest
from hypothesis import given, settings

from safeopt import MDP, ModelError
from safeopt.envs import GridWorld
from safeopt.mdp import (
    bellman_residual,
    check_every_policy_proper,
    check_termination_reachable,
    expected_episode_length,
    is_proper,
    policy_evaluation,
    policy_iteration,
    proper_policy,
    q_values,
    solve_dual_lp,
    solve_primal_lp,
    value_iteration,
)
from safeopt.testing import random_policy
from tests.support.problems import positive_self_loop_ssp, unit_cost_gridworld
from tests.support.strategies import discounted_mdps, mdps, ssp_mdps

FAST = settings(max_examples=30, deadline=None)


def same_value_policy(mdp, policy, V_star, atol=1e-6):
    """A policy is optimal up to ties iff its exact value equals V*."""
    np.testing.assert_allclose(policy_evaluation(mdp, policy), V_star, atol=atol, rtol=1e-7)


@FAST
@given(mdps())
def test_vi_pi_and_both_lps_agree(mdp):
    pi = policy_iteration(mdp)
    vi = value_iteration(mdp, tol=1e-9)
    np.testing.assert_allclose(vi.V, pi.V, atol=1e-6)
    same_value_policy(mdp, vi.policy, pi.V)
    for solve in (solve_dual_lp, solve_primal_lp):
        res = solve(mdp, backend="clarabel")
        np.testing.assert_allclose(res.V[mdp.d0 > 0], pi.V[mdp.d0 > 0], atol=1e-6, rtol=1e-6)
        scale = 1.0 if mdp.is_episodic else 1.0 - mdp.gamma
        assert res.objective == pytest.approx(scale * mdp.d0 @ pi.V, abs=1e-6, rel=1e-6)
        # primal and dual objectives agree to the reported gap
        s = res.solution
        assert s.duality_gap <= s.tol and s.primal_residual <= s.tol and s.dual_residual <= s.tol


@FAST
@given(mdps(max_states=30))
def test_two_lp_backends_agree(mdp):
    a = solve_dual_lp(mdp, backend="clarabel")
    b = solve_dual_lp(mdp, backend="highs")
    c = solve_dual_lp(mdp, backend="structured")
    d = solve_dual_lp(mdp, backend="ipm")
    assert a.objective == pytest.approx(b.objective, abs=1e-6, rel=1e-6)
    assert d.objective == pytest.approx(b.objective, abs=1e-6, rel=1e-6)
    assert c.objective == pytest.approx(b.objective, abs=1e-9, rel=1e-9)
    # each policy is optimal (same value as PI) up to ties
    V = policy_iteration(mdp).V
    for r in (a, b, c, d):
        same_value_policy(mdp, r.policy, V)


@FAST
@given(discounted_mdps())
def test_discounted_vi_bound_holds(mdp):
    V_star = policy_iteration(mdp).V
    for tol in (1e-2, 1e-5):
        vi = value_iteration(mdp, tol=tol)
        err = np.max(np.abs(vi.V - V_star))
        assert vi.bound <= tol
        assert err <= vi.bound + 1e-12


@FAST
@given(ssp_mdps())
def test_ssp_vi_bound_holds(mdp):
    V_star = policy_iteration(mdp).V
    vi = value_iteration(mdp, tol=1e-6)
    assert vi.bound <= 1e-6
    assert np.max(np.abs(vi.V - V_star)) <= vi.bound + 1e-12


def test_vi_is_not_off_by_a_constant():
    """The peer defect: a span-based stop returns V + const. Here V is within its bound of V*."""
    g = GridWorld(10, 10)
    mdp = g.to_mdp(g.random_reward(np.random.default_rng(0)), gamma=0.99)
    V_star = policy_iteration(mdp).V
    vi = value_iteration(mdp, tol=1e-4)
    assert np.max(np.abs(vi.V - V_star)) <= 1e-4
    assert bellman_residual(mdp, vi.V) <= 1e-4


@pytest.mark.parametrize("slip", [0.0, 0.3])
@pytest.mark.parametrize("N", [5, 12])
def test_gridworld_all_methods_agree(N, slip):
    g = GridWorld(N, N, slip=slip)
    mdp = g.to_mdp(g.random_reward(np.random.default_rng(N)))
    pi = policy_iteration(mdp)
    assert is_proper(mdp, pi.policy)
    vi = value_iteration(mdp, tol=1e-9)
    np.testing.assert_allclose(vi.V, pi.V, atol=1e-6)
    for backend in ("clarabel", "highs", "cvxpy", "structured", "ipm"):
        for solve in (solve_dual_lp, solve_primal_lp):
            r = solve(mdp, backend=backend)
            np.testing.assert_allclose(r.V, pi.V, atol=1e-6, rtol=1e-7)
            same_value_policy(mdp, r.policy, pi.V)


def test_stochastic_and_deterministic_evaluation_agree():
    g = GridWorld()
    mdp = g.to_mdp(g.random_reward(np.random.default_rng(1)))
    det = proper_policy(mdp)
    onehot = np.eye(5)[det]
    np.testing.assert_allclose(policy_evaluation(mdp, det), policy_evaluation(mdp, onehot))
    pi = random_policy(np.random.default_rng(2), 25, 5)
    V = policy_evaluation(mdp, pi)
    Q = q_values(mdp, V)
    np.testing.assert_allclose((pi * Q).sum(axis=1)[mdp.transient], V[mdp.transient], atol=1e-10)


def test_improper_policies_are_detected_and_reported():
    ref = unit_cost_gridworld()
    g, mdp = ref.grid, ref.mdp
    stay = np.full(g.n_states, 4)
    assert not is_proper(mdp, stay)
    with pytest.raises(ModelError, match="improper from state"):
        policy_evaluation(mdp, stay)
    with pytest.raises(ModelError, match="improper from state"):
        policy_iteration(mdp, initial_policy=stay)
    with pytest.raises(ModelError, match="expected episode length is infinite"):
        expected_episode_length(mdp, stay)
    with pytest.raises(ModelError, match="some policy never terminates from state"):
        check_every_policy_proper(mdp)
    check_termination_reachable(mdp)  # a proper policy exists
    L = expected_episode_length(mdp, proper_policy(mdp))
    assert L[g.state(0, 0)] == pytest.approx(8.0)  # Manhattan distance to the far corner


def test_no_proper_policy_is_reported_with_the_states():
    P = np.zeros((3, 1, 3))
    P[0, 0, 1] = 1.0
    P[1, 0, 0] = 1.0  # 0 <-> 1 forever
    P[2, 0, 2] = 1.0
    mdp = MDP.from_dense(P, np.array([[-1.0], [-1.0], [0.0]]), np.array([1.0, 0, 0]), 1.0,
                         np.array([False, False, True]))
    with pytest.raises(ModelError, match=r"no policy reaches a terminal state from state\(s\) 0, 1"):
        check_termination_reachable(mdp)
    with pytest.raises(ModelError, match="no proper policy exists"):
        proper_policy(mdp)
    with pytest.raises(ModelError, match=r"no policy reaches a terminal state from state\(s\) 0, 1"):
        policy_iteration(mdp)


def test_improper_policy_with_positive_reward_loop_is_reported_clearly():
    mdp = positive_self_loop_ssp()
    # decided up front on the graph (a +0.5 self-loop is a nonnegative-reward end component), the same
    # ModelError from every planner, naming the state
    msg = r"SSP assumptions fail at state\(s\) 0: .* reward >= 0"
    with pytest.raises(ModelError, match=msg):
        policy_iteration(mdp)
    with pytest.raises(ModelError, match=msg):
        value_iteration(mdp)
    for backend in ("clarabel", "highs", "structured"):
        with pytest.raises(ModelError, match=msg):
            solve_dual_lp(mdp, backend=backend)


def test_vi_input_errors():
    g = GridWorld()
    mdp = g.to_mdp(g.random_reward(np.random.default_rng(1)))
    with pytest.raises(ModelError, match="tol must be a finite number > 0"):
        value_iteration(mdp, tol=0.0)
    with pytest.raises(ModelError, match="V0 must have shape"):
        value_iteration(mdp, V0=np.zeros(3))
    with pytest.raises(ModelError, match="V must have shape"):
        q_values(mdp, np.zeros(3))
