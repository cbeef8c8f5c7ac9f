"""The switching policy of thesis eq. 4.12 and the condition under which it is provably no less safe.

``pi(s) = pi_safe(s)`` on the unsafe states, ``pi_IL(s)`` elsewhere (eq. 4.12).

What holds (proved in proofs/switching_policy.md and proofs/SwitchingPolicy.v, tested in
tests/safety/test_guarantees.py): let ``x_IL(s)`` be the
probability that ``pi_IL`` ever enters ``F`` from ``s``. If on every switched state ``s``

    sum_a pi_safe(a|s) sum_s' P(s'|s, a) x_IL(s')  <=  x_IL(s)          (one-step improvement)

then the switching policy enters ``F`` with probability ``<= x_IL(s)`` from **every** start state ``s``
(``x_IL`` is a super-fixed point of the switching policy's reach operator, whose least fixed point is
the switching policy's failure probability). Without the condition it can be worse than pure imitation
from some states, even with ``pi_safe`` optimal for the artificial reward and either unsafe-set
definition (counterexample in the tests): ``pi_safe`` may move into states where ``pi_IL`` is unsafe.
:func:`certified_switching_policy` switches only where the condition holds, so it is always as safe.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.errors import ModelError
from safeopt.mdp.model import MDP, ROW_SUM_TOL
from safeopt.safety.reach import reach_probability
from safeopt.safety.unsafe import UnsafeSet

__all__ = ["ImprovementCheck", "switching_policy", "improvement_condition", "certified_switching_policy"]


def _unsafe_mask(unsafe, S: int) -> np.ndarray:
    mask = unsafe.mask if isinstance(unsafe, UnsafeSet) else np.asarray(unsafe)
    if mask.shape != (S,) or mask.dtype != bool:
        raise ModelError(
            f"unsafe must be an UnsafeSet or a boolean mask of shape ({S},); got "
            f"{mask.dtype} array of shape {mask.shape}."
        )
    return mask


def _as_policy(policy, name: str) -> np.ndarray:
    arr = np.asarray(policy)
    if arr.ndim == 1:
        if not np.issubdtype(arr.dtype, np.integer) or np.any(arr < 0):
            raise ModelError(f"{name} of shape {arr.shape} must hold nonnegative integer action indices.")
        return arr
    if arr.ndim != 2:
        raise ModelError(f"{name} must have shape (S,) (deterministic) or (S, A) (stochastic); got {arr.shape}.")
    arr = arr.astype(float)
    if np.any(~np.isfinite(arr)) or np.any(arr < 0) or np.any(np.abs(arr.sum(axis=1) - 1) > ROW_SUM_TOL):
        raise ModelError(f"{name} of shape {arr.shape} must have nonnegative rows summing to 1.")
    return arr


def switching_policy(pi_il, pi_safe, unsafe):
    """Thesis eq. 4.12: ``pi_safe`` on the unsafe states, ``pi_il`` elsewhere.

    ``pi_il``, ``pi_safe``: deterministic ``(S,)`` int or stochastic ``(S, A)``; ``unsafe``: an
    :class:`~safeopt.safety.unsafe.UnsafeSet` or a boolean mask ``(S,)``. Returns ``(S,)`` int if both
    policies are deterministic, else an ``(S, A)`` stochastic policy. :class:`ModelError` on shapes that
    do not agree.
    """
    a = _as_policy(pi_il, "pi_il")
    b = _as_policy(pi_safe, "pi_safe")
    S = a.shape[0]
    if b.shape[0] != S:
        raise ModelError(f"pi_il and pi_safe disagree on the number of states: {a.shape} vs {b.shape}.")
    mask = _unsafe_mask(unsafe, S)
    if a.ndim == 1 and b.ndim == 1:
        return np.where(mask, b, a).astype(int)
    A = a.shape[1] if a.ndim == 2 else b.shape[1]
    if a.ndim == 2 and b.ndim == 2 and a.shape != b.shape:
        raise ModelError(f"pi_il and pi_safe have different shapes {a.shape} and {b.shape}.")
    one_hot = []
    for p, name in ((a, "pi_il"), (b, "pi_safe")):
        if p.ndim == 1:
            if np.any(p >= A):
                raise ModelError(f"{name} has an action index >= A = {A} (the other policy's action count).")
            q = np.zeros((S, A))
            q[np.arange(S), p] = 1.0
            p = q
        one_hot.append(p)
    return np.where(mask[:, None], one_hot[1], one_hot[0])


@dataclass(frozen=True, eq=False)
class ImprovementCheck:
    """The one-step improvement condition of :mod:`safeopt.safety.switching`, state by state.

    Attributes
    ----------
    x_il:
        ``(S,)`` failure probability of ``pi_il`` (probability of ever entering ``F``).
    q_safe:
        ``(S,)`` ``sum_a pi_safe(a|s) sum_s' P(s'|s,a) x_il(s')``: one step of ``pi_safe``, then ``pi_il``.
    switched:
        ``(S,)`` bool, the states where the switching policy uses ``pi_safe`` (unsafe, not forbidden,
        not terminal; in ``F`` the failure has already happened and the action is irrelevant).
    satisfied:
        ``(S,)`` bool, switched states where ``q_safe <= x_il + tol``.
    tol:
        Allowance for the error of the exact solve (its certified bound) and rounding.
    """

    x_il: np.ndarray
    q_safe: np.ndarray
    switched: np.ndarray
    satisfied: np.ndarray
    tol: float

    @property
    def holds(self) -> bool:
        """True if the condition holds on every switched state (then the guarantee applies)."""
        return bool(np.all(self.satisfied[self.switched]))

    @property
    def violated(self) -> np.ndarray:
        """Indices of the switched states where the condition fails, ``(k,)`` int."""
        return np.flatnonzero(self.switched & ~self.satisfied)


def improvement_condition(mdp: MDP, pi_il, pi_safe, unsafe, forbidden) -> ImprovementCheck:
    """Check the one-step improvement condition of ``pi_safe`` against ``pi_il`` on the unsafe states."""
    pi_il = mdp.as_stochastic_policy(pi_il)
    pi_safe = mdp.as_stochastic_policy(pi_safe)
    mask = _unsafe_mask(unsafe, mdp.n_states)
    r = reach_probability(mdp, forbidden, policy=pi_il)
    x = r.probability
    Q = (mdp.P @ x).reshape(mdp.n_states, mdp.n_actions)
    q_safe = (pi_safe * Q).sum(axis=1)
    switched = mask & ~r.target & ~mdp.terminal
    tol = r.bound + 16 * np.finfo(float).eps
    satisfied = switched & (q_safe <= x + tol)
    return ImprovementCheck(x, q_safe, switched, satisfied, float(tol))


def certified_switching_policy(mdp: MDP, pi_il, pi_safe, unsafe, forbidden):
    """Eq. 4.12 restricted to the unsafe states where the one-step improvement condition holds.

    Never less safe than ``pi_il`` from any start state (see the module docstring). Returns
    ``(policy, check)`` with the policy as in :func:`switching_policy` and the
    :class:`ImprovementCheck` (``check.violated`` lists the unsafe states left to ``pi_il``).
    """
    check = improvement_condition(mdp, pi_il, pi_safe, unsafe, forbidden)
    return switching_policy(pi_il, pi_safe, check.satisfied), check
