"""Tabular behavioural cloning: the empirical conditional action frequencies of the demonstrations.

``pi_BC(a | s) = n(s, a) / n(s)``, the maximum-likelihood stationary policy of the demonstrated actions.
It needs no model of the dynamics (thesis section 5.1); the MDP is used only to validate the data and
to report the occupancy and episode length of the cloned policy.

Rule for unvisited states (``n(s) = 0``), chosen by ``unvisited``:

* ``"uniform"`` (default): the uniform distribution over actions;
* ``"proper"``: the deterministic proper policy of :func:`safeopt.mdp.properness.proper_policy`
  (SSP only), so the cloned policy terminates from every state;
* an ``(S,)`` or ``(S, A)`` policy whose rows are copied to the unvisited states.
"""

from __future__ import annotations

import time
from collections.abc import Iterable

import numpy as np

from safeopt.errors import ModelError
from safeopt.imitation.results import TabularBCResult, evaluate_policy
from safeopt.imitation.trajectories import Trajectory, check_trajectories
from safeopt.mdp.model import MDP

__all__ = ["behavioral_cloning_tabular"]


def behavioral_cloning_tabular(
    mdp: MDP, demos: Iterable[Trajectory], *, unvisited="uniform"
) -> TabularBCResult:
    """Clone the demonstrated policy state by state (see the module docstring for unvisited states).

    Returns a :class:`~safeopt.imitation.results.TabularBCResult` with the ``(S, A)`` stochastic ``policy``,
    its exact occupancy ``mu``, the ``counts`` ``n(s, a)`` and the ``visited`` mask.
    """
    t0 = time.perf_counter()
    trajs = check_trajectories(mdp, demos)
    S, A = mdp.n_states, mdp.n_actions
    s = np.concatenate([tr.states[:-1] for tr in trajs])
    a = np.concatenate([tr.actions for tr in trajs])
    counts = np.bincount(s * A + a, minlength=S * A).reshape(S, A).astype(float)
    n_s = counts.sum(axis=1)
    visited = n_s > 0
    pi = np.empty((S, A))
    pi[visited] = counts[visited] / n_s[visited, None]
    if isinstance(unvisited, str):
        if unvisited == "uniform":
            pi[~visited] = 1.0 / A
        elif unvisited == "proper":
            if not mdp.is_episodic:
                raise ModelError("unvisited='proper' applies to SSPs only; use 'uniform' or pass a policy.")
            from safeopt.mdp.properness import proper_policy

            pi[~visited] = mdp.as_stochastic_policy(proper_policy(mdp))[~visited]
        else:
            raise ModelError(
                f"unvisited must be 'uniform', 'proper' or a policy array; got {unvisited!r}."
            )
    else:
        pi[~visited] = mdp.as_stochastic_policy(unvisited)[~visited]
    ev = evaluate_policy(mdp, pi)
    nz = counts > 0
    loglik = float((counts[nz] * np.log(pi[nz])).sum() / max(counts.sum(), 1.0))
    return TabularBCResult(
        method="behavioral_cloning",
        mu=ev.mu,
        policy=pi,
        objective=loglik,
        certificate=None,
        bound=None,
        episode_length=ev.episode_length,
        wall_time=time.perf_counter() - t0,
        counts=counts,
        visited=visited,
    )
