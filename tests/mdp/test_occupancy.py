"""Thesis Theorems 3.1.1 and 3.1.2 (occupancy <-> policy), discounted and episodic."""

import importlib
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeopt import ModelError
from safeopt.envs import GridWorld
from safeopt.mdp import (
    flow_constraints,
    occupancy,
    policy_evaluation,
    policy_from_occupancy,
    proper_policy,
    solve_dual_lp,
    state_occupancy,
)
from safeopt.testing import random_policy
from tests.support.problems import unit_cost_gridworld
from tests.support.strategies import mdps, ssp_mdps

FAST = settings(max_examples=40, deadline=None)


@FAST
@given(mdps(), st.integers(0, 2**32 - 1))
def test_occupancy_satisfies_flow_and_is_nonnegative(mdp, seed):
    """Theorem 3.1.1: a policy's occupancy lies in the flow polytope (and is a measure)."""
    pi = random_policy(np.random.default_rng(seed), mdp.n_states, mdp.n_actions)
    # Theorem 4 on the unclipped solve: the solution of the flow equations is itself >= 0
    rho = state_occupancy(mdp, pi)
    assert np.all(rho >= 0), f"the flow solve has negative entries: min {rho.min():.3g}"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no clipping repair was needed
        mu = occupancy(mdp, pi)
    np.testing.assert_array_equal(mu, rho[:, None] * pi)  # mu is rho * pi, nothing clipped
    F = flow_constraints(mdp)
    assert mu.shape == (mdp.n_states, mdp.n_actions)
    assert F.residual(mu) <= 1e-9 * max(1.0, mu.sum())
    assert np.all(mu[mdp.terminal] == 0)
    # the LP objective of the occupancy equals the policy's value from d0 (the thesis's scaling)
    scale = 1.0 if mdp.is_episodic else 1.0 - mdp.gamma
    assert np.isclose((mu * mdp.R).sum(), scale * mdp.d0 @ policy_evaluation(mdp, pi), atol=1e-9, rtol=1e-9)
    if not mdp.is_episodic:
        assert np.isclose(mu.sum(), 1.0)


@FAST
@given(mdps(), st.integers(0, 2**32 - 1))
def test_policy_from_occupancy_recovers_the_policy(mdp, seed):
    """Theorem 3.1.2 (one direction): pi is recovered on every state of positive occupancy."""
    pi = random_policy(np.random.default_rng(seed), mdp.n_states, mdp.n_actions)
    mu = occupancy(mdp, pi)
    back = policy_from_occupancy(mdp, mu)
    visited = mu.sum(axis=1) > 1e-12
    np.testing.assert_allclose(back[visited], pi[visited], atol=1e-8)


@FAST
@given(mdps(), st.integers(0, 2**32 - 1))
def test_feasible_occupancy_is_the_occupancy_of_its_policy(mdp, seed):
    """Theorem 3.1.2: for feasible mu, occupancy(policy_from_occupancy(mu)) == mu.

    Random feasible points: convex combinations of occupancies of random policies.
    """
    rng = np.random.default_rng(seed)
    mus = [occupancy(mdp, random_policy(rng, mdp.n_states, mdp.n_actions)) for _ in range(3)]
    w = rng.dirichlet(np.ones(3))
    mu = sum(wi * m for wi, m in zip(w, mus))
    assert flow_constraints(mdp).residual(mu) <= 1e-9 * max(1.0, mu.sum())
    pi = policy_from_occupancy(mdp, mu)
    np.testing.assert_allclose(occupancy(mdp, pi), mu, atol=1e-8 * max(1.0, mu.sum()))


def test_lp_vertex_gives_a_deterministic_policy_and_argmax_rule():
    g = GridWorld()
    mdp = g.to_mdp(g.random_reward(np.random.default_rng(3)))
    res = solve_dual_lp(mdp, backend="highs-ds")  # simplex: a vertex of the polytope
    pi_det = policy_from_occupancy(mdp, res.mu, rule="argmax")
    assert pi_det.shape == (mdp.n_states,)
    np.testing.assert_allclose(occupancy(mdp, pi_det), res.mu, atol=1e-8)


def test_unvisited_states_get_the_documented_default_or_the_fill():
    ref = unit_cost_gridworld(start=0)
    g, mdp = ref.grid, ref.mdp
    pi = np.full(g.n_states, 3)  # always down: column 0 only, never reaches the terminal corner
    pi[g.state(4, 0):] = 0  # bottom row: right, towards the terminal
    mu = occupancy(mdp, pi)
    unvisited = mu.sum(axis=1) == 0
    assert unvisited.any()
    back = policy_from_occupancy(mdp, mu)
    np.testing.assert_allclose(back[unvisited], 1.0 / 5)
    assert np.all(policy_from_occupancy(mdp, mu, rule="argmax")[unvisited] == 0)
    fill = proper_policy(mdp)
    filled = policy_from_occupancy(mdp, mu, rule="argmax", fill=fill)
    np.testing.assert_array_equal(filled[unvisited], fill[unvisited])


@settings(max_examples=10, deadline=None)
@given(ssp_mdps(max_states=20))
def test_ssp_flow_has_rows_only_for_transient_states(mdp):
    F = flow_constraints(mdp)
    A_eq, b_eq = F  # unpacks as (A_eq, b_eq)
    assert A_eq.shape == (mdp.transient.size, mdp.transient.size * mdp.n_actions)
    np.testing.assert_array_equal(F.states, mdp.transient)
    np.testing.assert_allclose(b_eq, mdp.d0[mdp.transient])


def test_bad_mu_and_improper_policy_raise():
    mdp = unit_cost_gridworld().mdp
    with pytest.raises(ModelError, match="mu must have shape"):
        policy_from_occupancy(mdp, np.ones((3, 5)))
    with pytest.raises(ModelError, match="is negative"):
        policy_from_occupancy(mdp, -np.ones((25, 5)))
    with pytest.raises(ModelError, match="rule must be"):
        policy_from_occupancy(mdp, np.ones((25, 5)), rule="softmax")
    with pytest.raises(ModelError, match="improper from state"):
        occupancy(mdp, np.full(25, 4))  # always stay


def test_a_clipped_occupancy_is_a_reported_repair(monkeypatch):
    """If the flow solve ever returned negative entries, occupancy() clips them and says so (count and
    magnitude), never silently."""
    occ = importlib.import_module("safeopt.mdp.occupancy")  # the module (safeopt.mdp.occupancy is the function)

    grid = GridWorld()
    mdp = grid.to_mdp(grid.random_reward(np.random.default_rng(3)))
    pi = random_policy(np.random.default_rng(4), mdp.n_states, mdp.n_actions)
    rho = occ.state_occupancy(mdp, pi)
    bad = rho.copy()
    bad[[1, 5]] = [-2.5e-13, -7e-3]
    monkeypatch.setattr(occ, "state_occupancy", lambda mdp_, pi_: bad.copy())
    with pytest.warns(RuntimeWarning, match=r"2 negative state occupancies \(the most negative -0\.007"):
        mu = occ.occupancy(mdp, pi)
    assert np.all(mu[[1, 5]] == 0)
    keep = np.ones(mdp.n_states, bool)
    keep[[1, 5]] = False
    np.testing.assert_array_equal(mu[keep], rho[keep, None] * pi[keep])
