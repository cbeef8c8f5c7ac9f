"""The tabular MDP model: a frozen, self-validating dataclass with sparse transitions.

Notation (used throughout safeopt, the docs and the proofs):

* ``S`` states, ``A`` actions, state-action pairs flattened as ``s * A + a``.
* ``P`` : scipy.sparse CSR, shape ``(S*A, S)``; row ``s*A + a`` holds ``P(. | s, a)``.
* ``R`` : ndarray ``(S, A)``, the reward ``R(s, a)`` (safeopt maximises reward; a cost is ``-R``).
* ``d0`` : ndarray ``(S,)``, the initial-state distribution.
* ``gamma`` in ``(0, 1]``; ``gamma == 1`` is the episodic / stochastic-shortest-path (SSP) setting of
  thesis chapter 4, which needs at least one terminal state.
* ``terminal`` : bool ndarray ``(S,)``; terminal states are absorbing and reward-free (thesis eq. 4.2).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from safeopt.errors import ModelError

__all__ = ["MDP", "ROW_SUM_TOL", "check_count", "check_unit_interval", "first_nonfinite", "require_mdp"]

#: Largest allowed deviation of a transition row sum from 1.
ROW_SUM_TOL = 1e-9


def require_mdp(mdp, where: str) -> None:
    """:class:`ModelError` unless ``mdp`` is an :class:`MDP` (``where`` names the caller)."""
    if not isinstance(mdp, MDP):
        raise ModelError(f"{where} needs a safeopt.mdp.MDP as its first argument; got {type(mdp).__name__}.")


def check_count(value, name: str, *, minimum: int = 1) -> int:
    """``value`` as an ``int``; :class:`ModelError` unless it is an integer ``>= minimum`` (an iteration
    cap, a number of episodes or features): ``2.5``, ``0`` or ``-1`` would otherwise be truncated or
    silently mean "none"."""
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if not ok and isinstance(value, (float, np.floating)) and float(value).is_integer():
        ok, value = True, int(value)
    if not ok or int(value) < minimum:
        raise ModelError(f"{name} must be an integer >= {minimum}; got {value!r}.")
    return int(value)


def check_unit_interval(value, name: str, *, noun: str = "a number") -> float:
    """``value`` as a float in ``(0, 1]`` (a discount factor, a probability threshold), or a
    :class:`ModelError` naming ``name``; ``noun`` says what it is ("a number", "a probability")."""
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name} must be {noun} in (0, 1]; got {value!r}.") from exc
    if not (0.0 < out <= 1.0):
        raise ModelError(f"{name} must lie in (0, 1]; got {out}.")
    return out


def first_nonfinite(M: sp.csr_matrix, n_actions: int) -> tuple[int, int, int, float] | None:
    """The first stored non-finite entry of a CSR matrix whose row ``s*A + a`` belongs to (s, a):
    ``(s, a, column, value)``, or None when every stored entry is finite."""
    bad = np.flatnonzero(~np.isfinite(M.data))
    if not bad.size:
        return None
    k = int(bad[0])
    row = int(np.searchsorted(M.indptr, k, side="right") - 1)
    return row // n_actions, row % n_actions, int(M.indices[k]), float(M.data[k])


def _as_float_array(x, name: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name} must be numeric; could not convert it to floats ({exc}).") from exc
    return arr


@dataclass(frozen=True, eq=False)
class MDP:
    """A finite MDP with sparse transitions, validated at construction.

    Parameters
    ----------
    P:
        Transition matrix, anything scipy.sparse accepts (or a dense 2-D array), shape ``(S*A, S)``;
        row ``s*A + a`` is ``P(. | s, a)``. Stored as CSR with explicit zeros removed.
    R:
        Rewards, shape ``(S, A)``.
    d0:
        Initial distribution, shape ``(S,)``; nonnegative, sums to 1.
    gamma:
        Discount factor in ``(0, 1]``. ``1`` means episodic (SSP): at least one terminal state is then
        required, and values count expected total reward until termination.
    terminal:
        Boolean mask ``(S,)`` of terminal states, or ``None`` for none. Terminal states must be
        absorbing (``P(s | s, a) = 1``) and reward-free (``R(s, a) = 0``), thesis eq. 4.2.

    Raises
    ------
    ModelError
        On wrong shapes, NaN or infinite entries, negative probabilities, rows not summing to 1
        (the message names the first offending ``(s, a)`` and its sum), non-absorbing or rewarded
        terminal states, ``d0`` not a distribution or supported only on terminal states, and
        ``gamma`` outside ``(0, 1]`` or ``gamma == 1`` without a terminal state.
    """

    P: sp.csr_matrix
    R: np.ndarray
    d0: np.ndarray
    gamma: float
    terminal: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        R = _checked_rewards(self.R)
        S, A = R.shape
        P = _checked_transitions(self.P, S, A, R.shape)
        d0 = _checked_initial(self.d0, S)
        gamma = _checked_gamma(self.gamma)
        terminal = _checked_terminal(self.terminal, S, gamma)
        _check_terminal_states(P, R, d0, terminal)
        for arr in (R, d0, terminal, P.data, P.indices, P.indptr):
            arr.setflags(write=False)
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "d0", d0)
        object.__setattr__(self, "gamma", gamma)
        object.__setattr__(self, "terminal", terminal)

    # ------------------------------------------------------------------ sizes and views
    @property
    def n_states(self) -> int:
        """Number of states ``S``."""
        return self.R.shape[0]

    @property
    def n_actions(self) -> int:
        """Number of actions ``A``."""
        return self.R.shape[1]

    @property
    def is_episodic(self) -> bool:
        """True for the SSP setting (``gamma == 1``)."""
        return self.gamma == 1.0

    @cached_property
    def transient(self) -> np.ndarray:
        """Indices of the non-terminal states, shape ``(S_T,)``."""
        return np.flatnonzero(~self.terminal)

    @cached_property
    def transient_pairs(self) -> np.ndarray:
        """Flat indices ``s*A + a`` of the state-action pairs of transient states, shape ``(S_T*A,)``."""
        A = self.n_actions
        return (self.transient[:, None] * A + np.arange(A)[None, :]).ravel()

    def policy_matrix(self, policy) -> sp.csr_matrix:
        """The sparse ``(S, S*A)`` matrix ``Pi`` with ``Pi[s, s*A + a] = pi(a|s)``.

        ``policy`` is a deterministic ``(S,)`` integer array or a stochastic ``(S, A)`` array.
        ``Pi @ P`` is the state-to-state transition matrix under the policy.
        """
        pi = self.as_stochastic_policy(policy)
        S, A = pi.shape
        rows = np.repeat(np.arange(S), A)
        cols = np.arange(S * A)
        return sp.csr_matrix((pi.ravel(), (rows, cols)), shape=(S, S * A))

    def as_stochastic_policy(self, policy) -> np.ndarray:
        """Validate ``policy`` and return it as an ``(S, A)`` row-stochastic array.

        Accepts a deterministic policy (integer array of shape ``(S,)`` with entries in ``[0, A)``) or a
        stochastic one (``(S, A)``, nonnegative rows summing to 1 within 1e-9).
        """
        S, A = self.n_states, self.n_actions
        arr = np.asarray(policy)
        if arr.ndim == 1:
            if arr.shape != (S,):
                raise ModelError(f"a deterministic policy must have shape ({S},); got {arr.shape}.")
            if not np.issubdtype(arr.dtype, np.integer):
                if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
                    raise ModelError("a deterministic policy must hold integer action indices.")
                arr = arr.astype(int)
            if np.any((arr < 0) | (arr >= A)):
                s = int(np.flatnonzero((arr < 0) | (arr >= A))[0])
                raise ModelError(f"policy[{s}] = {arr[s]} is not an action index in [0, {A}).")
            out = np.zeros((S, A))
            out[np.arange(S), arr] = 1.0
            return out
        if arr.shape != (S, A):
            raise ModelError(
                f"a policy must be deterministic with shape ({S},) or stochastic with shape ({S}, {A}); "
                f"got {arr.shape}."
            )
        arr = arr.astype(float)
        if not np.all(np.isfinite(arr)):
            raise ModelError("the policy has NaN or infinite entries.")
        if np.any(arr < 0):
            s, a = np.argwhere(arr < 0)[0]
            raise ModelError(f"policy[{s}, {a}] = {arr[s, a]:.6g} is negative; pi(a|s) must be >= 0.")
        sums = arr.sum(axis=1)
        bad = np.flatnonzero(np.abs(sums - 1.0) > ROW_SUM_TOL)
        if bad.size:
            s = int(bad[0])
            raise ModelError(f"policy row {s} sums to {sums[s]:.12g}, not 1; pi(.|s) must be a distribution.")
        return arr

    def transition_under(self, policy) -> sp.csr_matrix:
        """State-to-state transition matrix ``P_pi``, sparse ``(S, S)``."""
        return (self.policy_matrix(policy) @ self.P).tocsr()

    def reward_under(self, policy) -> np.ndarray:
        """Expected one-step reward ``r_pi(s) = sum_a pi(a|s) R(s, a)``, shape ``(S,)``."""
        return (self.as_stochastic_policy(policy) * self.R).sum(axis=1)

    # ------------------------------------------------------------------ builders and conversions
    @classmethod
    def from_dense(cls, P, R, d0, gamma: float, terminal=None) -> MDP:
        """Build from a dense transition array ``P[s, a, s']`` of shape ``(S, A, S)``.

        Meant for small models and tests; large models should build the sparse ``(S*A, S)`` matrix.
        """
        P = _as_float_array(P, "P")
        if P.ndim != 3 or P.shape[0] != P.shape[2]:
            raise ModelError(f"P must have shape (S, A, S); got {P.shape}.")
        S, A, _ = P.shape
        return cls(sp.csr_matrix(P.reshape(S * A, S)), R, d0, gamma, terminal)

    @classmethod
    def from_action_matrices(cls, Ps: Sequence, R, d0, gamma: float, terminal=None) -> MDP:
        """Build from per-action matrices ``Ps[a]`` of shape ``(S, S)`` (dense or sparse).

        ``Ps[a][s, s'] = P(s' | s, a)``, the layout of pymdptoolbox and most textbooks.
        """
        if len(Ps) == 0:
            raise ModelError("from_action_matrices needs at least one action matrix.")
        mats = [sp.csr_matrix(M, dtype=float) for M in Ps]
        S = mats[0].shape[0]
        for a, M in enumerate(mats):
            if M.shape != (S, S):
                raise ModelError(f"action matrix {a} has shape {M.shape}; every one must be ({S}, {S}).")
        A = len(mats)
        # Interleave rows: stacked row a*S + s must land at s*A + a.
        stacked = sp.vstack(mats, format="csr")
        order = (np.arange(S)[:, None] + S * np.arange(A)[None, :]).ravel()
        return cls(stacked[order], R, d0, gamma, terminal)

    @classmethod
    def from_gymnasium(cls, env, *, gamma: float = 1.0, d0=None) -> MDP:
        """Import the model ``env.unwrapped.P`` of a gymnasium toy-text environment (FrozenLake, Taxi,
        CliffWalking): ``S + 1`` states, the last one an added terminal state that every ``done``
        transition leads to; ``R(s, a)`` the expected reward. Conventions and errors:
        :func:`safeopt.mdp.gymnasium_import.mdp_from_gymnasium`.
        """
        from safeopt.mdp.gymnasium_import import mdp_from_gymnasium

        return mdp_from_gymnasium(env, gamma=gamma, d0=d0)

    def to_dense(self) -> np.ndarray:
        """Dense transition array ``P[s, a, s']`` of shape ``(S, A, S)`` (small models only)."""
        S, A = self.n_states, self.n_actions
        return self.P.toarray().reshape(S, A, S)

    def to_action_matrices(self) -> list[sp.csr_matrix]:
        """Per-action sparse matrices ``[P_a]`` with ``P_a[s, s'] = P(s'|s, a)``."""
        S, A = self.n_states, self.n_actions
        return [self.P[np.arange(S) * A + a] for a in range(A)]

    def with_rewards(self, R) -> MDP:
        """The same dynamics with another reward array ``R`` of shape ``(S, A)``."""
        return MDP(self.P, R, self.d0, self.gamma, self.terminal)

    def with_initial(self, d0) -> MDP:
        """The same MDP with another initial distribution ``d0`` of shape ``(S,)``."""
        return MDP(self.P, self.R, d0, self.gamma, self.terminal)

    def __repr__(self) -> str:
        kind = "episodic (SSP)" if self.is_episodic else f"discounted, gamma={self.gamma:g}"
        return (
            f"MDP(S={self.n_states}, A={self.n_actions}, {kind}, terminal={int(self.terminal.sum())}, "
            f"nnz(P)={self.P.nnz})"
        )


def _checked_rewards(R_in) -> np.ndarray:
    """R as a finite float (S, A) array with S, A >= 1, or a ModelError naming the entry."""
    R = _as_float_array(R_in, "R")
    if R.ndim != 2:
        raise ModelError(f"R must have shape (S, A); got an array of shape {R.shape}.")
    if R.shape[0] == 0 or R.shape[1] == 0:
        raise ModelError(f"R must have at least one state and one action; got shape {R.shape}.")
    if not np.all(np.isfinite(R)):
        s, a = np.argwhere(~np.isfinite(R))[0]
        raise ModelError(f"R has a non-finite entry R[{s}, {a}] = {R[s, a]}; rewards must be finite.")
    return R


def _checked_transitions(P_in, S: int, A: int, r_shape: tuple) -> sp.csr_matrix:
    """P as a CSR (S*A, S) matrix of finite, non-negative, row-stochastic entries (a copy)."""
    if sp.issparse(P_in):
        P = sp.csr_matrix(P_in, dtype=float, copy=True)
    else:
        dense = _as_float_array(P_in, "P")
        if dense.ndim != 2:
            raise ModelError(
                f"P must be a 2-D (S*A, S) matrix; got shape {dense.shape}. "
                "Use MDP.from_dense for an (S, A, S) array."
            )
        P = sp.csr_matrix(dense)
    if P.shape != (S * A, S):
        raise ModelError(
            f"P must have shape (S*A, S) = ({S * A}, {S}) to match R of shape {r_shape}; "
            f"got {P.shape}. Row s*A + a holds P(.|s, a)."
        )
    P.sum_duplicates()
    bad_entry = first_nonfinite(P, A)
    if bad_entry is not None:
        s, a, col, val = bad_entry
        raise ModelError(f"P has a non-finite entry in row (s={s}, a={a}), next state {col}: {val}.")
    if np.any(P.data < 0):
        k = int(np.flatnonzero(P.data < 0)[0])
        row = int(np.searchsorted(P.indptr, k, side="right") - 1)
        raise ModelError(
            f"P has a negative probability P({P.indices[k]} | s={row // A}, a={row % A}) "
            f"= {P.data[k]:.6g}; probabilities must be >= 0."
        )
    P.eliminate_zeros()
    row_sums = np.asarray(P.sum(axis=1)).ravel()
    bad = np.flatnonzero(np.abs(row_sums - 1.0) > ROW_SUM_TOL)
    if bad.size:
        row = int(bad[0])
        raise ModelError(
            f"P(.|s={row // A}, a={row % A}) sums to {row_sums[row]:.12g}, not 1 "
            f"({bad.size} row(s) off by more than {ROW_SUM_TOL:g}); each row s*A + a of P must be "
            "a probability distribution over next states."
        )
    return P


def _checked_initial(d0_in, S: int) -> np.ndarray:
    """d0 as a float (S,) probability vector, or a ModelError saying how it is not one."""
    d0 = _as_float_array(d0_in, "d0")
    if d0.shape != (S,):
        raise ModelError(f"d0 must have shape (S,) = ({S},); got {d0.shape}.")
    if not np.all(np.isfinite(d0)):
        raise ModelError("d0 has a non-finite entry; it must be a probability distribution.")
    if np.any(d0 < 0):
        s = int(np.flatnonzero(d0 < 0)[0])
        raise ModelError(f"d0[{s}] = {d0[s]:.6g} is negative; d0 must be a probability distribution.")
    if abs(d0.sum() - 1.0) > ROW_SUM_TOL:
        raise ModelError(f"d0 sums to {d0.sum():.12g}, not 1; normalise it (d0 / d0.sum()).")
    return d0


def _checked_gamma(gamma_in) -> float:
    """gamma as a float in (0, 1]."""
    return check_unit_interval(gamma_in, "gamma")


def _checked_terminal(terminal_in, S: int, gamma: float) -> np.ndarray:
    """The terminal mask as a bool (S,) array (None: no terminal state); gamma = 1 needs one."""
    if terminal_in is None:
        terminal = np.zeros(S, dtype=bool)
    else:
        terminal = np.asarray(terminal_in)
        if terminal.shape != (S,):
            raise ModelError(f"terminal must be a boolean mask of shape ({S},); got {terminal.shape}.")
        if terminal.dtype != bool:
            if not np.all(np.isin(terminal, (0, 1))):
                raise ModelError("terminal must be a boolean mask (True for terminal states).")
            terminal = terminal.astype(bool)
    if gamma == 1.0 and not terminal.any():
        raise ModelError(
            "gamma == 1 (episodic / SSP) needs at least one terminal state: pass terminal=mask, "
            "or use gamma < 1 for a discounted MDP."
        )
    return terminal


def _check_terminal_states(P: sp.csr_matrix, R: np.ndarray, d0: np.ndarray, terminal: np.ndarray) -> None:
    """Terminal states are absorbing and reward-free (thesis eq. 4.2), and d0 is not all on them."""
    term_idx = np.flatnonzero(terminal)
    if not term_idx.size:
        return
    A = R.shape[1]
    rows = (term_idx[:, None] * A + np.arange(A)[None, :]).ravel()
    self_prob = np.asarray(P[rows, np.repeat(term_idx, A)]).ravel()
    bad = np.flatnonzero(np.abs(self_prob - 1.0) > ROW_SUM_TOL)
    if bad.size:
        r = int(rows[bad[0]])
        raise ModelError(
            f"terminal state {r // A} is not absorbing: P({r // A} | {r // A}, a={r % A}) = "
            f"{self_prob[bad[0]]:.6g}; terminal states must have P(s|s, a) = 1 for every a "
            "(thesis eq. 4.2)."
        )
    Rt = R[term_idx]
    if np.any(Rt != 0):
        i, a = np.argwhere(Rt != 0)[0]
        raise ModelError(
            f"terminal state {term_idx[i]} has reward R[{term_idx[i]}, {a}] = {Rt[i, a]:.6g}; "
            "terminal states must be reward-free (thesis eq. 4.2)."
        )
    if d0[~terminal].sum() <= 0:
        raise ModelError("d0 puts all its mass on terminal states; give some mass to a non-terminal state.")
