"""The unsafe set ``S_unsafe`` (thesis eq. 4.11), in the printed one-step form and the intended reach form.

Two definitions, for a forbidden set ``F`` and a threshold ``delta`` in ``(0, 1]``:

* ``definition="one-step"`` (eq. 4.11 as printed): ``s`` is unsafe iff ``P(F | s, a) >= delta`` for
  **every** action ``a``, where ``P(F | s, a) = sum_{s' in F} P(s' | s, a)``. The printed quantifier
  "for all ``a`` and ``s' in F``" is read with the forbidden states *pooled*: the event is "the next state
  is forbidden". The literal per-state reading (each forbidden state separately hit with probability
  ``>= delta`` under every action) is contained in the pooled one and is empty as soon as two forbidden
  states are further apart than one step, which defeats the purpose; the pooled reading also makes the
  one-step set a subset of the reach set (below). Forbidden states are judged by the same rule (their
  own next step), terminal states are never unsafe.
* ``definition="reach"`` (the text's intent, "the probability of reaching a forbidden state is greater
  than delta"): ``s`` is unsafe iff even the safest policy enters ``F`` with probability ``>= delta``,
  i.e. ``Pmin(s) >= delta`` with ``Pmin`` from :func:`~safeopt.safety.reach.reach_probability` (so every
  forbidden state is unsafe: it is already in ``F``).

Both sets grow as ``delta`` decreases, and one-step is a subset of reach, because
``Pmin(s) >= min_a P(F | s, a)`` (the first step alone enters ``F`` with at least that probability).
The comparison uses ``>=`` as eq. 4.11 does (the text says "greater than").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.errors import ModelError
from safeopt.mdp.model import MDP
from safeopt.safety.forbidden import check_delta, state_mask
from safeopt.safety.reach import reach_probability

__all__ = ["UnsafeSet", "unsafe_states", "one_step_probability", "DEFINITIONS"]

DEFINITIONS = ("one-step", "reach")


@dataclass(frozen=True, eq=False)
class UnsafeSet:
    """An unsafe set with the probabilities that decided it.

    Attributes
    ----------
    mask:
        ``(S,)`` bool, True on unsafe states.
    probability:
        ``(S,)``: ``min_a P(F | s, a)`` for ``"one-step"``, ``Pmin(s)`` for ``"reach"``; ``s`` is unsafe iff
        ``probability[s] >= delta``.
    delta:
        The threshold ``delta_safety``.
    definition:
        ``"one-step"`` or ``"reach"``.
    bound:
        Certified bound on the error of ``probability`` (rounding only for one-step).
    forbidden:
        ``(S,)`` bool, the forbidden set.
    """

    mask: np.ndarray
    probability: np.ndarray
    delta: float
    definition: str
    bound: float
    forbidden: np.ndarray

    @property
    def states(self) -> np.ndarray:
        """Indices of the unsafe states, ``(k,)`` int, sorted."""
        return np.flatnonzero(self.mask)

    @property
    def margin(self) -> np.ndarray:
        """``(S,)`` ``probability - delta``; entries within ``bound`` of 0 are decided by rounding."""
        return self.probability - self.delta


def one_step_probability(mdp: MDP, forbidden) -> np.ndarray:
    """``P(F | s, a) = sum_{s' in F} P(s' | s, a)``, shape ``(S, A)`` (one sparse product)."""
    F = state_mask(mdp, forbidden)
    return np.asarray(mdp.P @ F.astype(float)).reshape(mdp.n_states, mdp.n_actions)


def unsafe_states(mdp: MDP, forbidden, delta, *, definition: str = "reach") -> UnsafeSet:
    """The unsafe set of thesis eq. 4.11 under ``definition`` (see the module docstring).

    Parameters
    ----------
    forbidden:
        Boolean mask ``(S,)`` or indices of the forbidden states (nonempty, not terminal).
    delta:
        ``delta_safety`` in ``(0, 1]`` (the thesis uses 0.05).
    definition:
        ``"one-step"`` (eq. 4.11 as printed) or ``"reach"`` (``Pmin >= delta``).
    """
    F = state_mask(mdp, forbidden)
    delta = check_delta(delta, name="delta")
    if definition == "one-step":
        p = one_step_probability(mdp, F).min(axis=1)
        p[mdp.terminal] = 0.0
        bound = 4 * np.finfo(float).eps * float(np.diff(mdp.P.indptr).max(initial=1))
    elif definition == "reach":
        r = reach_probability(mdp, F, mode="min")
        p, bound = r.probability.copy(), r.bound
    else:
        raise ModelError(f"definition must be one of {DEFINITIONS}; got {definition!r}.")
    mask = (p >= delta) & ~mdp.terminal
    for arr in (mask, p):
        arr.setflags(write=False)
    return UnsafeSet(mask, p, delta, definition, float(bound), F)
