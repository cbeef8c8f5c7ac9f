"""Theorem 5b (proofs/PathSpace.v), numerically: the recursions ``hit`` and ``visits`` of Theorem 5 are the
probability of meeting F and the expected number of states in F on paths, checked against the paths
themselves, by exact enumeration of every path and by Monte Carlo with a stated confidence bound.

The chain is the one of PathSpace.v: transient states 0 .. n-1 with a substochastic Q, and one absorbing
terminal state n that receives the missing mass (``ext``). A path of length T after the start s is
(s_1, ..., s_T); it meets F if one of s, s_1, ..., s_T is in F, and its count is how many of them are.

Monte Carlo bound: for N independent paths, Hoeffding's inequality gives
P(|p_hat - p| > t) <= 2 exp(-2 N t^2 / r^2) for an average of variables with range r; with
delta = 1e-9 the test allows t = r sqrt(ln(2 / delta) / (2 N)). Every generator is seeded, so the test is
deterministic (and would fail on a wrong recursion: the enumeration is exact to round-off).
"""

from __future__ import annotations

import itertools

import numpy as np

from safeopt.mdp import state_occupancy
from safeopt.safety import reach_probability
from safeopt.testing import random_policy
from tests.support.problems import negative_ssp
from tests.support.safety_models import random_forbidden

DELTA = 1e-9


def hit(Q: np.ndarray, F: np.ndarray, T: int) -> np.ndarray:
    """VisitsBound.v's ``hit``: hit_0 = 0, hit_{T+1}(s) = 1 on F, sum_j Q(s, j) hit_T(j) off F."""
    h = np.zeros(Q.shape[0])
    for _ in range(T):
        h = np.where(F, 1.0, Q @ h)
    return h


def visits(Q: np.ndarray, F: np.ndarray, T: int) -> np.ndarray:
    """VisitsBound.v's ``visits``: visits_0 = 0, visits_{T+1}(s) = [s in F] + sum_j Q(s, j) visits_T(j)."""
    v = np.zeros(Q.shape[0])
    for _ in range(T):
        v = F.astype(float) + Q @ v
    return v


def ext(Q: np.ndarray) -> np.ndarray:
    """PathSpace.v's ``ext``: the chain with the terminal state n made explicit (a stochastic matrix)."""
    n = Q.shape[0]
    E = np.zeros((n + 1, n + 1))
    E[:n, :n] = Q
    E[:n, n] = 1.0 - Q.sum(axis=1)
    E[n, n] = 1.0
    return E


def random_chain(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    Q = rng.random((n, n)) * (rng.random((n, n)) < 0.7)
    Q *= rng.uniform(0.6, 1.0, size=(n, 1)) / np.maximum(Q.sum(axis=1, keepdims=True), 1e-12)  # rows < 1
    F = np.zeros(n, dtype=bool)
    F[rng.choice(n, size=max(1, n // 3), replace=False)] = True
    return Q, F


def sample_paths(rng: np.random.Generator, E: np.ndarray, starts: np.ndarray, T: int) -> np.ndarray:
    """``(N, T + 1)`` states of N independent paths of the chain E from ``starts``."""
    cumulative = np.cumsum(E, axis=1)
    cumulative[:, -1] = 1.0
    paths = np.empty((starts.size, T + 1), dtype=int)
    paths[:, 0] = starts
    for t in range(T):
        u = rng.random(starts.size)
        paths[:, t + 1] = (u[:, None] > cumulative[paths[:, t]]).sum(axis=1)
    return paths


def test_hit_and_visits_are_path_sums_by_exact_enumeration():
    """Every one of the (n+1)^T paths, weighted by its probability: total weight 1 (path_weight_total),
    weights >= 0 (weight_nonneg), P(meet F) = hit (hit_is_path_probability), E[count] = visits
    (visits_is_expected_count), from every start."""
    rng = np.random.default_rng(51)
    for n, T in ((2, 6), (3, 5), (4, 4)):
        Q, F = random_chain(rng, n)
        E = ext(Q)
        Fx = np.append(F, False)  # ext_F: the terminal state is not forbidden
        h, v = hit(Q, F, T + 1), visits(Q, F, T + 1)  # the path s, s_1..s_T has T + 1 states
        for s in range(n):
            total = p_meet = count = 0.0
            for path in itertools.product(range(n + 1), repeat=T):
                states = (s, *path)
                w = float(np.prod([E[a, b] for a, b in itertools.pairwise(states)]))
                assert w >= 0.0
                total += w
                p_meet += w * bool(Fx[list(states)].any())
                count += w * float(Fx[list(states)].sum())
            assert abs(total - 1.0) <= 1e-12
            assert abs(p_meet - h[s]) <= 1e-12, (n, T, s, p_meet, h[s])
            assert abs(count - v[s]) <= 1e-12, (n, T, s, count, v[s])


def test_hit_and_visits_against_monte_carlo_paths():
    """Sampled paths of length T from every start: the frequency of meeting F is within the Hoeffding
    bound (range 1) of hit, the mean count within the bound (range T + 1) of visits."""
    rng = np.random.default_rng(52)
    N, T = 20_000, 10
    t_hit = np.sqrt(np.log(2 / DELTA) / (2 * N))
    for n in (5, 9):
        Q, F = random_chain(rng, n)
        E = ext(Q)
        Fx = np.append(F, False)
        h, v = hit(Q, F, T + 1), visits(Q, F, T + 1)
        for s in range(n):
            paths = sample_paths(rng, E, np.full(N, s), T)
            in_F = Fx[paths]
            assert abs(in_F.any(axis=1).mean() - h[s]) <= t_hit, (n, s)
            assert abs(in_F.sum(axis=1).mean() - v[s]) <= (T + 1) * t_hit, (n, s)


def test_failure_probability_of_a_policy_against_monte_carlo_until_termination():
    """The infinite-horizon failure probability that safeopt computes (reach_probability, the limit of
    hit_T) against paths run until they terminate or meet F, from d0, on random SSPs under random
    policies; and hit_T increases to it (the supremum over T of Theorem 6's first-step equations)."""
    rng = np.random.default_rng(53)
    N = 20_000
    t_hit = np.sqrt(np.log(2 / DELTA) / (2 * N))
    for trial in range(3):
        mdp = negative_ssp(rng, 10, 3)
        F = random_forbidden(rng, mdp, 2)
        pi = random_policy(rng, mdp.n_states, mdp.n_actions, concentration=0.5)
        p = reach_probability(mdp, F, policy=pi).probability
        P = mdp.transition_under(pi).toarray()
        T_idx = mdp.transient
        Q, FT = P[np.ix_(T_idx, T_idx)], F[T_idx]
        # hit_T is nondecreasing in T and converges to the exact probability
        previous = np.zeros(T_idx.size)
        for T in range(1, 400):
            h = hit(Q, FT, T)
            assert np.all(h >= previous - 1e-15)
            previous = h
        np.testing.assert_allclose(previous, p[T_idx], atol=1e-9)
        # Monte Carlo: run every path until it terminates (absorbing state) or meets F
        E = ext(Q)
        Fx = np.append(FT, False)
        starts = rng.choice(T_idx.size, size=N, p=mdp.d0[T_idx] / mdp.d0[T_idx].sum())
        met = Fx[starts].copy()
        state = starts.copy()
        alive = ~met & (state < T_idx.size)
        cumulative = np.cumsum(E, axis=1)
        cumulative[:, -1] = 1.0
        for _ in range(2_000):
            if not alive.any():
                break
            u = rng.random(int(alive.sum()))
            state[alive] = (u[:, None] > cumulative[state[alive]]).sum(axis=1)
            met |= alive & Fx[state]
            alive &= ~Fx[state] & (state < T_idx.size)
        assert not alive.any(), "paths still running after 2000 steps"
        exact = float(mdp.d0[T_idx] @ p[T_idx]) / float(mdp.d0[T_idx].sum())
        assert abs(met.mean() - exact) <= t_hit, (trial, met.mean(), exact)


def test_occupancy_is_the_limit_of_expected_visits():
    """Theorem 4c (OccupancyVisits.v): the solution of the flow equations (safeopt's state_occupancy) is
    the limit of the partial Neumann sums occ_T = d0 + Q^T occ_{T-1}, which increase to it; d0 . visits_T
    equals the Neumann sums' mass on F (visits_duality); and the mean number of visits of paths sampled
    until termination matches the occupancy within 6 standard errors (normal approximation, a two-sided
    level of about 2e-9; the count has finite variance for a proper policy), seeded."""
    rng = np.random.default_rng(54)
    N = 20_000
    for trial in range(3):
        mdp = negative_ssp(rng, 9, 3)
        pi = random_policy(rng, mdp.n_states, mdp.n_actions, concentration=0.5)
        rho = state_occupancy(mdp, pi)
        T_idx = mdp.transient
        Q = mdp.transition_under(pi).toarray()[np.ix_(T_idx, T_idx)]
        d0 = mdp.d0[T_idx]
        F = np.zeros(T_idx.size, dtype=bool)
        F[rng.choice(T_idx.size, size=3, replace=False)] = True
        occ = np.zeros(T_idx.size)
        for T in range(1, 3000):
            nxt = d0 + Q.T @ occ
            assert np.all(nxt >= occ - 1e-15)
            assert np.all(nxt <= rho[T_idx] + 1e-9)
            occ = nxt
            if T <= 20:
                assert abs(d0 @ visits(Q, F, T) - occ[F].sum()) <= 1e-12
        np.testing.assert_allclose(occ, rho[T_idx], rtol=1e-9, atol=1e-12)
        # paths until termination: count the visits to every transient state
        E = ext(Q)
        cumulative = np.cumsum(E, axis=1)
        cumulative[:, -1] = 1.0
        state = rng.choice(T_idx.size, size=N, p=d0 / d0.sum())
        counts = np.zeros((N, T_idx.size))
        for _ in range(5_000):
            alive = state < T_idx.size
            if not alive.any():
                break
            counts[np.flatnonzero(alive), state[alive]] += 1
            u = rng.random(int(alive.sum()))
            state[alive] = (u[:, None] > cumulative[state[alive]]).sum(axis=1)
        assert not (state < T_idx.size).any()
        mean, se = counts.mean(axis=0), counts.std(axis=0, ddof=1) / np.sqrt(N)
        target = rho[T_idx] / d0.sum()
        assert np.all(np.abs(mean - target) <= 6 * se + 1e-12), (trial, mean, target, se)
