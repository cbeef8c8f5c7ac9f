"""Validation of a set of states given by the user (the forbidden set ``S_forbidden`` of thesis 4.2.1)."""

from __future__ import annotations

import numpy as np

from safeopt.errors import ModelError
from safeopt.mdp.model import MDP, check_unit_interval, require_mdp
from safeopt.mdp.properness import _list

__all__ = ["state_mask", "check_delta"]


def state_mask(mdp: MDP, states, *, name: str = "forbidden") -> np.ndarray:
    """A boolean mask ``(S,)`` from a mask or a list of state indices, validated.

    ``states`` is a boolean array of shape ``(S,)`` or an integer array/sequence of state indices. The
    set must be nonempty and disjoint from the terminal states (a terminal state is absorbing and
    reward-free, thesis eq. 4.2, so it cannot also be a state to avoid). Raises :class:`ModelError`
    naming the problem.
    """
    require_mdp(mdp, "the safety layer")
    S = mdp.n_states
    arr = np.asarray(states)
    if arr.dtype == bool:
        if arr.shape != (S,):
            raise ModelError(f"the {name} mask must have shape ({S},); got {arr.shape}.")
        mask = arr.copy()
    else:
        if arr.size and not np.issubdtype(arr.dtype, np.integer):
            raise ModelError(
                f"{name} must be a boolean mask of shape ({S},) or integer state indices; got dtype {arr.dtype}."
            )
        idx = arr.astype(int).ravel()
        if np.any((idx < 0) | (idx >= S)):
            bad = idx[(idx < 0) | (idx >= S)]
            raise ModelError(f"{name} state index(es) {_list(bad)} out of range [0, {S}).")
        mask = np.zeros(S, dtype=bool)
        mask[idx] = True
    if not mask.any():
        raise ModelError(f"the {name} set is empty; give at least one state to avoid.")
    overlap = mask & mdp.terminal
    if overlap.any():
        raise ModelError(
            f"{name} state(s) {_list(np.flatnonzero(overlap))} are terminal; a {name} state must be "
            "transient (terminal states are absorbing and reward-free, thesis eq. 4.2)."
        )
    return mask


def check_delta(delta, *, name: str = "delta") -> float:
    """``delta`` as a float in ``(0, 1]`` (a probability threshold), or :class:`ModelError`."""
    return check_unit_interval(delta, name, noun="a probability")
