"""The MDP model validates itself: every ModelError a user can trigger, with its message."""

import numpy as np
import pytest
import scipy.sparse as sp

from safeopt import MDP, ModelError
from tests.support.problems import three_state_ssp_arrays, two_state_discounted


def test_valid_model_and_round_trips():
    m = two_state_discounted()
    assert m.n_states == 2 and m.n_actions == 2 and not m.is_episodic
    assert sp.isspmatrix_csr(m.P) and m.P.shape == (4, 2)
    np.testing.assert_allclose(m.to_dense()[0, 0], [0.5, 0.5])
    again = MDP.from_action_matrices(m.to_action_matrices(), m.R, m.d0, m.gamma)
    np.testing.assert_array_equal(again.P.toarray(), m.P.toarray())
    np.testing.assert_array_equal(MDP.from_dense(m.to_dense(), m.R, m.d0, m.gamma).P.toarray(), m.P.toarray())


def test_arrays_are_frozen():
    m = two_state_discounted()
    with pytest.raises(ValueError):
        m.R[0, 0] = 5.0
    with pytest.raises(ValueError):
        m.P.data[0] = 5.0


def test_nan_in_P():
    P = np.array([[[0.5, 0.5], [1.0, 0.0]], [[0.0, 1.0], [np.nan, 0.8]]])
    with pytest.raises(ModelError, match=r"non-finite entry in row \(s=1, a=1\)"):
        two_state_discounted(P=P)


def test_nan_in_R():
    with pytest.raises(ModelError, match=r"non-finite entry R\[0, 1\]"):
        two_state_discounted(R=np.array([[1.0, np.nan], [0.0, 0.0]]))


def test_negative_probability():
    P = np.array([[[1.5, -0.5], [1.0, 0.0]], [[0.0, 1.0], [0.2, 0.8]]])
    with pytest.raises(ModelError, match=r"negative probability P\(1 \| s=0, a=0\) = -0.5"):
        two_state_discounted(P=P)


def test_row_not_summing_to_one_names_the_pair_and_its_sum():
    P = np.array([[[0.5, 0.5], [1.0, 0.0]], [[0.0, 1.0], [0.2, 0.7]]])
    with pytest.raises(ModelError, match=r"P\(\.\|s=1, a=1\) sums to 0\.9, not 1"):
        two_state_discounted(P=P)


def test_row_sum_tolerance_is_1e_9():
    P = np.array([[[0.5, 0.5 + 5e-10], [1.0, 0.0]], [[0.0, 1.0], [0.2, 0.8]]])
    two_state_discounted(P=P)  # within tolerance: accepted
    P[0, 0, 1] = 0.5 + 1e-8
    with pytest.raises(ModelError, match="sums to"):
        two_state_discounted(P=P)


def test_non_absorbing_terminal():
    P, R, d0, term = three_state_ssp_arrays()
    P[2, 1] = [0.1, 0.0, 0.9]
    with pytest.raises(ModelError, match=r"terminal state 2 is not absorbing: P\(2 \| 2, a=1\) = 0\.9"):
        MDP.from_dense(P, R, d0, 1.0, term)


def test_rewarded_terminal():
    P, R, d0, term = three_state_ssp_arrays()
    R[2, 0] = 1.0
    with pytest.raises(ModelError, match="terminal state 2 has reward"):
        MDP.from_dense(P, R, d0, 1.0, term)


def test_d0_only_on_terminal_states():
    P, R, _, term = three_state_ssp_arrays()
    with pytest.raises(ModelError, match="d0 puts all its mass on terminal states"):
        MDP.from_dense(P, R, np.array([0.0, 0.0, 1.0]), 1.0, term)


def test_d0_not_a_distribution():
    with pytest.raises(ModelError, match="d0 sums to 0.9"):
        two_state_discounted(d0=np.array([0.4, 0.5]))
    with pytest.raises(ModelError, match=r"d0\[0\] = -0.5 is negative"):
        two_state_discounted(d0=np.array([-0.5, 1.5]))
    with pytest.raises(ModelError, match=r"d0 must have shape \(S,\) = \(2,\)"):
        two_state_discounted(d0=np.array([1.0]))


@pytest.mark.parametrize("gamma", [0.0, -0.1, 1.5, float("nan")])
def test_gamma_outside_unit_interval(gamma):
    with pytest.raises(ModelError, match=r"gamma must lie in \(0, 1\]"):
        two_state_discounted(gamma=gamma)


def test_gamma_one_needs_a_terminal_state():
    with pytest.raises(ModelError, match="gamma == 1 .* needs at least one terminal state"):
        two_state_discounted(gamma=1.0)


def test_wrong_shapes():
    with pytest.raises(ModelError, match=r"R must have shape \(S, A\)"):
        two_state_discounted(R=np.zeros(2))
    with pytest.raises(ModelError, match=r"P must have shape \(S\*A, S\) = \(4, 2\)"):
        MDP(sp.csr_matrix(np.eye(2)), np.zeros((2, 2)), np.array([0.5, 0.5]), 0.9)
    with pytest.raises(ModelError, match=r"P must have shape \(S, A, S\)"):
        MDP.from_dense(np.ones((2, 2)), np.zeros((2, 2)), np.array([0.5, 0.5]), 0.9)
    with pytest.raises(ModelError, match="terminal must be a boolean mask of shape"):
        two_state_discounted(terminal=np.array([True]))
    with pytest.raises(ModelError, match="action matrix 1 has shape"):
        MDP.from_action_matrices([np.eye(2), np.eye(3)], np.zeros((2, 2)), np.array([0.5, 0.5]), 0.9)


def test_policy_validation_messages():
    m = two_state_discounted()
    with pytest.raises(ModelError, match=r"policy\[1\] = 2 is not an action index"):
        m.as_stochastic_policy(np.array([0, 2]))
    with pytest.raises(ModelError, match="must be deterministic with shape"):
        m.as_stochastic_policy(np.ones((3, 2)) / 2)
    with pytest.raises(ModelError, match="policy row 0 sums to"):
        m.as_stochastic_policy(np.array([[0.5, 0.6], [0.5, 0.5]]))
    with pytest.raises(ModelError, match=r"policy\[0, 1\] = -0.1 is negative"):
        m.as_stochastic_policy(np.array([[1.1, -0.1], [0.5, 0.5]]))
