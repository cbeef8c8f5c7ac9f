"""Demonstrations, empirical occupancy (eq. 3.15) and features: construction, validation, convergence."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from safeopt.envs import GridWorld
from safeopt.errors import DataError, ModelError
from safeopt.imitation import (
    Trajectory,
    check_trajectories,
    coordinate_features,
    empirical_feature_expectations,
    empirical_occupancy,
    feature_expectations,
    feature_matrix,
    identity_features,
    random_features,
    sample_trajectories,
    state_features,
)
from safeopt.mdp import occupancy
from safeopt.testing import random_mdp, random_policy
from tests.support.problems import negative_ssp


def _ssp(seed=0, S=8, A=3):
    rng = np.random.default_rng(seed)
    return negative_ssp(rng, S, A), rng


# ------------------------------------------------------------------------------------------ Trajectory
def test_trajectory_is_frozen_and_validated():
    tr = Trajectory([0, 1, 2], [1, 0], terminated=True)
    assert len(tr) == 2 and tr.states.dtype == np.int64
    assert not tr.states.flags.writeable
    with pytest.raises(AttributeError):
        tr.terminated = False  # type: ignore[misc]
    s, a = tr.pairs
    assert s.tolist() == [0, 1] and a.tolist() == [1, 0]


def test_trajectory_bad_input():
    with pytest.raises(DataError, match=r"needs 3 states"):
        Trajectory([0, 1], [1, 0])
    with pytest.raises(DataError, match="integer indices"):
        Trajectory([0, 1.5], [0])
    with pytest.raises(DataError, match=r"states\[1\] = -1 is negative"):
        Trajectory([0, -1], [0])
    with pytest.raises(DataError, match="1-D array"):
        Trajectory([[0, 1]], [0])


def test_check_trajectories_against_the_mdp():
    mdp, _ = _ssp()
    T = int(np.flatnonzero(mdp.terminal)[0])
    with pytest.raises(DataError, match="no demonstrations"):
        check_trajectories(mdp, [])
    with pytest.raises(DataError, match=r"trajectory 0: states\[1\] = 99 is out of range; the MDP has 8 states"):
        check_trajectories(mdp, [Trajectory([0, 99], [0], truncated=True)])
    with pytest.raises(DataError, match=r"trajectory 1: actions\[0\] = 3 is out of range"):
        check_trajectories(mdp, [Trajectory([0, T], [0], terminated=True), Trajectory([0, T], [3], terminated=True)])
    with pytest.raises(DataError, match="neither terminates nor says it was truncated"):
        check_trajectories(mdp, [Trajectory([0, 1], [0])])
    with pytest.raises(DataError, match="says terminated=True but its last state 1 is not terminal"):
        check_trajectories(mdp, [Trajectory([0, 1], [0], terminated=True)])
    with pytest.raises(DataError, match="ends in terminal state .* terminated=False"):
        check_trajectories(mdp, [Trajectory([0, T], [0], truncated=True)])
    with pytest.raises(DataError, match="takes an action in terminal state"):
        check_trajectories(mdp, [Trajectory([0, T, T], [0, 1], terminated=True)])
    with pytest.raises(DataError, match="not a safeopt Trajectory"):
        check_trajectories(mdp, [([0, T], [0])])


# ------------------------------------------------------------------------------------------ sampling
def test_sampling_is_reproducible_and_ssp_episodes_terminate():
    mdp, _ = _ssp(1)
    pi = random_policy(np.random.default_rng(0), mdp.n_states, mdp.n_actions)
    a = sample_trajectories(mdp, pi, 50, rng=np.random.default_rng(3))
    b = sample_trajectories(mdp, pi, 50, rng=np.random.default_rng(3))
    assert all(np.array_equal(x.states, y.states) and np.array_equal(x.actions, y.actions) for x, y in zip(a, b))
    assert all(tr.terminated and mdp.terminal[tr.states[-1]] for tr in a)
    assert all(not mdp.terminal[tr.states[:-1]].any() for tr in a)
    check_trajectories(mdp, a)
    capped = sample_trajectories(mdp, pi, 50, rng=np.random.default_rng(3), max_steps=1)
    assert all(len(tr) <= 1 and (tr.terminated or tr.truncated) for tr in capped)


def test_sampling_bad_arguments():
    mdp, _ = _ssp()
    pi = np.zeros(mdp.n_states, dtype=int)
    with pytest.raises(ModelError, match="numpy.random.Generator"):
        sample_trajectories(mdp, pi, 5, rng=0)
    with pytest.raises(ModelError, match="positive number of episodes"):
        sample_trajectories(mdp, pi, 0, rng=np.random.default_rng())
    with pytest.raises(ModelError, match="max_steps must be >= 1"):
        sample_trajectories(mdp, pi, 3, rng=np.random.default_rng(), max_steps=0)
    with pytest.raises(ModelError, match="initial_states"):
        sample_trajectories(mdp, pi, 2, rng=np.random.default_rng(), initial_states=[0, 99])


@pytest.mark.parametrize("episodic", [True, False])
def test_empirical_occupancy_converges_to_the_exact_occupancy(episodic):
    rng = np.random.default_rng(2)
    if episodic:
        mdp = negative_ssp(rng, 10, 3)
    else:
        mdp = random_mdp(rng, 10, 3, gamma=0.8)
    pi = random_policy(rng, 10, 3)
    mu = occupancy(mdp, pi)
    mu_hat = empirical_occupancy(mdp, sample_trajectories(mdp, pi, 40_000, rng=rng))
    assert np.abs(mu_hat - mu).sum() <= 0.03 * mu.sum()
    if not episodic:
        assert mu_hat.sum() == pytest.approx(1.0, abs=1e-6)
    else:
        assert np.all(mu_hat[mdp.terminal] == 0)


def test_empirical_occupancy_weights_by_hand():
    rng = np.random.default_rng(0)
    disc = random_mdp(rng, 4, 2, gamma=0.5)
    tr = Trajectory([0, 1, 0, 2], [1, 0, 1], truncated=True)
    with pytest.warns(UserWarning, match="discount tail"):
        mu = empirical_occupancy(disc, [tr])
    expected = np.zeros((4, 2))
    expected[0, 1] = 0.5 * (1 + 0.25)
    expected[1, 0] = 0.5 * 0.5
    assert np.allclose(mu, expected)
    mu_h = empirical_occupancy(disc, [tr], horizon=2)  # finite-horizon: gamma^t for t < 2, no (1 - gamma)
    assert mu_h[0, 1] == pytest.approx(1.0) and mu_h[1, 0] == pytest.approx(0.5) and mu_h.sum() == 1.5
    ssp, _ = _ssp()
    T = int(np.flatnonzero(ssp.terminal)[0])
    trs = [Trajectory([0, 1, 0, T], [2, 0, 2], terminated=True), Trajectory([1, T], [1], terminated=True)]
    mu = empirical_occupancy(ssp, trs)
    assert mu[0, 2] == 1.0 and mu[1, 0] == 0.5 and mu[1, 1] == 0.5 and mu.sum() == 2.0


def test_truncated_ssp_trajectories_warn():
    mdp, _ = _ssp()
    with pytest.warns(UserWarning, match="biased low"):
        empirical_occupancy(mdp, [Trajectory([0, 1], [0], truncated=True)])


# ------------------------------------------------------------------------------------------ features
def test_builtin_features_shapes_and_values():
    grid = GridWorld(3, 4)
    mdp = grid.to_mdp(-np.ones(12))
    assert identity_features(mdp).shape == (60, 60)
    F = state_features(mdp, sign=-1)
    assert F.shape == (60, 12) and F[7 * 5 + 3, 7] == -1.0 and F.sum() == -60
    C = coordinate_features(3, 4, 5).toarray()
    assert C.shape == (60, 3)
    assert np.allclose(C[grid.state(2, 1) * 5 + 4], [1.0, 1 / 3, 1.0])
    R = random_features(np.random.default_rng(0), mdp, 4, density=0.5)
    assert R.shape == (60, 4) and 0 < R.nnz < 240


def test_feature_matrix_accepts_three_layouts():
    mdp, rng = _ssp()
    dense3 = rng.random((8, 3, 2))
    a = feature_matrix(mdp, dense3)
    b = feature_matrix(mdp, dense3.reshape(24, 2))
    c = feature_matrix(mdp, sp.coo_matrix(dense3.reshape(24, 2)))
    assert sp.issparse(a) and np.allclose(a.toarray(), b.toarray()) and np.allclose(b.toarray(), c.toarray())
    bad = sp.csr_matrix(dense3.reshape(24, 2))
    bad.data[0] = np.inf
    with pytest.raises(ModelError, match="non-finite entry"):
        feature_matrix(mdp, bad)
    with pytest.raises(ModelError, match="numeric"):
        feature_matrix(mdp, [["a", "b"]])


def test_feature_expectations_match_empirical():
    mdp, rng = _ssp(4)
    pi = random_policy(rng, 8, 3)
    demos = sample_trajectories(mdp, pi, 200, rng=rng)
    phi = random_features(rng, mdp, 3)
    mu_hat = empirical_occupancy(mdp, demos)
    assert np.allclose(empirical_feature_expectations(mdp, demos, phi), feature_expectations(mdp, mu_hat, phi))
    with pytest.raises(ModelError, match="mu must have shape"):
        feature_expectations(mdp, mu_hat.ravel(), phi)
