"""Concavity of the causal entropy in the occupancy measure (proofs/causal_entropy_concave.md), numerically.

H(mu) = -sum_{s,a} mu(s, a) log(mu(s, a) / rho(s)), rho(s) = sum_a mu(s, a), with 0 log 0 = 0. The tests
check, on occupancies of random policies in random MDPs (safeopt.mdp.occupancy) and on random
nonnegative arrays with zeros: midpoint concavity and concavity at random weights; the relative-entropy
form of the gap (an identity, to round-off); that the gap vanishes when the two occupancies have the
same policy on the states both visit, and is positive when their policies differ on such a state.
"""

from __future__ import annotations

import numpy as np

from safeopt.mdp import occupancy
from safeopt.testing import random_mdp, random_policy
from tests.support.problems import negative_ssp


def causal_entropy(mu: np.ndarray) -> float:
    rho = mu.sum(axis=1, keepdims=True)
    pos = mu > 0
    ratio = np.divide(mu, rho, out=np.ones_like(mu), where=pos)
    return float(-(mu[pos] * np.log(ratio[pos])).sum())


def conditional_kl_gap(mu: np.ndarray, nu: np.ndarray, lam: float) -> float:
    """lam sum_s rho_mu(s) KL(pi_mu(.|s) || pi_m(.|s)) + (1 - lam) sum_s rho_nu(s) KL(pi_nu(.|s) || pi_m(.|s)),
    m = lam mu + (1 - lam) nu: the relative-entropy form of H(m) - lam H(mu) - (1 - lam) H(nu)."""
    m = lam * mu + (1 - lam) * nu

    def weighted_kl(x):
        pos = x > 0  # then m > 0 too (lam in (0, 1))
        px = x / np.maximum(x.sum(axis=1, keepdims=True), 1e-300)
        pm = m / np.maximum(m.sum(axis=1, keepdims=True), 1e-300)
        rho = np.broadcast_to(x.sum(axis=1, keepdims=True), x.shape)
        return float((rho[pos] * px[pos] * np.log(px[pos] / pm[pos])).sum())

    return lam * weighted_kl(mu) + (1 - lam) * weighted_kl(nu)


def _pairs(rng):
    """Pairs of occupancies: of random policies in random MDPs (discounted and SSP), and random arrays."""
    for trial in range(30):
        S, A = int(rng.integers(2, 15)), int(rng.integers(2, 5))
        if trial % 3 == 0:
            mdp = negative_ssp(rng, S + 1, A, n_terminal=1)
        elif trial % 3 == 1:
            mdp = random_mdp(rng, S, A, gamma=0.9)
        else:
            mu = rng.random((S, A)) * (rng.random((S, A)) < 0.6)
            nu = rng.random((S, A)) * (rng.random((S, A)) < 0.6)
            yield mu * rng.uniform(0.1, 10), nu
            continue
        pi1 = random_policy(rng, mdp.n_states, mdp.n_actions, concentration=0.3)
        pi2 = random_policy(rng, mdp.n_states, mdp.n_actions, concentration=0.3)
        yield occupancy(mdp, pi1), occupancy(mdp, pi2)


def test_causal_entropy_is_concave_in_the_occupancy():
    rng = np.random.default_rng(71)
    n = 0
    for mu, nu in _pairs(rng):
        h_mu, h_nu = causal_entropy(mu), causal_entropy(nu)
        scale = 1e-12 * (1 + abs(h_mu) + abs(h_nu))
        assert causal_entropy((mu + nu) / 2) >= (h_mu + h_nu) / 2 - scale  # midpoint concavity
        for lam in rng.uniform(0, 1, size=5):
            m = lam * mu + (1 - lam) * nu
            gap = causal_entropy(m) - lam * h_mu - (1 - lam) * h_nu
            assert gap >= -scale
            # the relative-entropy form: the gap is a weighted sum of conditional KL divergences
            kl = conditional_kl_gap(mu, nu, lam)
            assert kl >= 0
            assert abs(gap - kl) <= 1e-9 * (1 + abs(h_mu) + abs(h_nu)), (gap, kl)
            n += 1
    assert n == 150


def test_the_gap_vanishes_exactly_for_a_common_policy():
    """H(mu) = sum_s rho(s) h(pi(.|s)) is linear along occupancies of one policy (any state weights), and
    strictly concave across policies that differ on a state both visit."""
    rng = np.random.default_rng(72)
    for _ in range(20):
        S, A = int(rng.integers(2, 10)), int(rng.integers(2, 5))
        pi = rng.dirichlet(np.ones(A), size=S)
        rho1, rho2 = rng.uniform(0.1, 3, size=S), rng.uniform(0.1, 3, size=S)
        mu, nu = rho1[:, None] * pi, rho2[:, None] * pi
        lam = float(rng.uniform(0.1, 0.9))
        gap = causal_entropy(lam * mu + (1 - lam) * nu) - lam * causal_entropy(mu) - (1 - lam) * causal_entropy(nu)
        assert abs(gap) <= 1e-12 * S * A
        other = pi.copy()
        other[0] = rng.dirichlet(np.ones(A))  # a different policy at state 0, which both visit
        nu2 = rho2[:, None] * other
        gap2 = causal_entropy(lam * mu + (1 - lam) * nu2) - lam * causal_entropy(mu) - (1 - lam) * causal_entropy(nu2)
        assert gap2 > 0
        assert abs(gap2 - conditional_kl_gap(mu, nu2, lam)) <= 1e-10
