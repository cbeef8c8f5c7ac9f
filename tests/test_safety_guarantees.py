"""The safety layer's guarantees (linked from the proofs; names are fixed)."""

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from safety_models import end_component_mdp, random_forbidden

from safeopt.envs.gridworld import GridWorld
from safeopt.errors import InfeasibleError
from safeopt.mdp.model import MDP
from safeopt.mdp.occupancy import occupancy
from safeopt.mdp.planning import policy_iteration
from safeopt.safety import (
    certified_switching_policy,
    improvement_condition,
    reach_probability,
    safe_imitation_lp,
    safe_policy,
    safety_report,
    safety_row,
    switching_policy,
    unsafe_states,
)
from safeopt.testing import random_mdp, random_policy

TOL = 1e-10


def _ssp(rng, S=14, A=3, n_terminal=2):
    return random_mdp(rng, S, A, gamma=1.0, n_terminal=n_terminal, reward_range=(-1.0, -0.1))


# ------------------------------------------------------------------------------------ safe imitation LP
def test_safe_imitation_lp_failure_bound():
    """The exact failure probability of the extracted policy is <= delta from d0 (random MDPs, grid)."""
    rng = np.random.default_rng(10)
    checked = 0
    for trial in range(10):
        mdp = _ssp(rng)
        F = random_forbidden(rng, mdp, 2)
        d0 = np.where(F | mdp.terminal, 0.0, 1.0)
        mdp = mdp.with_initial(d0 / d0.sum())
        mu_hat = occupancy(mdp, random_policy(rng, mdp.n_states, mdp.n_actions))
        phi = None if trial % 2 else rng.normal(size=(mdp.n_states, mdp.n_actions, 4))
        # pick delta strictly between the smallest achievable value and the imitated policy's failure
        c, c0 = safety_row(mdp, F)
        lo = safe_imitation_lp(mdp, mu_hat, phi, F, 1.0).min_achievable
        hi = c0 + float((c * mu_hat).sum())
        if hi - lo < 1e-3:
            continue
        delta = lo + rng.uniform(0.1, 0.9) * (hi - lo)
        res = safe_imitation_lp(mdp, mu_hat, phi, F, delta)
        exact = reach_probability(mdp, F, policy=res.policy).from_initial(mdp.d0)
        assert exact <= delta + TOL
        assert res.safety.failure_from_d0 == pytest.approx(exact, abs=1e-12)
        assert res.safety.entries_from_d0 <= delta + 1e-9
        assert res.safety_value <= delta
        checked += 1
    assert checked >= 5
    g = GridWorld(5, 5)
    F = g.forbidden_mask
    safe_start = np.where(F | g.terminal_mask, 0.0, 1.0)
    mdp = g.to_mdp(g.random_reward(np.random.default_rng(0)), d0=safe_start / safe_start.sum())
    expert = policy_iteration(mdp).policy
    p_expert = reach_probability(mdp, F, policy=expert).from_initial(mdp.d0)
    delta = 0.7 * p_expert
    res = safe_imitation_lp(mdp, occupancy(mdp, expert), None, F, delta)
    assert safety_report(mdp, res.policy, F).failure_from_d0 <= delta + TOL


def test_safe_imitation_lp_infeasible_delta_states_the_minimum():
    g = GridWorld(5, 5)
    mdp = g.to_mdp(g.random_reward(np.random.default_rng(0)))  # d0 puts 1/24 on the forbidden cell
    F = g.forbidden_mask
    mu_hat = occupancy(mdp, policy_iteration(mdp).policy)
    # the smallest expected number of entries, independently: an SSP with cost c (every policy is proper)
    c, c0 = safety_row(mdp, F)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # costs are not strictly positive: no a-priori bound, fine here
        best = c0 - mdp.d0 @ policy_iteration(mdp.with_rewards(-c)).V
    assert best > mdp.d0[F].sum()  # more than the mass d0 puts on F: re-entries count
    with pytest.raises(InfeasibleError, match=rf"smallest achievable expected number of entries .* is {best:.6g}"):
        safe_imitation_lp(mdp, mu_hat, None, F, 0.03)
    with pytest.raises(InfeasibleError, match="expected number of visits"):
        safe_imitation_lp(mdp, mu_hat, None, F, 0.03, count="visits")


def test_visits_bound_failure_probability():
    """E[visits to F] >= E[entries into F] >= P(ever enter F), per state and from d0, on random MDPs."""
    rng = np.random.default_rng(11)
    for trial in range(12):
        mdp = _ssp(rng, S=12, A=3)
        F = random_forbidden(rng, mdp, 1 + trial % 3)
        pi = random_policy(rng, mdp.n_states, mdp.n_actions, concentration=0.5)
        cert = safety_report(mdp, pi, F)
        x = reach_probability(mdp, F, policy=pi).probability
        assert np.all(cert.expected_visits >= cert.expected_entries - TOL)
        assert np.all(cert.expected_entries >= x - TOL)
        assert cert.visits_from_d0 >= cert.entries_from_d0 - TOL >= cert.failure_from_d0 - 2 * TOL
        # cross-check the entry and visit counts against the occupancy-measure formulas of the LP row
        mu = occupancy(mdp, pi)
        for count, value in (("entries", cert.entries_from_d0), ("visits", cert.visits_from_d0)):
            c, c0 = safety_row(mdp, F, count=count)
            assert c0 + float((c * mu).sum()) == pytest.approx(value, rel=1e-9, abs=1e-12)


# ------------------------------------------------------------------------------------ switching policy
def _counterexample():
    """Switching to pi_safe makes state 0 fail w.p. 1 instead of 0.2 (pi_IL is unsafe where pi_safe goes).

    States: 0 (unsafe by both definitions), 1 (safe: it has a safe action), 2 = F, 3 = terminal.
    State 0: a0 -> F 0.2 / terminal 0.8; a1 -> state 1 0.9 / F 0.1.
    State 1: a0 -> F; a1 -> terminal. F: -> terminal. pi_IL = (a0, a0, ., .).
    """
    P = np.zeros((4, 2, 4))
    P[0, 0, 2], P[0, 0, 3] = 0.2, 0.8
    P[0, 1, 1], P[0, 1, 2] = 0.9, 0.1
    P[1, 0, 2] = 1.0
    P[1, 1, 3] = 1.0
    P[2, :, 3] = 1.0
    P[3, :, 3] = 1.0
    R = -np.ones((4, 2))
    R[3] = 0.0
    mdp = MDP(sp.csr_matrix(P.reshape(8, 4)), R, [1.0, 0, 0, 0], 1.0, [False, False, False, True])
    return mdp, np.array([False, False, True, False]), np.array([0, 0, 0, 0])


def test_switching_policy_improvement_condition():
    """Switching is no less safe than pure imitation from EVERY start state when the one-step improvement
    condition (pi_safe against pi_IL's failure probabilities) holds on the switched states; without it,
    switching can be worse (counterexample), and the certified variant is always no worse."""
    rng = np.random.default_rng(12)
    held = 0
    for trial in range(16):
        mdp = _ssp(rng, S=15, A=3) if trial % 4 else end_component_mdp(rng, 12, 3)
        F = random_forbidden(rng, mdp, 2)
        pi_il = random_policy(rng, mdp.n_states, mdp.n_actions, concentration=0.3)
        x_il = reach_probability(mdp, F, policy=pi_il).probability
        if trial % 2:  # a greedy improvement of x_il: the condition holds by construction
            Q = (mdp.P @ x_il).reshape(mdp.n_states, mdp.n_actions)
            pi_safe = Q.argmin(axis=1)
        else:
            pi_safe = rng.integers(mdp.n_actions, size=mdp.n_states)
        unsafe = rng.random(mdp.n_states) < 0.5
        check = improvement_condition(mdp, pi_il, pi_safe, unsafe, F)
        x_sw = reach_probability(mdp, F, policy=switching_policy(pi_il, pi_safe, unsafe)).probability
        if check.holds:
            held += 1
            assert np.all(x_sw <= x_il + 1e-9)
        cert_pi, _ = certified_switching_policy(mdp, pi_il, pi_safe, unsafe, F)
        assert np.all(reach_probability(mdp, F, policy=cert_pi).probability <= x_il + 1e-9)
    assert held >= 8

    mdp, F, pi_il = _counterexample()
    pi_safe = safe_policy(mdp, F).policy
    assert pi_safe[0] == 1 and pi_safe[1] == 1
    for definition in ("one-step", "reach"):
        unsafe = unsafe_states(mdp, F, 0.05, definition=definition)
        assert unsafe.mask.tolist()[:2] == [True, False]
        x_il = reach_probability(mdp, F, policy=pi_il).probability
        x_sw = reach_probability(mdp, F, policy=switching_policy(pi_il, pi_safe, unsafe)).probability
        assert x_il[0] == pytest.approx(0.2) and x_sw[0] == pytest.approx(1.0)
        check = improvement_condition(mdp, pi_il, pi_safe, unsafe, F)
        assert not check.holds and check.violated.tolist() == [0]
        cert_pi, _ = certified_switching_policy(mdp, pi_il, pi_safe, unsafe, F)
        assert reach_probability(mdp, F, policy=cert_pi).probability[0] == pytest.approx(0.2)


# ------------------------------------------------------------------------------------ unsafe sets
def _models():
    rng = np.random.default_rng(13)
    g = GridWorld(6, 6, forbidden=[(0, 5), (2, 2)])
    yield g.to_mdp(g.random_reward(rng)), g.forbidden_mask
    for _ in range(5):
        mdp = _ssp(rng, S=20, A=3)
        yield mdp, random_forbidden(rng, mdp, 2)


def test_unsafe_sets_monotone_in_delta():
    deltas = np.array([1.0, 0.5, 0.2, 0.1, 0.05, 0.02, 0.01, 1e-3, 1e-6])
    for mdp, F in _models():
        for definition in ("one-step", "reach"):
            masks = [unsafe_states(mdp, F, d, definition=definition).mask for d in deltas]
            for bigger_delta, smaller_delta in zip(masks, masks[1:]):
                assert np.all(bigger_delta <= smaller_delta)  # subset as delta decreases


def test_one_step_unsafe_subset_of_reach():
    for mdp, F in _models():
        for delta in (0.5, 0.2, 0.05, 0.01, 1e-4):
            one = unsafe_states(mdp, F, delta, definition="one-step")
            reach = unsafe_states(mdp, F, delta, definition="reach")
            assert np.all(one.mask <= reach.mask)
            assert np.all(one.probability <= reach.probability + 1e-12)  # min_a P(F|s,a) <= Pmin(s)


def test_switching_on_a_set_closed_under_the_pmin_policy_is_no_less_safe():
    """Theorem 6b (proofs/switching_policy.md): pi_safe attaining Pmin, U closed under pi_safe."""
    rng = np.random.default_rng(14)
    tested = 0
    for _ in range(20):
        mdp = _ssp(rng, S=12, A=3)
        F = random_forbidden(rng, mdp, 2)
        pmin = reach_probability(mdp, F, mode="min")
        pi_il = random_policy(rng, mdp.n_states, mdp.n_actions, concentration=0.3)
        # U: the states reachable under the Pmin policy from a random seed set (closed by construction)
        Ppi = mdp.transition_under(pmin.policy)
        U = rng.random(mdp.n_states) < 0.3
        while True:
            grown = U | ((Ppi.T @ (U & ~F).astype(float)) > 0)
            if np.array_equal(grown, U):
                break
            U = grown
        U &= ~mdp.terminal
        if not (U & ~F).any():
            continue
        x_il = reach_probability(mdp, F, policy=pi_il).probability
        x_sw = reach_probability(mdp, F, policy=switching_policy(pi_il, pmin.policy, U)).probability
        assert np.all(x_sw <= x_il + 1e-9)
        tested += 1
    assert tested >= 10
