"""Planning results are optimal on EVERY state, not only on d0's reach: V, Q and the greedy policy of each
planner (VI, both LPs on every backend) against policy iteration, on MDPs in which d0 misses states."""

import numpy as np
import pytest
from hypothesis import example, given, settings

from safeopt.mdp import (
    occupancy,
    policy_evaluation,
    policy_iteration,
    q_values,
    solve_dual_lp,
    solve_primal_lp,
    value_iteration,
)
from safeopt.solvers import available_backends
from safeopt.testing import random_mdp
from tests.support.problems import four_state_ssp
from tests.support.strategies import hide_states, mdps_missing_d0

BACKENDS = [*available_backends(), "structured"]
SOLVES = (solve_dual_lp, solve_primal_lp)


def assert_optimal_on_every_state(mdp, res, V_star, *, atol=1e-6):
    """``res`` (a planning or LP result) has V, Q and a greedy policy optimal on every state."""
    np.testing.assert_allclose(res.V, V_star, atol=atol, rtol=1e-6)
    Q_star = q_values(mdp, V_star)
    np.testing.assert_allclose(q_values(mdp, res.V), Q_star, atol=atol, rtol=1e-6)
    pol = np.asarray(res.policy)
    best = Q_star.max(axis=1)
    chosen = Q_star[np.arange(mdp.n_states), pol]
    assert np.all(chosen >= best - atol * (1 + np.abs(best))), "the policy is not greedy for V* on some state"
    np.testing.assert_allclose(policy_evaluation(mdp, pol), V_star, atol=atol, rtol=1e-6)


def assert_lp_result_consistent(mdp, res, V_star):
    """The LP result's fields agree with each other and with its certificates."""
    np.testing.assert_allclose(res.Q, q_values(mdp, res.V), atol=1e-12, rtol=0)
    np.testing.assert_allclose(res.policy_value, policy_evaluation(mdp, res.policy), atol=1e-9, rtol=1e-9)
    np.testing.assert_allclose(res.mu, occupancy(mdp, res.policy), atol=1e-9, rtol=1e-9)
    assert np.max(np.abs(res.V - V_star)) <= res.bound + 1e-9
    for s in (res.solution, res.weighted):
        assert max(s.primal_residual, s.dual_residual, s.duality_gap) <= s.tol
    assert np.all(res.weight > 0)
    scale = 1.0 if mdp.is_episodic else 1.0 - mdp.gamma
    assert res.objective == pytest.approx(scale * mdp.d0 @ V_star, abs=1e-6, rel=1e-6)
    assert float((res.mu * mdp.R).sum()) == pytest.approx(res.objective, abs=1e-6, rel=1e-6)


@pytest.mark.parametrize("solve", SOLVES, ids=["dual", "primal"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_four_state_example_is_exact_on_every_state(backend, solve):
    ref = four_state_ssp()
    mdp = ref.mdp
    pi = policy_iteration(mdp)
    np.testing.assert_allclose(pi.V, ref.V_star, atol=1e-12)
    res = solve(mdp, backend=backend)
    assert_optimal_on_every_state(mdp, res, pi.V, atol=1e-7)
    assert_lp_result_consistent(mdp, res, pi.V)
    np.testing.assert_array_equal(res.policy, [0, 0, 0, 0])
    assert res.bound <= 1e-6


@pytest.mark.filterwarnings("ignore:SSP rewards are not strictly negative")
@settings(max_examples=25, deadline=None)
@given(mdps_missing_d0())
@example(four_state_ssp().mdp)
def test_every_planner_matches_policy_iteration_on_every_state(mdp):
    assert np.any(mdp.d0[~mdp.terminal] == 0)  # d0 misses states
    pi = policy_iteration(mdp)
    vi = value_iteration(mdp, tol=1e-9)
    assert_optimal_on_every_state(mdp, vi, pi.V)
    for backend in BACKENDS:
        for solve in SOLVES:
            res = solve(mdp, backend=backend)
            assert_optimal_on_every_state(mdp, res, pi.V)
            assert_lp_result_consistent(mdp, res, pi.V)


def test_hidden_states_are_really_unreachable_from_d0():
    """The generator's promise: d0's reach misses the hidden states, under every policy."""
    rng = np.random.default_rng(3)
    for episodic in (True, False):
        base = random_mdp(rng, 8, 2, gamma=1.0 if episodic else 0.9, n_terminal=1 if episodic else 0)
        mdp = hide_states(rng, base, 3)
        uniform = np.full((8, 2), 0.5)
        rho = occupancy(mdp, uniform).sum(axis=1)
        hidden = np.flatnonzero(~mdp.terminal)[:3]
        np.testing.assert_array_equal(rho[hidden], 0.0)
