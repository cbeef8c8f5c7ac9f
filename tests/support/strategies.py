"""Hypothesis strategies for reference problems (shared by the test files)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from hypothesis import strategies as st

from safeopt.testing import random_mdp


@st.composite
def discounted_mdps(draw, max_states: int = 50, max_actions: int = 5):
    seed = draw(st.integers(0, 2**32 - 1))
    S = draw(st.integers(1, max_states))
    A = draw(st.integers(1, max_actions))
    gamma = draw(st.sampled_from([0.5, 0.9, 0.95, 0.99]))
    rng = np.random.default_rng(seed)
    return random_mdp(rng, S, A, gamma=gamma, branching=draw(st.integers(1, 4)))


@st.composite
def ssp_mdps(draw, max_states: int = 50, max_actions: int = 5, negative: bool = True):
    """Episodic MDPs in which every policy is proper; rewards strictly negative if ``negative``."""
    seed = draw(st.integers(0, 2**32 - 1))
    S = draw(st.integers(2, max_states))
    A = draw(st.integers(1, max_actions))
    n_T = draw(st.integers(1, max(1, min(3, S - 1))))
    rng = np.random.default_rng(seed)
    rr = (-1.0, -0.05) if negative else (-1.0, 1.0)
    return random_mdp(rng, S, A, gamma=1.0, n_terminal=n_T, branching=draw(st.integers(1, 4)), reward_range=rr)


def mdps(max_states: int = 50, max_actions: int = 5):
    """Discounted MDPs and SSPs."""
    return st.one_of(discounted_mdps(max_states, max_actions), ssp_mdps(max_states, max_actions))


def hide_states(rng: np.random.Generator, mdp, n_hidden: int):
    """``mdp`` changed so that ``d0`` misses states: the first ``n_hidden`` transient states are never
    entered from the others (their transitions there are moved to another visible state, terminal when
    there is one, so every policy stays proper), and ``d0`` is a point mass, or a random distribution, on
    the remaining transient states. The hidden states keep their own transitions to everywhere."""
    from safeopt import MDP

    S, A = mdp.n_states, mdp.n_actions
    transient = np.flatnonzero(~mdp.terminal)
    hidden = transient[:n_hidden]
    visible = np.setdiff1d(np.arange(S), hidden)
    P = mdp.P.tocoo()
    src = P.row // A
    into_hidden = np.isin(P.col, hidden) & ~np.isin(src, hidden)
    targets = np.flatnonzero(mdp.terminal) if mdp.terminal.any() else visible
    cols = P.col.copy()
    cols[into_hidden] = targets[rng.integers(targets.size, size=int(into_hidden.sum()))]
    P = sp.csr_matrix((P.data, (P.row, cols)), shape=(S * A, S))
    starts = np.setdiff1d(transient, hidden)
    d0 = np.zeros(S)
    if rng.random() < 0.5:
        d0[starts[rng.integers(starts.size)]] = 1.0
    else:
        d0[starts] = rng.dirichlet(np.ones(starts.size))
    return MDP(P, mdp.R, d0, mdp.gamma, mdp.terminal)


@st.composite
def mdps_missing_d0(draw, max_states: int = 10, max_actions: int = 3):
    """Discounted MDPs and SSPs (every policy proper; rewards strictly negative, or of both signs) in
    which ``d0`` misses at least one transient state: a point mass or a distribution on a subset."""
    seed = draw(st.integers(0, 2**32 - 1))
    episodic = draw(st.booleans())
    S = draw(st.integers(3, max_states))
    A = draw(st.integers(1, max_actions))
    rng = np.random.default_rng(seed)
    n_T = draw(st.integers(1, min(2, S - 2))) if episodic else 0
    gamma = 1.0 if episodic else draw(st.sampled_from([0.5, 0.9, 0.99]))
    rr = draw(st.sampled_from([(-1.0, -0.05), (-1.0, 1.0)]))
    base = random_mdp(rng, S, A, gamma=gamma, n_terminal=n_T, branching=draw(st.integers(1, 3)), reward_range=rr)
    n_hidden = draw(st.integers(1, S - n_T - 1))
    return hide_states(rng, base, n_hidden)
