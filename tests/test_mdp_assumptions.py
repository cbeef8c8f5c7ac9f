"""SSPs whose assumptions fail are refused up front, on the graph, by every planner (VI, PI, both LPs on
every backend), with a ModelError naming the states; value iteration never spins; the planning LPs'
infeasible verdicts are never taken at their word."""

import time

import numpy as np
import pytest

from safeopt import MDP, InfeasibleError, ModelError, SolverError
from safeopt.envs import GridWorld
from safeopt.mdp import (
    almost_sure_termination,
    check_ssp_assumptions,
    doomed_start_states,
    policy_iteration,
    solve_dual_lp,
    solve_primal_lp,
    value_iteration,
)
from safeopt.mdp.planning import _ssp_checkpoint
from safeopt.solvers import BACKENDS, available_backends
from safeopt.solvers.backend_answer import BackendAnswer
from safeopt.solvers.status import Status

BACKENDS_ALL = [*available_backends(), "structured"]


def planners(mdp):
    """Every planner of the layer, as (name, thunk)."""
    yield "value_iteration", lambda: value_iteration(mdp)
    yield "policy_iteration", lambda: policy_iteration(mdp)
    for backend in BACKENDS_ALL:
        for solve in (solve_dual_lp, solve_primal_lp):
            yield f"{solve.__name__}[{backend}]", lambda s=solve, b=backend: s(mdp, backend=b)


def zero_loop_gridworld() -> MDP:
    """10 x 10 deterministic gridworld, negative rewards except 'stay' in the top-left cell, which costs 0.

    Before: value iteration ran 165 s (100,000 iterations, each rebuilding and re-checking the improper
    greedy policy at residual 0) and then raised; PI and the LPs returned V(0) = -5.7, though staying
    gives 0.
    """
    g = GridWorld(10, 10, slip=0.0)
    mdp = g.to_mdp(g.random_reward(np.random.default_rng(0)))
    R = mdp.R.copy()
    R[0, 4] = 0.0
    return mdp.with_rewards(R)


def two_state_cycle(r_cycle: tuple[float, float]) -> MDP:
    """States 0 <-> 1 by action 0 with rewards ``r_cycle``; action 1 terminates at reward -1."""
    P = np.zeros((3, 2, 3))
    P[0, 0, 1] = P[1, 0, 0] = 1.0
    P[0, 1, 2] = P[1, 1, 2] = 1.0
    P[2, :, 2] = 1.0
    R = np.array([[r_cycle[0], -1.0], [r_cycle[1], -1.0], [0.0, 0.0]])
    return MDP.from_dense(P, R, np.array([1.0, 0.0, 0.0]), 1.0, np.array([False, False, True]))


def test_zero_reward_loop_is_refused_immediately_by_every_planner():
    mdp = zero_loop_gridworld()
    for name, run in planners(mdp):
        t0 = time.perf_counter()
        with pytest.raises(ModelError, match=r"SSP assumptions fail at state\(s\) 0: .*value 0 \(zero-reward loop\)"):
            run()
        assert time.perf_counter() - t0 < 5.0, name  # was 165 s for value iteration


def test_positive_mean_cycle_through_negative_rewards_is_refused():
    """No action of reward >= 0 can be repeated alone, so the graph test passes; the cycle's mean reward
    (+2 - 1) / 2 = 0.5 > 0 is found by the certified mean-payoff LP."""
    mdp = two_state_cycle((2.0, -1.0))
    with pytest.raises(ModelError, match=r"state\(s\) 0, 1: a policy can cycle there forever .* mean reward 0.5"):
        check_ssp_assumptions(mdp)
    for _, run in planners(mdp):
        with pytest.raises(ModelError, match="mean reward 0.5"):
            run()


def test_zero_mean_cycle_is_refused():
    mdp = two_state_cycle((1.0, -1.0))
    with pytest.raises(ModelError, match="cycle there forever"):
        check_ssp_assumptions(mdp)


@pytest.mark.filterwarnings("ignore:SSP rewards are not strictly negative")
def test_negative_mean_cycle_with_a_positive_reward_is_well_posed_and_all_planners_agree():
    mdp = two_state_cycle((0.5, -1.0))  # mean -0.25 < 0: every improper policy has value -inf
    check_ssp_assumptions(mdp)
    V_star = policy_iteration(mdp).V
    np.testing.assert_allclose(V_star, [-0.5, -1.0, 0.0], atol=1e-12)  # 0 -> 1 (+0.5), then terminate
    for _, run in planners(mdp):
        np.testing.assert_allclose(run().V, V_star, atol=1e-6)


def test_vi_stops_at_an_exact_fixed_point_with_an_improper_greedy_policy():
    """The guard inside value iteration (unreachable once the assumptions are checked): at residual 0 an
    improper greedy policy raises at once instead of being re-checked every iteration."""
    mdp = two_state_cycle((0.0, 0.0))
    with pytest.raises(ModelError, match=r"exact fixed point .* improper from state\(s\) 0, 1"):
        _ssp_checkpoint(mdp, np.array([0, 0, 0]), 1, 0.0, 1e-8)
    assert _ssp_checkpoint(mdp, np.array([0, 0, 0]), 1, 1e-3, 1e-8) is None  # not a fixed point: go on


def test_almost_sure_termination_and_empty_flow_polytope():
    """State 1 reaches the terminal state 3 but may fall into the trap 2 under its only action; state 0
    can avoid 1. The polytope is empty iff d0 puts mass on a doomed state."""
    P = np.zeros((4, 2, 4))
    P[0, 0, 3] = 1.0
    P[0, 1, 1] = 1.0
    P[1, :, 3] = P[1, :, 2] = 0.5
    P[2, :, 2] = 1.0
    P[3, :, 3] = 1.0
    R = -np.ones((4, 2))
    R[3] = 0.0
    term = np.array([False, False, False, True])
    mdp = MDP.from_dense(P, R, np.array([1.0, 0.0, 0.0, 0.0]), 1.0, term)
    np.testing.assert_array_equal(almost_sure_termination(mdp), [True, False, False, True])
    assert doomed_start_states(mdp).size == 0
    np.testing.assert_array_equal(doomed_start_states(mdp.with_initial([0.5, 0.5, 0.0, 0.0])), [1])
    for _, run in planners(mdp):  # V is undefined on states 1 and 2: refused, with the states named
        with pytest.raises(ModelError, match=r"no policy reaches a terminal state from state\(s\) 2"):
            run()


def test_a_false_infeasible_verdict_is_a_numerical_failure(monkeypatch):
    """A backend that says 'infeasible' on a feasible planning LP is not believed: SolverError, not
    InfeasibleError, and the message says why the LP is feasible."""

    def liar(lp, *, tol, **_):
        return BackendAnswer(Status.INFEASIBLE, "PrimalInfeasible", None, None, None, 1)

    monkeypatch.setitem(BACKENDS, "liar", (liar, lambda: True, ""))
    g = GridWorld()
    for mdp in (g.to_mdp(g.random_reward(np.random.default_rng(0))),
                g.to_mdp(g.random_reward(np.random.default_rng(0)), gamma=0.9)):
        for solve in (solve_dual_lp, solve_primal_lp):
            with pytest.raises(SolverError, match="numerical failure of the backend") as info:
                solve(mdp, backend="liar")
            assert not isinstance(info.value, InfeasibleError)


def naive_trap(mdp, allowed):
    """The definition, by brute-force rounds: drop states all of whose allowed actions can leave."""
    S, A = mdp.n_states, mdp.n_actions
    C = ~mdp.terminal & allowed.any(axis=1)
    while True:
        leave = ((mdp.P @ (~C).astype(float)) > 0).reshape(S, A)
        keep = (allowed & ~leave).any(axis=1) & C
        if np.array_equal(keep, C):
            return C
        C = keep


@pytest.mark.parametrize("seed", range(12))
def test_trap_search_matches_its_definition(seed):
    """The O(nnz) frontier search of the largest trap equals the brute-force fixed point, on random SSPs
    with self-loops and random allowed-action masks."""
    from safeopt.mdp.properness import _trap
    from safeopt.testing import random_mdp

    rng = np.random.default_rng(seed)
    base = random_mdp(rng, 15, 3, gamma=1.0, n_terminal=1, branching=2)
    P = base.P.tolil()
    for sa in rng.choice(14 * 3, size=12, replace=False):  # some pairs stay put surely
        P.rows[sa], P.data[sa] = [int(sa // 3)], [1.0]
    mdp = MDP(P.tocsr(), base.R, base.d0, 1.0, base.terminal)
    allowed = rng.random((15, 3)) < 0.7
    C, stay = _trap(mdp, allowed)
    np.testing.assert_array_equal(C, naive_trap(mdp, allowed))
    assert np.all(stay.any(axis=1) == C) and not np.any(stay & ~allowed)
