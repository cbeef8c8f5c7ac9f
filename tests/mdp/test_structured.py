"""The structured backend's parts: one factor per policy (values and visits), policy iteration's early stop,
and the structured solve of any flow LP, cross-checked against the interior-point backends."""

from __future__ import annotations

import numpy as np
import pytest

from safeopt.envs import GridWorld
from safeopt.errors import ModelError
from safeopt.mdp import occupancy, policy_evaluation, policy_iteration, proper_policy
from safeopt.mdp.lp import dual_lp, solve_dual_lp, solve_flow_lp_structured
from safeopt.mdp.occupancy import flow_constraints
from safeopt.mdp.planning import policy_system, solved_policy_iteration
from safeopt.solvers import LinearProgram, rhs_scale, solve_lp


def _grid(n=12, seed=0, **kw):
    g = GridWorld(n, n, **kw)
    return g.to_mdp(g.random_reward(np.random.default_rng(seed)))


@pytest.mark.parametrize("discounted", [False, True])
def test_one_factor_gives_the_values_and_the_occupancy(discounted):
    mdp = _grid()
    if discounted:
        mdp = type(mdp)(mdp.P, mdp.R, mdp.d0, 0.9, mdp.terminal)
    pi = proper_policy(mdp) if not discounted else np.argmax(mdp.R, axis=1)
    system = policy_system(mdp, pi)
    stochastic = mdp.as_stochastic_policy(pi)
    np.testing.assert_allclose(system.values(), policy_evaluation(mdp, stochastic), rtol=1e-10, atol=1e-10)
    d = mdp.d0 if not discounted else (1.0 - mdp.gamma) * mdp.d0
    np.testing.assert_allclose(system.visits(d), occupancy(mdp, pi).sum(axis=1), rtol=1e-10, atol=1e-12)


def test_early_stop_is_within_its_residual_and_the_exact_iteration_agrees():
    g = GridWorld(40, 40)
    mdp = g.to_mdp(-np.ones((g.n_rows * g.n_cols, 5)))  # least episode length: many near-ties
    exact = policy_iteration(mdp)
    early, system = solved_policy_iteration(mdp, stop_rtol=1e-9)
    assert early.iterations < exact.iterations
    assert early.residual <= 1e-9 * (1.0 + np.max(np.abs(mdp.R)))
    assert np.max(np.abs(early.V - exact.V)) <= early.bound + 1e-9
    np.testing.assert_allclose(early.V, exact.V, rtol=1e-7)
    np.testing.assert_array_equal(system.policy, early.policy)


def test_structured_planning_lp_agrees_with_every_lp_backend():
    mdp = _grid(10, seed=3)
    ref = solve_dual_lp(mdp, backend="structured")
    assert ref.certificate.accepted() and ref.weighted.certificate.accepted()
    for backend in ("ipm", "clarabel", "highs"):
        res = solve_dual_lp(mdp, backend=backend)
        assert res.objective == pytest.approx(ref.objective, rel=1e-7)
        np.testing.assert_allclose(res.V, ref.V, rtol=1e-6, atol=1e-6)


def test_any_flow_lp_is_solved_by_policy_iteration_and_matches_the_lp_backends():
    mdp = _grid(10, seed=4)
    F = flow_constraints(mdp)
    rng = np.random.default_rng(1)
    c = rng.uniform(0.5, 2.0, F.pairs.size)  # a positive cost per pair: an SSP with negative rewards
    w = 0.5 * (F.b_eq / rhs_scale(F.b_eq) + 1.0)  # positive on every row: the duals are unique
    lp = LinearProgram(c, A_eq=F.A_eq, b_eq=w)
    sol = solve_flow_lp_structured(mdp, lp, flow=F)
    assert sol.certificate.accepted() and sol.solver == "structured"
    assert np.all(sol.reduced_costs >= -1e-8)  # the duals V* are dual feasible on every pair
    for backend in ("ipm", "clarabel", "highs"):
        other = solve_lp(lp, backend=backend)
        assert other.objective == pytest.approx(sol.objective, rel=1e-7)
        np.testing.assert_allclose(other.y_eq, sol.y_eq, rtol=1e-5, atol=1e-5)


def test_a_flow_lp_of_another_shape_is_refused():
    mdp = _grid(5)
    lp = dual_lp(mdp)
    bad = LinearProgram(lp.c, A_eq=lp.A_eq, b_eq=lp.b_eq, ub=1.0)
    with pytest.raises(ModelError, match="flow polytope"):
        solve_flow_lp_structured(mdp, bad)
