"""``SafetyReport``: what any policy does with respect to a forbidden set, computed exactly.

For a policy ``pi`` and a forbidden set ``F`` it holds, per start state: the probability of ever
entering ``F`` (exact sparse solve, :func:`~safeopt.safety.reach.reach_probability`), the expected number
of visits to ``F`` and of entries into ``F`` (an entry is a time ``t`` with ``s_t in F`` and ``t = 0`` or
``s_{t-1} not in F``), the expected episode length, properness, and the residual and certified error
bound of the solve. Always ``P(ever enter F) <= E[entries] <= E[visits]`` (Markov's inequality and
``entries <= visits``); the safe imitation LP constrains ``E[entries]`` from ``d0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from safeopt.mdp.model import MDP
from safeopt.mdp.properness import improper_states
from safeopt.safety.forbidden import state_mask
from safeopt.safety.reach import reach_probability

__all__ = ["SafetyReport", "safety_report"]


@dataclass(frozen=True, eq=False)
class SafetyReport:
    """Exact safety quantities of one policy (arrays ``(S,)`` indexed by the start state).

    Attributes
    ----------
    failure_probability:
        ``P(ever enter F | s_0 = s)``; 1 on ``F``, 0 on terminal states.
    failure_from_d0:
        ``d0 . failure_probability``.
    worst_failure:
        ``max`` of ``failure_probability`` over the transient states outside ``F`` (the worst start).
    expected_visits, expected_entries:
        Expected visits to / entries into ``F`` before termination (``inf`` from improper states).
    entries_from_d0, visits_from_d0:
        Their expectations from ``d0``.
    expected_episode_length:
        Expected number of steps to termination (0 on terminal states, ``inf`` from improper states).
    episode_length_from_d0:
        ``d0 . expected_episode_length``.
    is_proper:
        True if the policy terminates with probability 1 from every state.
    improper_states:
        ``(k,)`` int, the states from which it does not.
    residual:
        Largest residual of the linear solves.
    bound:
        Certified bound on the error of ``failure_probability`` (``||.||_inf``).
    forbidden:
        ``(S,)`` bool.
    """

    failure_probability: np.ndarray
    failure_from_d0: float
    worst_failure: float
    expected_visits: np.ndarray
    expected_entries: np.ndarray
    visits_from_d0: float
    entries_from_d0: float
    expected_episode_length: np.ndarray
    episode_length_from_d0: float
    is_proper: bool
    improper_states: np.ndarray
    residual: float
    bound: float
    forbidden: np.ndarray

    def summary(self) -> dict:
        """The scalar quantities as a plain dict (for tables and JSON)."""
        return {
            "failure_from_d0": self.failure_from_d0,
            "worst_failure": self.worst_failure,
            "entries_from_d0": self.entries_from_d0,
            "visits_from_d0": self.visits_from_d0,
            "episode_length_from_d0": self.episode_length_from_d0,
            "is_proper": self.is_proper,
            "n_improper_states": int(self.improper_states.size),
            "residual": self.residual,
            "bound": self.bound,
        }


def _expected_counts(mdp: MDP, Ppi: sp.csr_matrix, rhs: np.ndarray, good: np.ndarray):
    """Solve ``(I - Q) v_j = rhs[:, j]`` on the states ``good`` (closed under the chain), one LU for all
    columns ``j``; ``inf`` on the other transient states. Returns ``(v (S, k), max residual)``."""
    v = np.zeros((mdp.n_states, rhs.shape[1]))
    v[~good & ~mdp.terminal] = np.inf
    idx = np.flatnonzero(good & ~mdp.terminal)
    if idx.size == 0:
        return v, 0.0
    M = (sp.identity(idx.size, format="csc") - Ppi[idx][:, idx]).tocsc()
    lu = spla.splu(M)
    b = rhs[idx]
    sol = lu.solve(b)
    sol = sol + lu.solve(b - M @ sol)  # one step of iterative refinement
    v[idx] = sol
    return v, float(np.abs(M @ sol - b).max(initial=0.0))


def safety_report(mdp: MDP, policy, forbidden) -> SafetyReport:
    """The :class:`SafetyReport` of ``policy`` (deterministic ``(S,)`` or stochastic ``(S, A)``).

    ``forbidden``: boolean mask ``(S,)`` or indices (nonempty, not terminal). The expected counts are
    exact solves on the states from which the policy is proper (their successors are proper too) and
    ``inf`` on the others; for a discounted MDP without terminal states every count is ``inf`` unless
    ``F`` is unreachable, and the episode length is reported as ``inf``.
    """
    F = state_mask(mdp, forbidden)
    pi = mdp.as_stochastic_policy(policy)
    reach = reach_probability(mdp, F, policy=pi)
    Ppi = mdp.transition_under(pi)
    bad = improper_states(mdp, pi) if mdp.is_episodic else np.flatnonzero(~mdp.terminal)
    good = np.ones(mdp.n_states, dtype=bool)
    good[bad] = False
    fF = F.astype(float)
    # entries: e(s) = [s in F] + sum_s' P(s'|s) e(s') - [s in F] P(F|s)  (no recount while staying in F)
    rhs = np.stack([fF, fF - fF * np.asarray(Ppi @ fF).ravel(), np.ones(mdp.n_states)], axis=1)
    counts, r_counts = _expected_counts(mdp, Ppi, rhs, good)
    visits, entries, length = (np.ascontiguousarray(counts[:, j]) for j in range(3))
    x = reach.probability
    inner = ~F & ~mdp.terminal
    d0 = mdp.d0

    def dot(v: np.ndarray) -> float:
        w = d0 > 0
        return float(d0[w] @ v[w])

    for arr in (x, visits, entries, length, bad):
        arr.setflags(write=False)
    return SafetyReport(
        failure_probability=x,
        failure_from_d0=dot(x),
        worst_failure=float(x[inner].max(initial=0.0)),
        expected_visits=visits,
        expected_entries=entries,
        visits_from_d0=dot(visits),
        entries_from_d0=dot(entries),
        expected_episode_length=length,
        episode_length_from_d0=dot(length),
        is_proper=bool(bad.size == 0),
        improper_states=bad,
        residual=max(reach.residual, r_counts),
        bound=reach.bound,
        forbidden=F,
    )
