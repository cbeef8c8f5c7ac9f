"""Reachability probabilities: the chance of ever entering a set of states (thesis 4.2.1, eq. 4.11).

For a target set ``F`` (the forbidden states) and a policy ``pi``, ``x_pi(s)`` is the probability that
the chain started in ``s`` is in ``F`` at some time ``t >= 0`` (so ``x = 1`` on ``F``) before it is
absorbed in a terminal state. ``Pmin(s) = min_pi x_pi(s)`` and ``Pmax(s) = max_pi x_pi(s)`` are what a
probabilistic model checker reports for ``P=? [F "forbidden"]``; stationary deterministic policies
attain both.

Method (the standard one of Baier & Katoen, *Principles of Model Checking*, 10.6):

* graph precomputation: the states where the answer is 0 are found on the transition graph, not by
  floating point (``Pmax = 0``: no path to ``F``; ``Pmin = 0``: some policy stays forever in a set that
  avoids ``F``; under a fixed policy: no path to ``F``);
* on the remaining "maybe" states ``M`` the values solve a nonsingular sparse linear system for a fixed
  policy, and policy iteration with exact evaluations (switching only on strict improvement) gives
  ``Pmin`` / ``Pmax``. Without the precomputation Pmin would be wrong: a fixed point of the Bellman
  operator need not be the least one when end components exist.

Pmax through its complement: when no policy can stay in ``M`` forever, ``Pmax = 1 - Pmin(reach the
Pmax = 0 set before F)``, computed on the complement so that values close to 1 keep their precision.

Certified bounds (the ``bound`` field, on ``||probability - exact||_inf``): for a fixed policy
``|x - x_true| <= ||r||_inf N 1`` with ``r`` the residual of the solve and ``N = (I - Q)^{-1} >= 0``
(``N 1``, the expected stay in ``M``, from a second solve with the same factorisation). For Pmin/Pmax
the other side comes from a vector ``w`` with ``w >= rho + P_a w`` on ``M`` for every action, ``rho``
the (rounding-inflated) Bellman violation of ``x``: then ``x + w`` is a super-fixed point of the max
operator (an upper bound on Pmax by Knaster-Tarski) and ``x - w`` a sub-fixed point of the min operator
(a lower bound on Pmin, its unique fixed point after the precomputation). ``w`` is computed over the
near-optimal actions and then checked on every pair; where no such ``w`` is found (expected stays
beyond ``1/eps``, e.g. grids of 50 x 50 and more, or Pmax with end components in ``M``) the bound falls
back to the trivial ``1 - x`` (max) or ``x`` (min).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from safeopt.errors import ModelError, SolverError
from safeopt.mdp.model import MDP, require_mdp
from safeopt.mdp.properness import _union_graph, backward_reachable
from safeopt.safety.forbidden import state_mask
from safeopt.solvers.status import Status

__all__ = ["ReachResult", "reach_probability", "avoid_forever_states", "end_component_states"]

_EPS = np.finfo(float).eps
#: Policy iteration switches an action only if it improves the value by more than this many units of
#: rounding (relative to the magnitudes involved), so that noise cannot make it cycle.
IMPROVE_ULPS = 8


@dataclass(frozen=True, eq=False)
class ReachResult:
    """Probabilities of ever entering ``target``, with their certificate.

    Attributes
    ----------
    probability:
        ``(S,)``, ``x(s)``; 1 on the target, 0 on terminal states.
    mode:
        ``"policy"`` (a given policy), ``"min"`` or ``"max"`` (optimised over all policies).
    policy:
        ``(S,)`` int, a deterministic policy that attains ``probability`` (min/max), or ``None``.
    residual:
        ``||(I - Q) x - b||_inf`` of the last linear solve (``mode="policy"``) or the Bellman residual
        ``max_{s in M} |opt_a sum_s' P(s'|s,a) x(s') - x(s)|`` (min/max).
    bound:
        Certified upper bound on ``||probability - exact||_inf`` (``inf`` when it cannot be certified,
        see the module docstring).
    iterations:
        Number of policy evaluations (1 for ``mode="policy"``).
    target:
        ``(S,)`` bool, the target set.
    """

    probability: np.ndarray
    mode: str
    policy: np.ndarray | None
    residual: float
    bound: float
    iterations: int
    target: np.ndarray

    def from_initial(self, d0) -> float:
        """``sum_s d0(s) x(s)``, the probability from the initial distribution ``d0`` ``(S,)``."""
        return float(np.asarray(d0, dtype=float) @ self.probability)


def reach_probability(mdp: MDP, target, *, policy=None, mode: str | None = None) -> ReachResult:
    """Probability of ever entering ``target`` before termination (thesis 4.2.1).

    Parameters
    ----------
    target:
        Boolean mask ``(S,)`` or state indices; nonempty and disjoint from the terminal states.
    policy:
        A deterministic ``(S,)`` or stochastic ``(S, A)`` policy: its exact probabilities by one sparse
        solve. Leave out to optimise over all policies with ``mode``.
    mode:
        ``"min"`` (the safest policy, Storm's ``Pmin``) or ``"max"`` (``Pmax``); only without ``policy``.

    Returns
    -------
    ReachResult
        The exact value lies within ``bound`` of ``probability``.
    """
    F = state_mask(mdp, target, name="target")
    if policy is not None:
        if mode is not None:
            raise ModelError("pass either policy= (evaluate that policy) or mode= ('min'/'max'), not both.")
        Ppi = mdp.transition_under(policy)
        x, residual, bound = _evaluate(Ppi, F, mdp.terminal)
        return ReachResult(x, "policy", None, residual, bound, 1, F)
    if mode not in ("min", "max"):
        raise ModelError(
            f"mode must be 'min' or 'max' when no policy is given; got {mode!r}. Pass policy= to evaluate "
            "a given policy."
        )
    return _optimise(mdp, F, maximise=(mode == "max"))


# ---------------------------------------------------------------------------------------- graph parts
def _region_mask(mdp: MDP, region, name: str) -> np.ndarray:
    """``region`` as a boolean ``(S,)`` mask, or :class:`ModelError` (a NaN or an index list is not one)."""
    require_mdp(mdp, "the safety layer")
    arr = np.asarray(region)
    if arr.dtype != bool or arr.shape != (mdp.n_states,):
        raise ModelError(f"{name} must be a boolean mask of shape ({mdp.n_states},); got {arr.dtype} {arr.shape} "
                         "(safeopt.safety.forbidden.state_mask builds one from state indices).")
    return arr


def avoid_forever_states(mdp: MDP, target: np.ndarray) -> np.ndarray:
    """States from which some policy never enters ``target`` (``Pmin = 0``), boolean ``(S,)``.

    The largest set ``Z`` outside ``target`` in which every state has an action that keeps all its mass
    in ``Z`` (a greatest fixed point; one sparse product per round). Terminal states are in ``Z``.
    """
    Z = ~_region_mask(mdp, target, "target")
    S, A = mdp.n_states, mdp.n_actions
    while True:
        leaks = (mdp.P @ (~Z).astype(float)).reshape(S, A) > 0
        keep = Z & (~leaks).any(axis=1)
        if np.array_equal(keep, Z):
            return Z
        Z = keep


def end_component_states(mdp: MDP, region: np.ndarray, *, allowed: np.ndarray | None = None) -> np.ndarray:
    """States of ``region`` where some policy can stay inside ``region`` forever, boolean ``(S,)``.

    The union of the end components inside ``region`` (using only the actions marked in ``allowed``,
    an ``(S, A)`` bool mask, if given); empty iff every such policy leaves ``region`` with probability
    1, so that the expected time spent in ``region`` is finite under every policy.
    """
    C = _region_mask(mdp, region, "region").copy()
    S, A = mdp.n_states, mdp.n_actions
    ok = np.ones((S, A), dtype=bool) if allowed is None else np.asarray(allowed)
    if ok.shape != (S, A) or ok.dtype != bool:
        raise ModelError(f"allowed must be a boolean (S, A) = ({S}, {A}) mask; got {ok.dtype} {ok.shape}.")
    while True:
        leaks = (mdp.P @ (~C).astype(float)).reshape(S, A) > 0
        keep = C & ((~leaks) & ok).any(axis=1)
        if np.array_equal(keep, C):
            return C
        C = keep


# ---------------------------------------------------------------------------------------- linear solves
def _solve_transient(Q: sp.spmatrix, b: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Solve ``(I - Q) x = b`` for a transient substochastic ``Q``; return ``(x, residual, bound)``.

    ``bound`` certifies ``||x - x_true||_inf``: ``x - x_true = N r`` with ``N = (I - Q)^{-1} >= 0``, so
    ``|x - x_true| <= ||r||_inf N 1`` and ``N 1 = t`` (expected stay) is bounded by ``||t_hat|| / (1 -
    ||r_t||)`` from a second solve ``t_hat`` with residual ``r_t``. The residuals include an allowance
    for the rounding of their own evaluation.
    """
    n = Q.shape[0]
    M = (sp.identity(n, format="csc") - Q).tocsc()
    try:
        lu = spla.splu(M)
    except RuntimeError as exc:  # singular: the precomputation guarantees this does not happen
        raise SolverError(
            f"the reachability system is singular ({exc}); this indicates a bug in the graph "
            "precomputation, please report it.",
            solver="scipy.splu",
            status=Status.NUMERICAL, reason="singular",
        ) from exc
    x = lu.solve(b)
    t = lu.solve(np.ones(n))
    for _ in range(2):  # iterative refinement: the systems can be ill conditioned (long stays)
        x = x + lu.solve(b - M @ x)
        t = t + lu.solve(1.0 - M @ t)
    absM = abs(M)
    k = float(np.diff(M.tocsr().indptr).max(initial=1)) + 2.0
    r = np.abs(M @ x - b) + k * _EPS * (absM @ np.abs(x) + np.abs(b))
    r_t = np.abs(M @ t - 1.0) + k * _EPS * (absM @ np.abs(t) + 1.0)
    rmax, rtmax = float(r.max(initial=0.0)), float(r_t.max(initial=0.0))
    tmax = float(np.abs(t).max(initial=0.0))
    bound = rmax * tmax / (1.0 - rtmax) if rtmax < 1.0 else float("inf")
    return x, float(np.abs(M @ x - b).max(initial=0.0)), bound


def _evaluate(Ppi: sp.csr_matrix, F: np.ndarray, terminal: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Exact reach probabilities under the state chain ``Ppi`` ``(S, S)``; ``(x, residual, bound)``."""
    can = backward_reachable(Ppi, F)
    maybe = can & ~F & ~terminal
    x = F.astype(float)
    idx = np.flatnonzero(maybe)
    if idx.size == 0:
        return x, 0.0, 0.0
    sub = Ppi[idx]
    Q = sub[:, idx]
    b = np.asarray(sub @ F.astype(float)).ravel()
    xm, residual, bound = _solve_transient(Q, b)
    x[idx] = np.clip(xm, 0.0, 1.0)  # the exact value lies in [0, 1]; clipping only shrinks the error
    return x, residual, bound


def _max_total(mdp: MDP, region: np.ndarray, allowed: np.ndarray, reward: np.ndarray, *,
               max_iter: int = 1000) -> tuple[np.ndarray, float]:
    """Policy iteration for ``w = max_{allowed a} (reward(s, a) + sum_{s' in region} P(s'|s,a) w(s'))``.

    ``region`` must hold no end component under the ``allowed`` actions (``(S, A)`` bool), so every
    such policy leaves it with probability 1. Returns ``(w_hat, c)``: ``w_hat`` ``(S,)`` (0 outside
    ``region``) and ``c = max (reward + P w_hat - w_hat)^+`` over allowed pairs, with a rounding allowance.
    """
    S, A = mdp.n_states, mdp.n_actions
    idx = np.flatnonzero(region)
    m = idx.size
    w = np.zeros(S)
    if m == 0:
        return w, 0.0
    rows = (idx[:, None] * A + np.arange(A)[None, :]).ravel()
    PM = mdp.P[rows][:, idx].tocsr()  # (m*A, m)
    ok = allowed[idx]
    rew = reward[idx]
    local = np.arange(m)
    pol = np.argmax(np.where(ok, rew, -np.inf), axis=1)
    for _ in range(max_iter):
        t, _, _ = _solve_transient(PM[local * A + pol], rew[local, pol])
        q = np.where(ok, rew + (PM @ t).reshape(m, A), -np.inf)
        best = q.argmax(axis=1)
        gain = q[local, best] - q[local, pol]
        switch = gain > IMPROVE_ULPS * _EPS * (np.abs(q[local, best]) + np.abs(q[local, pol]))
        if not switch.any():
            break
        pol[switch] = best[switch]
    k = float(np.diff(PM.indptr).max(initial=1)) + 2.0
    scale = np.abs(rew) + (abs(PM) @ np.abs(t)).reshape(m, A) + np.abs(t)[:, None]
    viol = np.where(ok, q - t[:, None] + k * _EPS * scale, -np.inf)
    w[idx] = t
    return w, float(np.maximum(viol.max(axis=1), 0.0).max())


def _optimality_bound(mdp: MDP, x: np.ndarray, maybe: np.ndarray, *, maximise: bool,
                      near: float = 1e-9) -> np.ndarray:
    """Certified bound on the distance from ``x`` to the optimum (Pmax: from above, Pmin: from below).

    Let ``g(s, a)`` be the loss of action ``a`` against ``x(s)`` as computed (``x(s) - Q_a`` for max,
    ``Q_a - x(s)`` for min, ``Q_a = sum_s' P(s'|s,a) x(s')``) and ``rho = -g + r`` with ``r`` a bound on the
    rounding error of ``g``. Any ``w`` with ``w(s) >= rho(s, a) + (P_a w)(s)`` for every ``(s, a)`` on
    ``maybe`` makes ``x + w`` a super-fixed point of the max operator (an upper bound on Pmax, by
    Knaster-Tarski) and ``x - w`` a sub-fixed point of the min operator (a lower bound on Pmin, whose
    fixed point is unique after the precomputation). ``w`` is the best such vector over the
    near-optimal actions (``g <= near``), from policy iteration, raised by ``c * u`` to absorb the
    residual ``c`` of that solve (``u``: longest-stay certificate); the other actions are checked.
    "Near-optimal" is relative, ``g <= near * x(s)``, so that states where every action has a tiny
    value do not let the certificate range over all policies.
    Returns the per-state bound ``min(w(s)^+, trivial(s))`` ``(S,)``, with the trivial bound ``1 - x(s)``
    (max) or ``x(s)`` (min) alone where no certificate is found (for Pmax close to 1 on large grids,
    double precision cannot certify more: the stays exceed ``1/eps``).
    """
    S, A = mdp.n_states, mdp.n_actions
    # the trivial bound from 0 <= P <= 1: Pmax(s) - x(s) <= 1 - x(s), x(s) - Pmin(s) <= x(s)
    trivial = np.where(maybe, (1.0 - x) if maximise else x, 0.0)
    Qsa = (mdp.P @ x).reshape(S, A)
    g = (x[:, None] - Qsa) if maximise else (Qsa - x[:, None])
    k = float(np.diff(mdp.P.indptr).max(initial=1)) + 2.0
    rho = -g + k * _EPS * ((abs(mdp.P) @ np.abs(x)).reshape(S, A) + np.abs(x)[:, None])
    # near-optimal relative to the value itself; the best action of each state always counts
    allowed = (g <= near * np.abs(x)[:, None]) | (g <= g.min(axis=1, keepdims=True))
    if end_component_states(mdp, maybe, allowed=allowed).any():
        return trivial
    w_hat, c_w = _max_total(mdp, maybe, allowed, rho, max_iter=100)

    def certified(w: np.ndarray) -> bool:  # w >= rho + P_a w on maybe, with the check's own rounding
        Pw = (mdp.P @ w).reshape(S, A)
        slack = w[:, None] - rho - Pw
        allowance = k * _EPS * (np.abs(w)[:, None] + (abs(mdp.P) @ np.abs(w)).reshape(S, A) + np.abs(rho))
        return bool(np.all((slack - allowance)[maybe] >= 0.0))

    # The residual c_w of the solve is absorbed by inflating w (cheap; it suffices unless the expected
    # stays are beyond ~1/eps), else by c_w times a longest-stay certificate.
    w = np.where(maybe, np.where(w_hat >= 0.0, 1.01 * w_hat, w_hat / 1.01), 0.0)
    if certified(w):
        return np.minimum(trivial, np.maximum(w, 0.0))
    t_hat, c_t = _max_total(mdp, maybe, allowed, np.ones((S, A)), max_iter=50)
    if c_t < 1.0:
        w = w_hat + 2.0 * c_w * np.where(maybe, np.maximum(t_hat, 1.0) / (1.0 - c_t), 0.0)
        if certified(w):
            return np.minimum(trivial, np.maximum(w, 0.0))
    return trivial


# ---------------------------------------------------------------------------------------- optimisation
def _optimise(mdp: MDP, F: np.ndarray, *, maximise: bool, max_iter: int = 10_000) -> ReachResult:
    S, A = mdp.n_states, mdp.n_actions
    states = np.arange(S)
    if maximise:
        zero = ~backward_reachable(_union_graph(mdp), F)
    else:
        zero = avoid_forever_states(mdp, F)
    maybe = ~zero & ~F  # terminal states are always in `zero`
    if maximise and maybe.any() and not end_component_states(mdp, maybe).any():
        return _max_by_complement(mdp, F, zero, maybe)
    policy = np.zeros(S, dtype=int)
    if not maximise:
        # On Pmin = 0 states take an action that stays in the avoiding set (it exists by construction).
        leaks = (mdp.P @ (~zero).astype(float)).reshape(S, A)
        policy[zero] = np.argmin(leaks[zero], axis=1)
    Qsa = (mdp.P @ F.astype(float)).reshape(S, A)
    first = Qsa.argmax(axis=1) if maximise else Qsa.argmin(axis=1)
    policy[maybe] = first[maybe]
    k = 0
    seen: set[bytes] = set()
    strict = False
    while True:
        k += 1
        if k > max_iter:
            raise SolverError(
                f"policy iteration for P{'max' if maximise else 'min'} did not converge in {max_iter} steps.",
                solver="policy_iteration",
                status=Status.MAX_ITER,
            )
        x, residual, bound_eval = _evaluate(mdp.transition_under(policy), F, mdp.terminal)
        Qsa = (mdp.P @ x).reshape(S, A)
        cur = Qsa[states, policy]
        best = Qsa.argmax(axis=1) if maximise else Qsa.argmin(axis=1)
        gain = (Qsa[states, best] - cur) if maximise else (cur - Qsa[states, best])
        noise = IMPROVE_ULPS * _EPS * (np.abs(cur) + np.abs(Qsa[states, best]))
        # Exact policy iteration never revisits a policy, so a cycle is rounding: with end components a
        # self-loop ties with the action that leaves (x(s) = P x), and the evaluation error can make
        # either look better. Once a policy repeats, a switch must beat the certified evaluation error.
        key = policy.tobytes()
        if key in seen:
            strict = True
        seen.add(key)
        if strict:
            noise = noise + 2.0 * bound_eval
        switch = maybe & (gain > noise)
        if not switch.any():
            break
        policy[switch] = best[switch]
    bellman = float(np.abs(np.where(maybe, Qsa[states, best] - x, 0.0)).max(initial=0.0))
    # One side: x is the exact value of `policy` up to bound_eval. The other: the optimality certificate.
    opt_gap = _optimality_bound(mdp, x, maybe, maximise=maximise) if maybe.any() else np.zeros(S)
    bound = bound_eval + float(opt_gap.max(initial=0.0))
    return ReachResult(x, "max" if maximise else "min", policy, max(bellman, residual), bound, k, F)


def _max_by_complement(mdp: MDP, F: np.ndarray, zero: np.ndarray, maybe: np.ndarray) -> ReachResult:
    """Pmax through its complement, when every policy leaves ``maybe`` with probability 1.

    Then each run from ``maybe`` ends in ``F`` or in ``zero`` (``Pmax = 0`` there), so
    ``Pmax_F = 1 - Pmin(reach zero before F)``. The complement is small where ``Pmax`` is close to 1,
    so it keeps the relative precision that ``1 - tiny`` loses in floating point, and the Pmin
    certificate applies to it. Computed on the MDP with ``F`` made terminal and ``zero`` absorbing.
    """
    S, A = mdp.n_states, mdp.n_actions
    if not zero.any():  # every run from `maybe` enters F
        x = np.where(F | maybe, 1.0, 0.0)
        return ReachResult(x, "max", np.zeros(S, dtype=int), 0.0, 0.0, 1, F)
    absorb = F | zero
    rows = (np.flatnonzero(absorb)[:, None] * A + np.arange(A)[None, :]).ravel()
    keep = np.ones(S * A, dtype=bool)
    keep[rows] = False
    P = sp.csr_matrix(mdp.P.multiply(keep[:, None]))
    P = (P + sp.csr_matrix((np.ones(rows.size), (rows, rows // A)), shape=(S * A, S))).tocsr()
    d0 = np.where(F, 0.0, 1.0)
    dual = MDP(P, np.zeros((S, A)), d0 / d0.sum(), 1.0, F)
    r = _optimise(dual, zero, maximise=False)
    x = np.where(maybe, np.clip(1.0 - r.probability, 0.0, 1.0), F.astype(float))
    return ReachResult(x, "max", r.policy, r.residual, r.bound, r.iterations, F)
