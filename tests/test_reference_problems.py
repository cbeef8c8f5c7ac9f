"""The reference problems in ``tests/support/problems.py`` have the answers they state, checked by plain
arithmetic and by SciPy's HiGHS (not by safeopt), so that the tests built on them check safeopt against
something independent of it."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize as so

from tests.support.problems import (
    four_state_ssp,
    infeasible_lp,
    negative_ssp,
    reference_lps,
    simplex_lp,
    special_qp2s,
    two_state_cycle,
    unbounded_lp,
    unconstrained_qp,
    unit_cost_gridworld,
)


def _linprog(lp):
    A_eq = lp.A_eq if lp.A_eq.shape[0] else None
    A_ub = lp.A_ub if lp.A_ub.shape[0] else None
    return so.linprog(lp.c, A_ub=A_ub, b_ub=lp.b_ub if A_ub is not None else None, A_eq=A_eq,
                      b_eq=lp.b_eq if A_eq is not None else None, bounds=np.column_stack([lp.lb, lp.ub]),
                      method="highs")


def _bellman_residual(mdp, V):
    """max over transient states of |max_a (R + P V) - V|; V is (S,)."""
    Q = mdp.R + (mdp.P @ V).reshape(mdp.n_states, mdp.n_actions)
    return float(np.abs(Q.max(axis=1) - V)[~mdp.terminal].max())


def test_the_four_state_ssp_values_satisfy_the_bellman_equation():
    ref = four_state_ssp()
    assert _bellman_residual(ref.mdp, ref.V_star) == 0.0 and ref.V_star[ref.mdp.terminal].tolist() == [0.0]


def test_the_unit_cost_gridworld_values_are_the_shortest_paths():
    ref = unit_cost_gridworld()
    assert _bellman_residual(ref.mdp, ref.V_star) == 0.0
    assert ref.V_star[ref.grid.state(0, 0)] == -8.0 and ref.V_star[ref.mdp.terminal].tolist() == [0.0]
    assert unit_cost_gridworld(start=3).mdp.d0.tolist() == np.eye(25)[3].tolist()


def test_the_negative_mean_cycle_has_the_stated_values():
    assert _bellman_residual(two_state_cycle((0.5, -1.0)), np.array([-0.5, -1.0, 0.0])) == 0.0


def test_a_negative_ssp_has_strictly_negative_rewards_and_terminal_states():
    mdp = negative_ssp(np.random.default_rng(0), 9, 3, n_terminal=2)
    R = mdp.R[~mdp.terminal]
    assert mdp.terminal[-2:].all() and not mdp.terminal[:-2].any()
    assert np.all(R >= -1.0) and np.all(R <= -0.1)


@pytest.mark.parametrize("ref", [*reference_lps(), simplex_lp(), simplex_lp(7)], ids=lambda ref: ref.name)
def test_the_reference_lps_have_the_stated_objective(ref):
    res = _linprog(ref.lp)
    assert res.status == 0
    if ref.objective is not None:
        assert res.fun == pytest.approx(ref.objective, abs=1e-9)


def test_the_infeasible_and_unbounded_lps_are_what_they_say():
    assert _linprog(infeasible_lp()).status == 2 and _linprog(infeasible_lp(5)).status == 2
    assert _linprog(unbounded_lp()).status == 3


@pytest.mark.parametrize("q", [*special_qp2s(), unconstrained_qp()], ids=lambda q: q.name)
def test_the_reference_qps_have_the_stated_answer(q):
    """Optimal: a* is feasible and KKT holds with nonnegative multipliers on the active rows (NNLS).
    Infeasible: the smallest uniform relaxation t of G a <= h + t is positive (and the stated one)."""
    W = np.eye(2) if q.W is None else q.W
    if q.status == "optimal":
        slack = q.h - q.G @ q.a_star
        assert np.all(slack >= -1e-12)
        active = np.abs(slack) <= 1e-12 * (1 + np.abs(q.h))
        grad = 2 * W @ (q.a_star - q.a0)
        if active.any():
            lam, residual = so.nnls(q.G[active].T, -grad)
            assert residual <= 1e-9
        else:
            assert np.allclose(grad, 0.0)
        return
    rows = q.G.shape[0]
    res = so.linprog([0.0, 0.0, 1.0], A_ub=np.column_stack([q.G, -np.ones(rows)]), b_ub=q.h,
                     bounds=[(None, None)] * 3, method="highs")
    assert res.status == 0 and res.fun > 1e-9
    if q.infeasibility is not None:
        assert res.fun == pytest.approx(q.infeasibility, abs=1e-12)
