"""Reference problems: the small hand-checked MDPs, LPs and two-variable QPs the tests share, each a named
builder with its known answer (in the style of qpsolvers' ``tests/problems.py``).

A builder returns the problem, or a frozen record of the problem and what is known about it; the answers are
derived by hand in the docstrings, so a test that checks a solver against them checks it against arithmetic,
not against another solver. Arrays follow the package's shapes: ``P`` is ``(S, A, S)`` dense or ``(S*A, S)``
sparse, ``R`` is ``(S, A)``, ``d0`` is ``(S,)``; QP points are ``(2,)`` and constraint rows ``G a <= h`` are
``(m, 2)`` with ``h`` of shape ``(m,)``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from safeopt import MDP
from safeopt.envs import GridWorld
from safeopt.solvers import LinearProgram
from safeopt.testing import random_mdp


# ----------------------------------------------------------------------------------------------- MDPs
@dataclass(frozen=True)
class KnownMDP:
    """An MDP with its optimal values ``V_star`` (shape ``(S,)``, reward units) where they are known."""

    mdp: MDP
    V_star: np.ndarray | None


def four_state_ssp() -> KnownMDP:
    """Every policy proper, every reward negative, d0 = state 0 only; V* = [-1, -1, -0.1, 0].

    State s in {0, 1, 2}: action 0 terminates (reward -1, -1, -0.1), action 1 moves to s + 1 mod 3 at a
    higher cost; state 3 is terminal. Terminating at once is optimal everywhere (moving on costs at least 1
    more than it saves), so V* = (-1, -1, -0.1, 0). States 1 and 2 are never reached by an optimal policy
    from d0, so an LP weighted by d0 alone leaves their values free.
    """
    P = np.zeros((4, 2, 4))
    P[0, 0, 3] = P[1, 0, 3] = P[2, 0, 3] = 1.0
    P[0, 1, 1] = P[1, 1, 2] = P[2, 1, 0] = 1.0
    P[3, :, 3] = 1.0
    R = np.array([[-1.0, -1.5], [-1.0, -1.0], [-0.1, -1.0], [0.0, 0.0]])
    mdp = MDP.from_dense(P, R, np.array([1.0, 0.0, 0.0, 0.0]), 1.0, np.array([False, False, False, True]))
    return KnownMDP(mdp, np.array([-1.0, -1.0, -0.1, 0.0]))


@dataclass(frozen=True)
class KnownGridWorld:
    """A gridworld, its MDP and the MDP's optimal values ``V_star`` (shape ``(n_states,)``, reward units)."""

    grid: GridWorld
    mdp: MDP
    V_star: np.ndarray


def unit_cost_gridworld(start: int | None = None) -> KnownGridWorld:
    """The default 5 x 5 gridworld without slip, reward -1 in every state, terminal corner (4, 4): the
    shortest path is optimal, so V*(row, col) = -(|4 - row| + |4 - col|), from -8 at (0, 0) to 0. ``start``
    puts all of d0 on that state (default: the gridworld's own d0)."""
    g = GridWorld(slip=0.0)
    d0 = None if start is None else np.eye(g.n_states)[start]
    mdp = g.to_mdp(-np.ones(g.n_states), d0=d0)
    rows, cols = np.divmod(np.arange(g.n_states), g.n_cols)
    (t_row, t_col), = g.terminal
    V_star = 0.0 - (np.abs(t_row - rows) + np.abs(t_col - cols)).astype(float)
    return KnownGridWorld(g, mdp, V_star)


def two_state_discounted(gamma: float = 0.9, terminal: np.ndarray | None = None, **override) -> MDP:
    """A valid two-state, two-action discounted MDP; ``override`` replaces any of ``P``, ``R``, ``d0``,
    ``gamma``, ``terminal`` (dense, ``P`` of shape ``(2, 2, 2)``) to build a deliberately broken variant."""
    P = np.array([[[0.5, 0.5], [1.0, 0.0]], [[0.0, 1.0], [0.2, 0.8]]])  # (S, A, S)
    R = np.array([[1.0, 0.0], [0.5, -1.0]])
    d0 = np.array([0.5, 0.5])
    args = {"P": P, "R": R, "d0": d0, "gamma": gamma, "terminal": terminal}
    args.update(override)
    return MDP.from_dense(**args)


def three_state_ssp_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The dense arrays ``(P (3, 2, 3), R (3, 2), d0 (3,), terminal (3,))`` of a valid SSP (state 2 is
    terminal, every policy reaches it), left unbuilt so that a test can break one of them."""
    P = np.zeros((3, 2, 3))
    P[0, 0] = [0.5, 0.5, 0.0]
    P[0, 1] = [0.0, 0.0, 1.0]
    P[1, 0] = [0.0, 0.3, 0.7]
    P[1, 1] = [1.0, 0.0, 0.0]
    P[2, :, 2] = 1.0
    R = np.array([[-1.0, -2.0], [-1.0, -0.5], [0.0, 0.0]])
    return P, R, np.array([1.0, 0.0, 0.0]), np.array([False, False, True])


def two_state_cycle(r_cycle: tuple[float, float]) -> MDP:
    """States 0 <-> 1 by action 0 with rewards ``r_cycle``; action 1 terminates (state 2) at reward -1.

    The cycle's mean reward is ``(r_cycle[0] + r_cycle[1]) / 2``: at or above 0 the SSP assumptions fail
    (a policy can cycle forever without losing); below 0 the SSP is well posed. For ``(0.5, -1.0)`` (mean
    -0.25), V* = [-0.5, -1, 0]: from 0 take the cycle once (+0.5), then terminate from 1 (-1).
    """
    P = np.zeros((3, 2, 3))
    P[0, 0, 1] = P[1, 0, 0] = 1.0
    P[0, 1, 2] = P[1, 1, 2] = 1.0
    P[2, :, 2] = 1.0
    R = np.array([[r_cycle[0], -1.0], [r_cycle[1], -1.0], [0.0, 0.0]])
    return MDP.from_dense(P, R, np.array([1.0, 0.0, 0.0]), 1.0, np.array([False, False, True]))


def zero_loop_gridworld() -> MDP:
    """10 x 10 deterministic gridworld, negative rewards except 'stay' in the top-left cell, which costs 0.

    The SSP assumptions fail at state 0 (a zero-reward loop: staying forever has value 0, though no
    terminal state is reached). Before the check: value iteration ran 165 s (100,000 iterations, each
    rebuilding and re-checking the improper greedy policy at residual 0) and then raised; PI and the LPs
    returned V(0) = -5.7, though staying gives 0.
    """
    g = GridWorld(10, 10, slip=0.0)
    mdp = g.to_mdp(g.random_reward(np.random.default_rng(0)))
    R = mdp.R.copy()
    R[0, 4] = 0.0
    return mdp.with_rewards(R)


def trap_transitions() -> np.ndarray:
    """Dense ``P`` (3, 2, 3): s0 -> s1 (action 0) or terminal s2 (action 1); s1 can only loop forever.

    Any d0 with mass on s1 makes the SSP flow polytope empty (s1 never terminates); a test that lets s1
    leave edits one row of the returned copy."""
    P = np.zeros((3, 2, 3))
    P[0, 0, 1] = 1.0
    P[0, 1, 2] = 1.0
    P[1, :, 1] = 1.0
    P[2, :, 2] = 1.0
    return P


def doomed_state_ssp() -> MDP:
    """An SSP whose state 1 terminates (state 3) or falls into the trap 2 with probability 1/2 under both
    actions, so that only state 0 (action 0: terminate; action 1: go to 1) and 3 terminate almost surely.

    With d0 = state 0 the flow polytope is non-empty (no start state is doomed) but V is undefined on states
    1 and 2; with mass on state 1 (``mdp.with_initial([0.5, 0.5, 0, 0])``) state 1 is a doomed start state.
    """
    P = np.zeros((4, 2, 4))
    P[0, 0, 3] = 1.0
    P[0, 1, 1] = 1.0
    P[1, :, 3] = P[1, :, 2] = 0.5
    P[2, :, 2] = 1.0
    P[3, :, 3] = 1.0
    R = -np.ones((4, 2))
    R[3] = 0.0
    term = np.array([False, False, False, True])
    return MDP.from_dense(P, R, np.array([1.0, 0.0, 0.0, 0.0]), 1.0, term)


def positive_self_loop_ssp() -> MDP:
    """Two states: in state 0, action 0 terminates (reward -1) and action 1 stays forever (reward +0.5 a
    step); state 1 is terminal. Staying is improper with value +inf: the SSP assumptions fail at state 0
    (a nonnegative-reward end component, decided on the graph)."""
    P = np.zeros((2, 2, 2))
    P[0, 0, 1] = 1.0  # action 0: terminate
    P[0, 1, 0] = 1.0  # action 1: stay forever, reward +0.5 per step
    P[1, :, 1] = 1.0
    R = np.array([[-1.0, 0.5], [0.0, 0.0]])
    return MDP.from_dense(P, R, np.array([1.0, 0.0]), 1.0, np.array([False, True]))


@dataclass(frozen=True)
class KnownSwitching:
    """An SSP, its forbidden set ``F`` (shape ``(S,)``, bool) and an imitation policy ``pi_il`` (``(S,)``)."""

    mdp: MDP
    forbidden: np.ndarray
    pi_il: np.ndarray


def switching_counterexample() -> KnownSwitching:
    """Switching to pi_safe makes state 0 fail w.p. 1 instead of 0.2 (pi_IL is unsafe where pi_safe goes).

    States: 0 (unsafe by both definitions), 1 (safe: it has a safe action), 2 = F, 3 = terminal.
    State 0: a0 -> F 0.2 / terminal 0.8; a1 -> state 1 0.9 / F 0.1.
    State 1: a0 -> F; a1 -> terminal. F: -> terminal. pi_IL = (a0, a0, ., .).
    """
    P = np.zeros((4, 2, 4))
    P[0, 0, 2], P[0, 0, 3] = 0.2, 0.8
    P[0, 1, 1], P[0, 1, 2] = 0.9, 0.1
    P[1, 0, 2] = 1.0
    P[1, 1, 3] = 1.0
    P[2, :, 3] = 1.0
    P[3, :, 3] = 1.0
    R = -np.ones((4, 2))
    R[3] = 0.0
    mdp = MDP(sp.csr_matrix(P.reshape(8, 4)), R, [1.0, 0, 0, 0], 1.0, [False, False, False, True])
    return KnownSwitching(mdp, np.array([False, False, True, False]), np.array([0, 0, 0, 0]))


# ------------------------------------------------------------------------------------------------ LPs
@dataclass(frozen=True)
class KnownLP:
    """A linear program with its optimal objective (``None`` where only a cross-check can tell)."""

    name: str
    lp: LinearProgram
    objective: float | None


def simplex_lp(n: int = 2) -> KnownLP:
    """min c.x on the probability simplex, c = linspace(1, 2, n) (c = [1, 2] for n = 2): x* = e_0, objective 1."""
    return KnownLP(f"simplex{n}", LinearProgram(c=np.linspace(1.0, 2.0, n), A_eq=np.ones((1, n)), b_eq=[1.0]), 1.0)


def box_lp() -> KnownLP:
    """min x0 + 2 x1 - x2, x >= 0, sum x = 1, x2 <= 0.5 (a row) and x2 <= 0.7 (a bound): x* = (0.5, 0, 0.5),
    objective 0."""
    lp = LinearProgram(c=[1.0, 2.0, -1.0], A_eq=[[1.0, 1.0, 1.0]], b_eq=[1.0], A_ub=[[0, 0, 1.0]], b_ub=[0.5],
                       ub=[np.inf, np.inf, 0.7])
    return KnownLP("box", lp, 0.0)


def free_lp() -> KnownLP:
    """min x0 + x1 over free variables with x0 >= -1, x1 >= -1, x0 + x1 >= 0.5 (all rows): objective 0.5."""
    lp = LinearProgram(c=[1.0, 1.0], A_ub=[[-1.0, 0.0], [0.0, -1.0], [-1.0, -1.0]], b_ub=[1.0, 1.0, -0.5],
                       lb=-np.inf)
    return KnownLP("free", lp, 0.5)


def transport_lp(rng: np.random.Generator, m: int = 4, n: int = 5) -> KnownLP:
    """A balanced transportation problem (supply 5 at each of ``m`` sources, demand 4 at each of ``n`` sinks,
    costs U(1, 3) drawn from ``rng``): feasible and bounded, objective unknown in closed form."""
    supply, demand = np.full(m, 5.0), np.full(n, 4.0)
    cost = rng.uniform(1, 3, size=(m, n))
    A_eq = sp.vstack([sp.kron(sp.eye(m), np.ones((1, n))), sp.kron(np.ones((1, m)), sp.eye(n))])
    return KnownLP("transport", LinearProgram(c=cost.ravel(), A_eq=A_eq, b_eq=np.concatenate([supply, demand])), None)


def reference_lps() -> Iterator[KnownLP]:
    """The feasible reference LPs every backend must solve: box, free, transport (seed 7)."""
    rng = np.random.default_rng(7)
    yield box_lp()
    yield free_lp()
    yield transport_lp(rng)


def infeasible_lp(n: int = 2) -> LinearProgram:
    """min sum x s.t. sum x = -1, x >= 0: infeasible (a sum of nonnegatives cannot be negative)."""
    return LinearProgram(c=np.ones(n), A_eq=np.ones((1, n)), b_eq=[-1.0])


def unbounded_lp() -> LinearProgram:
    """min -x0 s.t. x1 = 1, x >= 0: unbounded below (x0 grows without limit)."""
    return LinearProgram(c=[-1.0, 0.0], A_eq=[[0.0, 1.0]], b_eq=[1.0])


# ---------------------------------------------------------------------------------- two-variable QPs
@dataclass(frozen=True)
class KnownQP2:
    """min (a - a0)' W (a - a0) s.t. G a <= h, with its status and, where optimal, its minimiser ``a_star``.

    ``W`` is ``None`` for the identity. ``infeasibility`` is the smallest uniform relaxation t such that
    G a <= h + t is feasible, where it is known."""

    name: str
    a0: np.ndarray
    G: np.ndarray
    h: np.ndarray
    W: np.ndarray | None
    status: str
    a_star: np.ndarray | None = None
    infeasibility: float | None = None


#: the positive-definite, non-diagonal weight the degenerate vertex is also checked with
SKEW_WEIGHT = np.array([[2.0, 0.5], [0.5, 1.0]])


def degenerate_vertex_qp(W: np.ndarray | None = None) -> KnownQP2:
    """Three lines through the vertex (1, 1), a duplicated row and a parallel redundant row; a0 = (3, 3) lies
    beyond the vertex in every direction the rows allow, so a* = (1, 1) for any weight ``W``."""
    G = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [2.0, 0.0]])
    h = np.array([1.0, 1.0, 2.0, 1.0, 3.0])
    return KnownQP2("degenerate vertex", np.array([3.0, 3.0]), G, h, W, "optimal", np.array([1.0, 1.0]))


def single_point_qp() -> KnownQP2:
    """x <= 1, x >= 1, y <= 0, y >= 0: the feasible set is the point (1, 0), so a* = (1, 0) from a0 = (5, -4)."""
    G = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    h = np.array([1.0, -1.0, 0.0, 0.0])
    return KnownQP2("single point", np.array([5.0, -4.0]), G, h, None, "optimal", np.array([1.0, 0.0]))


def infeasible_strip_qp() -> KnownQP2:
    """x <= 0.5 and x >= 0.7: infeasible; the smallest uniform relaxation is (0.7 - 0.5) / 2 = 0.1."""
    G = np.array([[1.0, 0.0], [-1.0, 0.0]])
    h = np.array([0.5, -0.7])
    return KnownQP2("infeasible strip", np.array([1.0, 2.0]), G, h, None, "infeasible", infeasibility=0.1)


def outward_triangle_qp() -> KnownQP2:
    """x >= 1, y >= 1, x + y <= 1: infeasible (x + y >= 2 > 1)."""
    G = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 1.0]])
    h = np.array([-1.0, -1.0, 1.0])
    return KnownQP2("outward triangle", np.zeros(2), G, h, None, "infeasible")


def zero_row_infeasible_qp() -> KnownQP2:
    """A zero row with a negative right-hand side (0 <= -1) beside x <= 1: infeasible; the Farkas
    certificate is the zero row alone, y = (1, 0)."""
    G = np.array([[0.0, 0.0], [1.0, 0.0]])
    return KnownQP2("zero row 0 <= -1", np.zeros(2), G, np.array([-1.0, 1.0]), None, "infeasible")


def zero_row_redundant_qp() -> KnownQP2:
    """A zero row with a positive right-hand side (0 <= 5, always true) beside x <= -1: a* = (-1, 0)."""
    G = np.array([[0.0, 0.0], [1.0, 0.0]])
    return KnownQP2("zero row 0 <= 5", np.zeros(2), G, np.array([5.0, -1.0]), None, "optimal", np.array([-1.0, 0.0]))


def tiny_row_qp() -> KnownQP2:
    """1e-100 x <= 1e-100 (x <= 1, at a row norm of 1e-100) beside x <= 2, from a0 = (2, 0): a* = (1, 0)."""
    G = np.array([[1e-100, 0.0], [1.0, 0.0]])
    h = np.array([1e-100, 2.0])
    return KnownQP2("tiny row norm", np.array([2.0, 0.0]), G, h, None, "optimal", np.array([1.0, 0.0]))


def unconstrained_qp() -> KnownQP2:
    """No row at all: a0 = (1, 2) is optimal."""
    return KnownQP2("no rows", np.array([1.0, 2.0]), np.zeros((0, 2)), np.zeros(0), None, "optimal",
                    np.array([1.0, 2.0]))


def special_qp2s() -> list[KnownQP2]:
    """The hand-made degenerate, infeasible and far-out instances, in a fixed order."""
    return [degenerate_vertex_qp(), degenerate_vertex_qp(SKEW_WEIGHT), single_point_qp(), infeasible_strip_qp(),
            zero_row_infeasible_qp(), zero_row_redundant_qp(), tiny_row_qp()]


# --------------------------------------------------------------------------------------- random SSPs
def negative_ssp(rng: np.random.Generator, S: int, A: int, n_terminal: int = 2) -> MDP:
    """A random SSP (``S`` states, ``A`` actions, the last ``n_terminal >= 1`` states terminal, gamma = 1)
    with every reward uniform on [-1, -0.1]: ``safeopt.testing.random_mdp`` gives every transient (s, a)
    positive mass on a terminal state, so every policy is proper and the SSP assumptions hold."""
    return random_mdp(rng, S, A, gamma=1.0, n_terminal=n_terminal, reward_range=(-1.0, -0.1))
