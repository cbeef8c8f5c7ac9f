"""One input convention, one default backend, one objective sign and short printouts for every method."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from safeopt.envs import GridWorld
from safeopt.errors import ModelError
from safeopt.imitation import (
    demonstration_occupancy,
    distribution_matching,
    empirical_occupancy,
    gail_tabular,
    imitate_l1,
    lpal,
    max_margin,
    mce_irl_convex,
    sample_trajectories,
    state_features,
)
from safeopt.mdp import solve_dual_lp, solve_primal_lp, value_iteration
from safeopt.safety import safe_imitation_lp
from safeopt.solvers import DEFAULT_BACKEND, solve_lp


@pytest.fixture(scope="module")
def world():
    grid = GridWorld(4, 4)
    mdp = grid.to_mdp(grid.random_reward(np.random.default_rng(5)))
    expert = solve_dual_lp(mdp).policy
    demos = sample_trajectories(mdp, expert, 30, rng=np.random.default_rng(6))
    return mdp, demos


METHODS = {
    "distribution_matching": lambda mdp, d: distribution_matching(mdp, d),
    "imitate_l1": lambda mdp, d: imitate_l1(mdp, d, state_features(mdp)),
    "lpal": lambda mdp, d: lpal(mdp, d, state_features(mdp, sign=-1)),
    "max_margin": lambda mdp, d: max_margin(mdp, d, state_features(mdp), rng=np.random.default_rng(0)),
    "mce_irl_convex": lambda mdp, d: mce_irl_convex(mdp, d, state_features(mdp), eps="min"),
    "gail_tabular": lambda mdp, d: gail_tabular(mdp, d),
}


@pytest.mark.parametrize("name", sorted(METHODS))
def test_demonstrations_and_occupancy_target_give_the_same_result(world, name):
    mdp, demos = world
    mu_hat = empirical_occupancy(mdp, demos)
    a, b = METHODS[name](mdp, demos), METHODS[name](mdp, mu_hat)
    np.testing.assert_allclose(a.mu, b.mu, atol=1e-9)
    assert a.objective == pytest.approx(b.objective, abs=1e-9)


def test_demonstration_occupancy_forms(world):
    mdp, demos = world
    mu_hat = empirical_occupancy(mdp, demos)
    np.testing.assert_array_equal(demonstration_occupancy(mdp, demos), mu_hat)
    np.testing.assert_array_equal(demonstration_occupancy(mdp, tuple(demos)), mu_hat)
    np.testing.assert_array_equal(demonstration_occupancy(mdp, mu_hat), mu_hat)
    with pytest.raises(ModelError, match=r"mu_hat"):
        demonstration_occupancy(mdp, np.ones((2, 2)))


def test_one_default_backend():
    assert DEFAULT_BACKEND == "auto"
    for fn in (solve_lp, solve_dual_lp, solve_primal_lp, safe_imitation_lp, imitate_l1, distribution_matching,
               lpal):
        assert inspect.signature(fn).parameters["backend"].default == DEFAULT_BACKEND, fn.__name__


def test_objective_and_certificate_agree(world):
    mdp, demos = world
    for which in (solve_dual_lp, solve_primal_lp):
        res = which(mdp)
        assert res.to_dict()["objective"] == res.objective
        # the LP optimum is sum mu R = d0 . V (SSP), with the sign of the reward
        assert res.objective == pytest.approx(float((res.mu * mdp.R).sum()), abs=1e-7)
    res = solve_dual_lp(mdp)
    assert res.to_dict()["program_objective"] == pytest.approx(-res.objective, rel=1e-6)
    assert res.certificate.primal_objective == res.to_dict()["program_objective"]
    for name in ("imitate_l1", "lpal", "mce_irl_convex", "gail_tabular"):
        r = METHODS[name](mdp, demos)
        assert r.to_dict()["objective"] == r.objective, name
        assert r.to_dict()["program_objective"] == r.certificate.primal_objective, name


def test_printing_a_result_is_short(world):
    mdp, demos = world
    results = [solve_dual_lp(mdp), value_iteration(mdp, tol=1e-8)] + [f(mdp, demos) for f in METHODS.values()]
    for res in results:
        text = repr(res)
        assert len(text) < 900 and "\n" not in text, type(res).__name__
        assert text.startswith(type(res).__name__ + "(")
        assert "objective=" in text or "bound=" in text
        assert "<array" in text  # arrays shown by shape, not by content
    assert str(results[0]) == repr(results[0])
    assert "<LPSolution>" in repr(results[0])
    assert repr(results[0].solution).startswith("LPSolution(solver='clarabel'")
