"""Hypothesis strategies for reference problems (shared by the test files)."""

from __future__ import annotations

import numpy as np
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
