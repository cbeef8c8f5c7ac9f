"""Bad input to the tabular entry points (safeopt.mdp, safeopt.solvers' LP API, safeopt.imitation's
helpers) is a safeopt error that names what is wrong, never a raw exception, a hang or a silent answer."""

import numpy as np
import pytest

from safeopt import DataError, ModelError, SafeoptError
from safeopt.envs import GridWorld
from safeopt.imitation import (
    check_trajectories,
    coordinate_features,
    empirical_occupancy,
    evaluate_policy,
    identity_features,
    inner_maximiser,
    policy_value,
    random_features,
    sample_trajectories,
    state_features,
)
from safeopt.imitation.features import feature_expectations
from safeopt.mdp import (
    almost_sure_termination,
    bellman_residual,
    check_ssp_assumptions,
    doomed_start_states,
    flow_constraints,
    greedy_policy,
    occupancy,
    policy_evaluation,
    policy_from_occupancy,
    policy_iteration,
    proper_policy,
    q_values,
    solve_dual_lp,
    solve_primal_lp,
    state_occupancy,
    value_iteration,
)
from safeopt.safety import avoid_forever_states, end_component_states, reach_probability, safe_policy
from safeopt.solvers import LinearProgram, solve_lp, verified_solution
from safeopt.testing import random_mdp

G = GridWorld()
MDP_ = G.to_mdp(G.random_reward(np.random.default_rng(0)))
S, A = MDP_.n_states, MDP_.n_actions
NAN = float("nan")
DEMOS = sample_trajectories(MDP_, policy_iteration(MDP_).policy, 3, rng=np.random.default_rng(0))
LP1 = LinearProgram(c=[1.0], lb=0.0)

# (kind, call, message) -- kind is what is wrong: a tolerance, a count, a value array, a wrong type, an option
CASES = {
    "vi tol nan": ("tolerance", lambda: value_iteration(MDP_, tol=NAN), "tol must be a finite number > 0"),
    "vi tol inf": ("tolerance", lambda: value_iteration(MDP_, tol=np.inf), "tol must be a finite number > 0"),
    "vi tol str": ("tolerance", lambda: value_iteration(MDP_, tol="x"), "tol must be a finite number > 0"),
    "vi max_iter 0": ("count", lambda: value_iteration(MDP_, max_iter=0), r"max_iter must be an integer >= 1"),
    "vi max_iter 2.5": ("count", lambda: value_iteration(MDP_, max_iter=2.5), r"max_iter must be an integer >= 1"),
    "pi max_iter -3": ("count", lambda: policy_iteration(MDP_, max_iter=-3), r"max_iter must be an integer >= 1"),
    "vi V0 nan": ("values", lambda: value_iteration(MDP_, V0=np.full(S, NAN)), r"V0\[0\] = nan is not finite"),
    "vi V0 str": ("values", lambda: value_iteration(MDP_, V0="abc"), "V0 must be a numeric array"),
    "q V nan": ("values", lambda: q_values(MDP_, np.full(S, NAN)), r"V\[0\] = nan is not finite"),
    "q V str": ("values", lambda: q_values(MDP_, "x"), "V must be a numeric array"),
    "greedy V inf": ("values", lambda: greedy_policy(MDP_, np.full(S, np.inf)), "is not finite"),
    "bellman V nan": ("values", lambda: bellman_residual(MDP_, np.full(S, NAN)), "is not finite"),
    "greedy current range": ("values", lambda: greedy_policy(MDP_, np.zeros(S), current=np.full(S, 9)),
                             r"policy\[0\] = 9 is not an action index"),
    "greedy current shape": ("values", lambda: greedy_policy(MDP_, np.zeros(S), current=np.zeros(3, int)),
                             "current must be a deterministic policy of shape"),
    "pfo atol neg": ("tolerance", lambda: policy_from_occupancy(MDP_, np.zeros((S, A)), atol=-1.0),
                     "atol must be a finite number >= 0"),
    "pfo atol nan": ("tolerance", lambda: policy_from_occupancy(MDP_, np.zeros((S, A)), atol=NAN),
                     "atol must be a finite number >= 0"),
    "dual tol 0": ("tolerance", lambda: solve_dual_lp(MDP_, tol=0.0), "tol must be a finite number > 0"),
    "primal tol nan": ("tolerance", lambda: solve_primal_lp(MDP_, tol=NAN), "tol must be a finite number > 0"),
    "structured tol -1": ("tolerance", lambda: solve_dual_lp(MDP_, backend="structured", tol=-1.0),
                          "tol must be a finite number > 0"),
    "solve_lp tol 0": ("tolerance", lambda: solve_lp(LP1, tol=0.0), "tol must be a finite number > 0"),
    "verified tol nan": ("tolerance", lambda: verified_solution(LP1, [0.0], [], [], reason="", solver="", wall_time=0,
                                                                tol=NAN), "tol must be a finite number > 0"),
    "dual bad option": ("option", lambda: solve_dual_lp(MDP_, backend="clarabel", foo=1),
                        r"LP backend 'clarabel' rejected its options \['foo'\]"),
    "structured option": ("option", lambda: solve_primal_lp(MDP_, backend="structured", foo=1),
                          "backend 'structured' takes no options; got foo"),
    "dual mdp None": ("type", lambda: solve_dual_lp(None), "solve_dual_lp needs a safeopt.mdp.MDP .* got NoneType"),
    "vi mdp dict": ("type", lambda: value_iteration({}), "value_iteration needs a safeopt.mdp.MDP"),
    "pi mdp None": ("type", lambda: policy_iteration(None), "policy_iteration needs a safeopt.mdp.MDP"),
    "pe mdp None": ("type", lambda: policy_evaluation(None, np.zeros(3, int)), "policy_evaluation needs"),
    "flow mdp None": ("type", lambda: flow_constraints(None), "flow_constraints needs a safeopt.mdp.MDP"),
    "occ mdp None": ("type", lambda: state_occupancy("mdp", np.zeros(3, int)), "state_occupancy needs"),
    "solve_lp not lp": ("type", lambda: solve_lp("lp"), "solve_lp needs a safeopt.solvers.LinearProgram; got str"),
    "LP c str": ("type", lambda: LinearProgram(c=["a"]), "the objective c must hold real numbers"),
    "LP c complex": ("type", lambda: LinearProgram(c=[1 + 1j]), "the objective c must hold real numbers"),
    "LP A_eq str": ("type", lambda: LinearProgram(c=[1.0], A_eq=[["a"]], b_eq=[1.0]), "A_eq must be a real matrix"),
    "LP lb str": ("type", lambda: LinearProgram(c=[1.0], lb="low"), "lb must hold real numbers"),
    "verified x size": ("values", lambda: verified_solution(LP1, [1.0, 2.0], [], [], reason="", solver="",
                                                            wall_time=0), "x must have 1 entries for this LP; got 2"),
    "verified y_eq size": ("values", lambda: verified_solution(LP1, [1.0], [1.0], [], reason="", solver="",
                                                               wall_time=0), "y_eq must have 0 entries"),
    "sample n 2.5": ("count", lambda: sample_trajectories(MDP_, np.zeros(S, int), 2.5, rng=np.random.default_rng(0)),
                     "n must be a positive number of episodes; got 2.5"),
    "sample max_steps 1.5": ("count", lambda: sample_trajectories(MDP_, np.zeros(S, int), 2, max_steps=1.5,
                                                                  rng=np.random.default_rng(0)),
                             "max_steps must be >= 1; got 1.5"),
    "horizon 0": ("count", lambda: empirical_occupancy(MDP_, DEMOS, horizon=0), "horizon must be an integer >= 1"),
    "horizon -1": ("count", lambda: empirical_occupancy(MDP_, DEMOS, horizon=-1), "horizon must be an integer >= 1"),
    "coord features 0": ("count", lambda: coordinate_features(0, 5, 5), "n_rows must be an integer >= 1"),
    "random features k 0": ("count", lambda: random_features(np.random.default_rng(0), MDP_, 0),
                            r"k \(the number of features\) must be an integer >= 1"),
    "random features rng": ("type", lambda: random_features(0, MDP_, 2), "rng must be a numpy.random.Generator"),
    "random features density": ("values", lambda: random_features(np.random.default_rng(0), MDP_, 2, density=0.0),
                                r"density must lie in \(0, 1\]"),
    "feature_expectations mu nan": ("values", lambda: feature_expectations(MDP_, np.full((S, A), NAN),
                                                                           coordinate_features(5, 5, 5)),
                                    r"mu\[0, 0\] = nan is not finite"),
    "highs unknown option": ("option", lambda: solve_lp(LP1, backend="highs", foo=1),
                             r"LP backend 'highs' rejected its options \['foo'\]: unknown HiGHS option"),
    "proper_policy None": ("type", lambda: proper_policy(None), "proper_policy needs a safeopt.mdp.MDP"),
    "check_ssp None": ("type", lambda: check_ssp_assumptions(None), "check_ssp_assumptions needs"),
    "almost_sure None": ("type", lambda: almost_sure_termination(None), "almost_sure_termination needs"),
    "reach None": ("type", lambda: reach_probability(None, [4]), "the safety layer needs a safeopt.mdp.MDP"),
    "safe_policy None": ("type", lambda: safe_policy(None, [4]), "the safety layer needs a safeopt.mdp.MDP"),
    "random_mdp S 0": ("count", lambda: random_mdp(np.random.default_rng(0), 0, 2),
                       "random_mdp needs at least one transient state"),
    "inner_maximiser nan": ("values", lambda: inner_maximiser([NAN, 1.0]), "beta has NaN or infinite entries"),
    "state_features sign nan": ("values", lambda: state_features(MDP_, sign=NAN), "sign must be a finite nonzero"),
    "state_features sign 0": ("values", lambda: state_features(MDP_, sign=0), "sign must be a finite nonzero"),
    "inner_maximiser str": ("type", lambda: inner_maximiser("x"), "beta must be a numeric vector"),
    "inner_maximiser scalar": ("values", lambda: inner_maximiser(-1.0), r"beta must be a vector of shape \(k,\)"),
    "occupancy mdp None": ("type", lambda: occupancy(None, np.zeros(3, int)), "occupancy needs a safeopt.mdp.MDP"),
    "doomed mdp None": ("type", lambda: doomed_start_states(None), "doomed_start_states needs"),
    "evaluate_policy str": ("type", lambda: evaluate_policy("mdp", np.zeros(3, int)), "occupancy needs"),
    "policy_value None": ("type", lambda: policy_value(None, np.zeros(3, int)), "policy_value needs"),
    "identity_features None": ("type", lambda: identity_features(None), "identity_features needs"),
    "avoid_forever nan": ("values", lambda: avoid_forever_states(MDP_, np.full(S, NAN)),
                          r"target must be a boolean mask of shape \(25,\)"),
    "avoid_forever indices": ("values", lambda: avoid_forever_states(MDP_, [4]), "target must be a boolean mask"),
    "end_component None": ("values", lambda: end_component_states(MDP_, None), "region must be a boolean mask"),
    "end_component allowed": ("values", lambda: end_component_states(MDP_, np.ones(S, bool), allowed=np.ones(3)),
                              r"allowed must be a boolean \(S, A\)"),
    "end_component mdp None": ("type", lambda: end_component_states(None, np.ones(S, bool)),
                               "the safety layer needs a safeopt.mdp.MDP"),
}

DATA_CASES = {
    "trajectories None": (lambda: check_trajectories(MDP_, None),
                          "demonstrations must be a list of safeopt Trajectory objects; got NoneType"),
    "empirical None": (lambda: empirical_occupancy(MDP_, None), "must be a list of safeopt Trajectory"),
    "trajectories int": (lambda: check_trajectories(MDP_, 3), "got int"),
}


@pytest.mark.parametrize("name", CASES)
def test_bad_input_is_a_clear_safeopt_error(name):
    _, call, match = CASES[name]
    with pytest.raises(SafeoptError, match=match) as info:
        call()
    assert isinstance(info.value, ModelError)


@pytest.mark.parametrize("name", DATA_CASES)
def test_bad_demonstrations_are_a_data_error(name):
    call, match = DATA_CASES[name]
    with pytest.raises(DataError, match=match):
        call()


def test_a_single_trajectory_counts_as_one_demonstration():
    np.testing.assert_array_equal(empirical_occupancy(MDP_, DEMOS[0]), empirical_occupancy(MDP_, DEMOS[:1]))


def test_integral_floats_are_counts():
    """A float such as 3.0 is accepted where an integer count is asked for (it is one)."""
    assert len(sample_trajectories(MDP_, policy_iteration(MDP_).policy, 3.0, rng=np.random.default_rng(0))) == 3
    assert value_iteration(MDP_, max_iter=1e5).bound <= 1e-8
