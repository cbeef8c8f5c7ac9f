"""MDP.from_gymnasium on gymnasium's real toy-text environments: the imported model is env.P, and the
optimal policy of the imported MDP earns, in the real environment, exactly the value the MDP predicts."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

from safeopt.errors import ModelError
from safeopt.mdp import MDP, policy_iteration, solve_dual_lp


def _make(name: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gym.make(name)


@pytest.mark.parametrize("name", ["FrozenLake-v1", "Taxi-v4", "CliffWalking-v1"])
def test_imported_model_is_env_P(name):
    env = _make(name)
    mdp = MDP.from_gymnasium(env, gamma=0.95)
    base = env.unwrapped
    S, A = base.observation_space.n, base.action_space.n
    assert (mdp.n_states, mdp.n_actions) == (S + 1, A)
    assert mdp.terminal.tolist() == [False] * S + [True]
    np.testing.assert_allclose(mdp.d0[:S], base.initial_state_distrib)
    dense = mdp.to_dense()
    for s in range(S):
        for a in range(A):
            expect = np.zeros(S + 1)
            reward = 0.0
            for p, s_next, r, done in base.P[s][a]:
                expect[S if done else int(s_next)] += p  # repeated successors are summed
                reward += p * r
            np.testing.assert_allclose(dense[s, a], expect, atol=1e-12)
            assert mdp.R[s, a] == pytest.approx(reward, abs=1e-12)
    assert np.all(dense[S, :, S] == 1.0) and np.all(mdp.R[S] == 0.0)


def test_frozenlake_duplicate_successors_summed():
    mdp = MDP.from_gymnasium(_make("FrozenLake-v1"), gamma=0.9)
    # state 0 (top-left corner), action LEFT slips left, left (stays) or down: P(0 | 0, LEFT) = 2/3
    assert mdp.P[0, 0] == pytest.approx(2.0 / 3.0, abs=1e-12)
    assert mdp.P[0, 4] == pytest.approx(1.0 / 3.0, abs=1e-12)
    # the goal (15) is reached only by a terminating transition, which leads to the added state 16
    assert mdp.to_dense()[14, 2, 16] == pytest.approx(1.0 / 3.0) and mdp.to_dense()[:16, :, 15].sum() == 0


def test_frozenlake_episodic_fails_the_ssp_assumptions_with_a_clear_message():
    mdp = MDP.from_gymnasium(_make("FrozenLake-v1"))
    with pytest.raises(ModelError, match="SSP assumptions fail"):
        policy_iteration(mdp)


@pytest.mark.parametrize("name,seeds", [("Taxi-v4", range(12)), ("CliffWalking-v1", range(2))])
def test_optimal_policy_earns_its_value_in_the_real_env(name, seeds):
    env = _make(name)
    mdp = MDP.from_gymnasium(env)  # episodic: undiscounted return until done
    res = solve_dual_lp(mdp)
    pi = policy_iteration(mdp).policy
    for seed in seeds:
        s, _ = env.reset(seed=seed)
        total, done, steps = 0.0, False, 0
        value = res.V[int(s)]
        while not done and steps < 1000:
            s, r, term, trunc, _ = env.step(int(pi[int(s)]))
            total += r
            done = term or trunc
            steps += 1
        assert done and not trunc
        assert total == pytest.approx(value, abs=1e-6)
    if name == "CliffWalking-v1":
        assert res.objective == pytest.approx(-13.0, abs=1e-7)  # the shortest path along the cliff


class _Space:
    def __init__(self, n):
        self.n = n


class _StandIn:
    """A two-state model in env.P form, with a transition listed twice and no initial distribution."""

    observation_space = _Space(2)
    action_space = _Space(1)

    def __init__(self, P):
        self.P = P


def test_stand_in_model_needs_d0_and_sums_duplicates():
    env = _StandIn({0: {0: [(0.25, 1, 1.0, False), (0.25, 1, 1.0, False), (0.5, 0, 2.0, True)]},
                    1: {0: [(1.0, 1, -1.0, True)]}})
    with pytest.raises(ModelError, match=r"no initial_state_distrib; pass d0"):
        MDP.from_gymnasium(env)
    mdp = MDP.from_gymnasium(env, d0=[1.0, 0.0])
    np.testing.assert_allclose(mdp.to_dense()[0, 0], [0.0, 0.5, 0.5])
    assert mdp.R[0, 0] == pytest.approx(0.5 * 1.0 + 0.5 * 2.0)
    assert mdp.R[1, 0] == -1.0


def test_bad_models_are_model_errors():
    with pytest.raises(ModelError, match=r"has no tabular model env.unwrapped.P"):
        MDP.from_gymnasium(_make("CartPole-v1"))
    with pytest.raises(ModelError, match=r"env.P\[0\]\[0\]\[0\] = 'x' is not a \(p, s_next, r, done\) tuple"):
        MDP.from_gymnasium(_StandIn({0: {0: ["x"]}, 1: {0: [(1.0, 1, 0.0, True)]}}), d0=[1, 0])
    with pytest.raises(ModelError, match=r"leads to state 7, outside 0..1"):
        MDP.from_gymnasium(_StandIn({0: {0: [(1.0, 7, 0.0, False)]}, 1: {0: [(1.0, 1, 0.0, True)]}}), d0=[1, 0])
    with pytest.raises(ModelError, match=r"sums to 0.5"):
        MDP.from_gymnasium(_StandIn({0: {0: [(0.5, 1, 0.0, False)]}, 1: {0: [(1.0, 1, 0.0, True)]}}), d0=[1, 0])
