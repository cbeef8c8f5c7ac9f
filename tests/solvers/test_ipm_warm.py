"""The interior-point method's warm start and primal polish: same certified optimum, checked guesses."""

from __future__ import annotations

import numpy as np
import pytest

from safeopt.envs import GridWorld
from safeopt.errors import SolverError
from safeopt.mdp.occupancy import flow_constraints
from safeopt.solvers import LinearProgram, rhs_scale, solve_lp
from safeopt.solvers import ipm_backend as ipm


def _flow_lp(N: int, seed: int, *, boxes: bool = False) -> LinearProgram:
    """``min c . mu`` over the SSP flow polytope of an N x N gridworld (c random in [1, 2], rhs max 1);
    with ``boxes`` every variable also gets a (slack) upper bound and one inequality row is added."""
    rng = np.random.default_rng(seed)
    grid = GridWorld(N, N)
    fl = flow_constraints(grid.to_mdp(grid.random_reward(rng)))
    b = fl.b_eq / rhs_scale(fl.b_eq)
    c = 1.0 + rng.random(fl.n_variables)
    if not boxes:
        return LinearProgram(c, A_eq=fl.A_eq, b_eq=b)
    ub = np.full(fl.n_variables, 10.0 * N * N)
    return LinearProgram(c, A_eq=fl.A_eq, b_eq=b, A_ub=np.ones((1, fl.n_variables)), b_ub=[20.0 * N * N], ub=ub)


@pytest.mark.parametrize("boxes", [False, True])
def test_a_warm_start_reaches_the_same_certified_optimum_as_the_cold_one_and_two_other_backends(boxes):
    lp = _flow_lp(8, 0, boxes=boxes)
    cold = solve_lp(lp, backend="ipm")
    rng = np.random.default_rng(1)
    # a nearby guess (the optimum perturbed), and a poor one (a constant point, zero duals)
    guesses = [(cold.x * (1 + 0.1 * rng.random(lp.n)), cold.y_eq * 0.9, cold.y_ub),
               (np.ones(lp.n), np.zeros(lp.m_eq), np.zeros(lp.m_ub))]
    refs = [solve_lp(lp, backend=b) for b in ("clarabel", "highs")]
    for guess in guesses:
        warm = solve_lp(lp, backend="ipm", ipm_options={"start": guess})
        assert warm.certificate.accepted() and warm.certificate.reason.endswith("(warm start)")
        for ref in (cold, *refs):
            assert warm.objective == pytest.approx(ref.objective, rel=1e-7)
    # under "auto" the warm start reaches the ipm (chosen from 2,000 variables on) and is ignored by Clarabel
    big = _flow_lp(22, 2)
    auto = solve_lp(big, ipm_options={"start": (np.ones(big.n), np.zeros(big.m_eq), np.zeros(0))})
    assert auto.solver == "ipm" and auto.certificate.reason.endswith("(warm start)")
    assert solve_lp(lp, backend="clarabel", ipm_options={"start": guesses[1]}).objective == \
        pytest.approx(cold.objective, rel=1e-7)


def test_a_bad_warm_start_is_a_clear_error():
    lp = _flow_lp(4, 0)
    for start, word in (((np.ones(lp.n - 1), np.zeros(lp.m_eq), np.zeros(0)), "x must be"),
                        ((np.ones(lp.n), np.full(lp.m_eq, np.nan), np.zeros(0)), "NaN"),
                        ((np.ones(lp.n), np.zeros(lp.m_eq)), "tuple")):
        with pytest.raises(SolverError, match=word):
            ipm.solve(lp, start=start)


def test_the_polish_removes_the_primal_residual_of_an_early_stop():
    lp = _flow_lp(10, 3)
    ref = solve_lp(lp, backend="clarabel")
    loose = solve_lp(lp, backend="ipm", tol=1e-3, inner_tol=1e-4)
    polished = solve_lp(lp, backend="ipm", tol=1e-3, inner_tol=1e-4, polish=True)
    assert polished.primal_residual < 1e-12 < loose.primal_residual
    assert polished.iterations == loose.iterations
    assert polished.objective == pytest.approx(ref.objective, rel=1e-3)
    assert polished.duality_gap <= 1e-3
