"""Reference models and the Storm bridge shared by the tests in tests/safety/ and tests/proofs/."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from safeopt.mdp.model import MDP


def end_component_mdp(rng: np.random.Generator, n_states: int, n_actions: int, *,
                      self_loop: float = 0.15) -> MDP:
    """A random sparse MDP with end components (self-loop actions), the last state terminal.

    Each transient ``(s, a)`` is, with probability ``self_loop``, a deterministic self-loop, otherwise two
    random successors with Dirichlet(1) weights; so policies can be improper and Pmin/Pmax need the
    graph precomputations. Discounted (``gamma = 0.95``) so that the model itself is valid.
    """
    S, A = n_states, n_actions
    rows, cols, vals = [], [], []
    for sa in range(S * A):
        s = sa // A
        if s == S - 1 or rng.random() < self_loop:
            nxt, p = [s], [1.0]
        else:
            nxt = rng.choice(S, size=2, replace=False).tolist()
            p = rng.dirichlet(np.ones(2)).tolist()
        rows += [sa] * len(nxt)
        cols += nxt
        vals += p
    P = sp.csr_matrix((vals, (rows, cols)), shape=(S * A, S))
    terminal = np.zeros(S, dtype=bool)
    terminal[-1] = True
    d0 = np.where(terminal, 0.0, 1.0)
    return MDP(P, np.zeros((S, A)), d0 / d0.sum(), 0.95, terminal)


def random_forbidden(rng: np.random.Generator, mdp: MDP, k: int) -> np.ndarray:
    """A mask of ``k`` random transient states."""
    F = np.zeros(mdp.n_states, dtype=bool)
    F[rng.choice(mdp.transient, size=k, replace=False)] = True
    return F


def storm_reach(mdp: MDP, forbidden: np.ndarray) -> dict[str, np.ndarray]:
    """Storm's ``Pmin`` / ``Pmax`` of ``F "forbidden"`` for every state, ``{"min": (S,), "max": (S,)}``.

    The model goes through stormpy's SparseMatrixBuilder (one row group per state, one row per action);
    the engine settings are the ones that finish fast on large gridworlds: policy iteration for Pmin,
    value iteration to an absolute 1e-12 for Pmax.
    """
    import stormpy
    from stormpy.datastructures import SparseMatrixBuilder
    from stormpy.environments import Environment, MinMaxMethod
    from stormpy.models import SparseMdp, SparseModelComponents, StateLabeling

    S, A = mdp.n_states, mdp.n_actions
    P = mdp.P.tocsr()
    P.sort_indices()
    builder = SparseMatrixBuilder(rows=0, columns=0, entries=0, force_dimensions=False,
                                  has_custom_row_grouping=True, row_groups=0)
    for r in range(S * A):
        if r % A == 0:
            builder.new_row_group(r)
        for k in range(P.indptr[r], P.indptr[r + 1]):
            builder.add_next_value(r, int(P.indices[k]), float(P.data[k]))
    labels = StateLabeling(S)
    labels.add_label("forbidden")
    labels.add_label("init")
    for s in np.flatnonzero(forbidden):
        labels.add_label_to_state("forbidden", int(s))
    labels.add_label_to_state("init", int(mdp.transient[0]))
    model = SparseMdp(SparseModelComponents(transition_matrix=builder.build(), state_labeling=labels))
    out = {}
    for mode, method in (("min", MinMaxMethod.POLICY_ITERATION), ("max", MinMaxMethod.VALUE_ITERATION)):
        env = Environment()
        mm = env.solver().min_max()
        mm.method = method
        mm.precision = stormpy.Rational("1e-12")
        mm.relative_termination_criterion = False
        if env.solver().min_max().method != method:
            raise RuntimeError("stormpy did not keep the min-max method setting")
        prop = stormpy.parse_properties(f'P{mode}=? [F "forbidden"]')[0]
        res = stormpy.model_checking(model, prop, only_initial_states=False, environment=env)
        out[mode] = np.array([res.get_value(s) for s in range(S)])
    return out
