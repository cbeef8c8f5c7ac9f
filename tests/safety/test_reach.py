"""reach_probability: exact per-policy solves, Pmin/Pmax, certified bounds, Storm cross-check."""

import itertools

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from safeopt.envs.gridworld import GridWorld
from safeopt.errors import ModelError
from safeopt.safety.reach import avoid_forever_states, reach_probability
from safeopt.testing import random_mdp, random_policy
from tests.support.safety_models import end_component_mdp, random_forbidden, storm_reach


def _iterate_reach(mdp, F, policy, n=20_000):
    """Reference: x_{k+1} = 1_F + 1_{not F} P_pi x_k from 0 converges up to the least fixed point."""
    Ppi = mdp.transition_under(policy).toarray()
    x = np.zeros(mdp.n_states)
    for _ in range(n):
        x = np.where(F, 1.0, Ppi @ x)
    return x


def _all_deterministic(mdp):
    return itertools.product(range(mdp.n_actions), repeat=mdp.n_states)


def test_policy_probability_matches_fixed_point_iteration():
    rng = np.random.default_rng(1)
    for trial in range(6):
        mdp = (end_component_mdp(rng, 10, 3) if trial % 2 else
               random_mdp(rng, 10, 3, gamma=1.0, n_terminal=2))
        F = random_forbidden(rng, mdp, 2)
        pi = random_policy(rng, mdp.n_states, mdp.n_actions)
        r = reach_probability(mdp, F, policy=pi)
        np.testing.assert_allclose(r.probability, _iterate_reach(mdp, F, pi), atol=1e-9)
        assert r.mode == "policy" and r.policy is None
        assert r.bound < 1e-9 and r.residual < 1e-12
        assert np.all(r.probability[F] == 1.0) and np.all(r.probability[mdp.terminal] == 0.0)


def test_min_max_match_brute_force_over_deterministic_policies():
    rng = np.random.default_rng(2)
    for trial in range(6):
        mdp = end_component_mdp(rng, 6, 2, self_loop=0.3) if trial % 2 else random_mdp(
            rng, 6, 2, gamma=1.0, n_terminal=1)
        F = random_forbidden(rng, mdp, 1)
        vals = np.array([reach_probability(mdp, F, policy=np.array(p)).probability
                         for p in _all_deterministic(mdp)])
        rmin = reach_probability(mdp, F, mode="min")
        rmax = reach_probability(mdp, F, mode="max")
        np.testing.assert_allclose(rmin.probability, vals.min(axis=0), atol=1e-12)
        np.testing.assert_allclose(rmax.probability, vals.max(axis=0), atol=1e-12)
        # the returned policies attain the optimum from every state
        for r in (rmin, rmax):
            again = reach_probability(mdp, F, policy=r.policy).probability
            np.testing.assert_allclose(again, r.probability, atol=1e-12)


def test_pmin_needs_the_zero_precomputation():
    # s0: action 0 loops on itself forever, action 1 goes to F or the terminal with 1/2 each.
    # Pmin(s0) = 0 (loop forever), although Pmin = 1/2 is also a fixed point of the min operator.
    import scipy.sparse as sp

    from safeopt.mdp.model import MDP

    P = np.zeros((3, 2, 3))
    P[0, 0, 0] = 1.0
    P[0, 1, 1] = P[0, 1, 2] = 0.5
    P[1, :, 2] = 1.0
    P[2, :, 2] = 1.0
    mdp = MDP(sp.csr_matrix(P.reshape(6, 3)), np.zeros((3, 2)), [1, 0, 0], 0.9, [False, False, True])
    F = np.array([False, True, False])
    assert avoid_forever_states(mdp, F)[0]
    r = reach_probability(mdp, F, mode="min")
    assert r.probability[0] == 0.0 and r.policy[0] == 0
    assert reach_probability(mdp, F, mode="max").probability[0] == pytest.approx(0.5, abs=1e-15)


def test_certified_bounds_are_small_and_cover_the_error():
    rng = np.random.default_rng(3)
    g = GridWorld(5, 5)
    mdp = g.to_mdp(g.random_reward(rng))
    for mode in ("min", "max"):
        r = reach_probability(mdp, g.forbidden_mask, mode=mode)
        assert r.bound < 1e-10, (mode, r.bound)
        assert r.residual < 1e-12
    mdp = random_mdp(rng, 40, 4, gamma=1.0, n_terminal=3)
    F = random_forbidden(rng, mdp, 3)
    for mode in ("min", "max"):
        r = reach_probability(mdp, F, mode=mode)
        assert r.bound < 1e-10
        brute = _iterate_reach(mdp, F, r.policy, n=5000)
        assert np.max(np.abs(brute - r.probability)) <= r.bound + 1e-12


@pytest.mark.parametrize("n, forbidden", [
    (5, None),
    (10, [(0, 9), (3, 4), (6, 7)]),
    (20, [(0, 19), (5, 5), (10, 12), (15, 3), (18, 17)]),
])
def test_storm_agrees_on_gridworlds(n, forbidden):
    g = GridWorld(n, n, slip=0.3, forbidden=forbidden)
    mdp = g.to_mdp(g.random_reward(np.random.default_rng(n)))
    storm = storm_reach(mdp, g.forbidden_mask)
    for mode in ("min", "max"):
        ours = reach_probability(mdp, g.forbidden_mask, mode=mode)
        err = np.max(np.abs(ours.probability - storm[mode]))
        assert err <= 1e-6, (mode, err)
        assert np.isfinite(ours.bound) and ours.bound <= 1e-4


def test_storm_agrees_on_random_mdps_with_and_without_end_components():
    rng = np.random.default_rng(4)
    for trial in range(8):
        mdp = (end_component_mdp(rng, 15, 3) if trial % 2 else
               random_mdp(rng, 30, 4, gamma=1.0, n_terminal=2))
        F = random_forbidden(rng, mdp, 1 + trial % 3)
        storm = storm_reach(mdp, F)
        for mode in ("min", "max"):
            err = np.max(np.abs(reach_probability(mdp, F, mode=mode).probability - storm[mode]))
            assert err <= 1e-6, (trial, mode, err)


def test_from_initial_is_the_d0_average():
    g = GridWorld(5, 5)
    mdp = g.to_mdp(g.random_reward(np.random.default_rng(0)))
    r = reach_probability(mdp, g.forbidden_mask, mode="min")
    assert r.from_initial(mdp.d0) == pytest.approx(float(mdp.d0 @ r.probability))


def test_bad_input_is_rejected_with_a_message():
    g = GridWorld(5, 5)
    mdp = g.to_mdp(g.random_reward(np.random.default_rng(0)))
    F = g.forbidden_mask
    with pytest.raises(ModelError, match="mode must be 'min' or 'max'"):
        reach_probability(mdp, F)
    with pytest.raises(ModelError, match="mode must be 'min' or 'max'"):
        reach_probability(mdp, F, mode="avg")
    with pytest.raises(ModelError, match="not both"):
        reach_probability(mdp, F, policy=np.zeros(25, dtype=int), mode="min")
    with pytest.raises(ModelError, match="target set is empty"):
        reach_probability(mdp, np.zeros(25, dtype=bool), mode="min")
    with pytest.raises(ModelError, match="are terminal"):
        reach_probability(mdp, g.terminal_mask | F, mode="min")
    with pytest.raises(ModelError, match="out of range"):
        reach_probability(mdp, [3, 25], mode="min")
    with pytest.raises(ModelError, match="mask must have shape"):
        reach_probability(mdp, np.zeros(24, dtype=bool), mode="min")
    with pytest.raises(ModelError, match="integer state indices"):
        reach_probability(mdp, [0.5], mode="min")
    with pytest.raises(ModelError, match="deterministic policy must have shape"):
        reach_probability(mdp, F, policy=np.zeros(24, dtype=int))
    with pytest.raises(ModelError, match="policy must be deterministic with shape"):
        reach_probability(mdp, F, policy=np.full((25, 4), 0.25))


def test_discounted_mdp_without_terminal_states_matches_storm():
    rng = np.random.default_rng(5)
    for _ in range(4):
        mdp = random_mdp(rng, 12, 3, gamma=0.9, branching=2)
        F = random_forbidden(rng, mdp, 2)
        storm = storm_reach(mdp, F)
        for mode in ("min", "max"):
            err = np.max(np.abs(reach_probability(mdp, F, mode=mode).probability - storm[mode]))
            assert err <= 1e-6, (mode, err)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), ec=st.booleans())
@example(seed=2_147_483_646, ec=True)  # a self-loop tying with the leaving action: Pmax PI once cycled
def test_every_policy_lies_between_pmin_and_pmax(seed, ec):
    rng = np.random.default_rng(seed)
    mdp = end_component_mdp(rng, 9, 3) if ec else random_mdp(rng, 9, 3, gamma=1.0, n_terminal=1)
    F = random_forbidden(rng, mdp, 1 + seed % 2)
    lo = reach_probability(mdp, F, mode="min")
    hi = reach_probability(mdp, F, mode="max")
    for _ in range(3):
        x = reach_probability(mdp, F, policy=random_policy(rng, 9, 3, concentration=0.5)).probability
        assert np.all(lo.probability <= x + lo.bound + 1e-12)
        assert np.all(x <= hi.probability + hi.bound + 1e-12)
