"""Planning: value iteration, policy iteration, exact policy evaluation (thesis sections 2.3, 4.1).

Values are expected total rewards: discounted ``V(s) = E[sum_t gamma^t R(s_t, a_t) | s_0 = s]``, or for
an SSP the expected total reward until termination (``V = 0`` on terminal states). Rewards are
maximised. Every result carries a *certified* bound on ``||V - V*||_inf``, not a heuristic residual.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from safeopt.errors import ModelError
from safeopt.mdp.model import MDP, check_count, require_mdp
from safeopt.mdp.properness import _list, check_ssp_assumptions, improper_states, proper_policy, require_proper
from safeopt.solvers.certification import check_tol

__all__ = [
    "PlanningResult",
    "PolicySystem",
    "bellman_residual",
    "greedy_policy",
    "policy_evaluation",
    "policy_iteration",
    "policy_system",
    "solved_policy_iteration",
    "q_values",
    "value_iteration",
]


@dataclass(frozen=True, repr=False)
class PlanningResult:
    """The outcome of a planning method.

    Attributes
    ----------
    V:
        Value function, shape ``(S,)`` (0 on terminal states of an SSP).
    policy:
        Deterministic greedy policy, shape ``(S,)``, action indices.
    iterations:
        Number of Bellman backups (value iteration) or policy improvements (policy iteration).
    residual:
        ``||T V - V||_inf``, the Bellman residual of the returned ``V``.
    bound:
        Certified upper bound on ``||V - V*||_inf`` (see the method's docstring for how it is derived);
        ``inf`` when no bound could be certified.
    method:
        ``"value_iteration"`` or ``"policy_iteration"``.
    """

    V: np.ndarray
    policy: np.ndarray
    iterations: int
    residual: float
    bound: float
    method: str

    def __repr__(self) -> str:
        from safeopt.summary import summary_repr

        return summary_repr(self)


def q_values(mdp: MDP, V) -> np.ndarray:
    """``Q(s, a) = R(s, a) + gamma * sum_s' P(s'|s, a) V(s')``, shape ``(S, A)``. ``V`` has shape ``(S,)``."""
    V = _values(mdp, V, "V")
    return mdp.R + mdp.gamma * (mdp.P @ V).reshape(mdp.n_states, mdp.n_actions)


def _values(mdp: MDP, V, name: str) -> np.ndarray:
    """``V`` as a finite float array of shape ``(S,)``, or :class:`ModelError` saying what is wrong."""
    require_mdp(mdp, "planning")
    try:
        V = np.asarray(V, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name} must be a numeric array of shape ({mdp.n_states},); could not convert it "
                         f"({exc}).") from exc
    if V.shape != (mdp.n_states,):
        raise ModelError(f"{name} must have shape ({mdp.n_states},); got {V.shape}.")
    if not np.all(np.isfinite(V)):
        s = int(np.flatnonzero(~np.isfinite(V))[0])
        raise ModelError(f"{name}[{s}] = {V[s]} is not finite; a value function must be finite.")
    return V


def _bellman(mdp: MDP, V: np.ndarray) -> np.ndarray:
    TV = q_values(mdp, V).max(axis=1)
    TV[mdp.terminal] = 0.0
    return TV


def bellman_residual(mdp: MDP, V) -> float:
    """``||T V - V||_inf`` with ``T`` the Bellman optimality operator."""
    V = _values(mdp, V, "V")
    return float(np.max(np.abs(_bellman(mdp, V) - V)))


def greedy_policy(mdp: MDP, V, *, current=None) -> np.ndarray:
    """A deterministic policy greedy for ``V``, shape ``(S,)``.

    Ties are broken towards ``current`` (if given: an action within a relative 1e-12 of the maximum is
    kept), otherwise towards the lowest action index, so the result is reproducible.
    """
    Q = q_values(mdp, V)
    best = np.argmax(Q, axis=1)
    if current is not None:
        current = np.asarray(current)
        if current.shape != (mdp.n_states,):
            raise ModelError(f"current must be a deterministic policy of shape ({mdp.n_states},); got {current.shape}.")
        mdp.as_stochastic_policy(current)  # validates the action indices
        current = current.astype(int)
        qmax = Q[np.arange(mdp.n_states), best]
        qcur = Q[np.arange(mdp.n_states), current]
        keep = qcur >= qmax - 1e-12 * (1.0 + np.abs(qmax))
        best = np.where(keep, current, best)
    return best


def policy_evaluation(mdp: MDP, policy) -> np.ndarray:
    """Exact value of ``policy`` by one sparse linear solve, shape ``(S,)``.

    Discounted: ``(I - gamma P_pi) V = r_pi``. SSP: ``(I - Q_pi) V_T = r_pi`` on the transient states,
    ``V = 0`` on terminal ones; raises :class:`ModelError` naming the states from which an SSP policy is
    improper (its value is then undefined). ``policy``: deterministic ``(S,)`` or stochastic ``(S, A)``.
    """
    require_mdp(mdp, "policy_evaluation")
    pi = mdp.as_stochastic_policy(policy)
    if mdp.is_episodic:
        require_proper(mdp, pi, "its SSP value is undefined")
    if np.ndim(policy) == 1:
        return policy_system(mdp, np.asarray(policy).astype(int)).values()
    r = (pi * mdp.R).sum(axis=1)
    Ppi = mdp.transition_under(pi)
    if mdp.is_episodic:
        T = mdp.transient
        M = sp.identity(T.size, format="csc") - Ppi[T][:, T].tocsc()
        V = np.zeros(mdp.n_states)
        V[T] = spla.spsolve(M, r[T])
        return V
    M = (sp.identity(mdp.n_states, format="csc") - mdp.gamma * Ppi).tocsc()
    return np.asarray(spla.spsolve(M, r), dtype=float)


@dataclass(frozen=True, eq=False, repr=False)
class PolicySystem:
    """One sparse LU factor of a deterministic policy's evaluation matrix, for its values and its visits.

    ``M = I - gamma P_pi`` over every state (discounted) or ``I - Q_pi`` over the transient ones (SSP),
    factored once (SuperLU with a symmetric-mode minimum-degree ordering of ``M + M'``: on gridworlds the
    pattern is symmetric, and this is 20% faster than the default column ordering at ``S = 2.5 x 10^5``).
    :meth:`values` solves ``M V = r_pi`` and :meth:`visits` the transposed system ``M' rho = d`` with the
    same factor, so policy iteration, the exact occupancy and the evaluation of the final policy cost one
    factorisation together. Built by :func:`policy_system`; the policy's properness is the caller's
    business (:func:`policy_evaluation` checks it).

    Attributes: ``policy`` ``(S,)`` action indices; ``states`` ``(m,)`` the rows of ``M``; ``reward``
    ``(S,)`` ``r_pi``; ``lu`` the factor; ``n_states`` ``S``.
    """

    policy: np.ndarray
    states: np.ndarray
    reward: np.ndarray
    lu: object
    n_states: int

    def values(self) -> np.ndarray:
        """``V^pi`` ``(S,)``: ``M V = r_pi`` on :attr:`states`, 0 elsewhere (SSP terminal states)."""
        V = np.zeros(self.n_states)
        V[self.states] = self.lu.solve(self.reward[self.states])
        return V

    def visits(self, d: np.ndarray) -> np.ndarray:
        """``rho`` ``(S,)`` with ``M' rho = d`` on :attr:`states` (0 elsewhere): the expected visits from the
        (unnormalised) start weight ``d`` ``(S,)``; with ``d = (1 - gamma) d0`` the state occupancy."""
        rho = np.zeros(self.n_states)
        rho[self.states] = self.lu.solve(np.asarray(d, dtype=float)[self.states], trans="T")
        return rho


def policy_system(mdp: MDP, policy: np.ndarray) -> PolicySystem:
    """The :class:`PolicySystem` of the deterministic ``policy`` ``(S,)`` (validated action indices; the
    caller has checked that an SSP policy is proper): the rows ``s*A + policy[s]`` of ``P`` gathered, no
    ``(S, S*A)`` product formed."""
    S, A = mdp.n_states, mdp.n_actions
    policy = np.asarray(policy).astype(int)
    states = mdp.transient if mdp.is_episodic else np.arange(S)
    Ppi = mdp.P[states * A + policy[states]]
    gamma = 1.0 if mdp.is_episodic else mdp.gamma
    if states.size != S:
        Ppi = Ppi[:, states]
    M = (sp.identity(states.size, format="csc") - gamma * Ppi).tocsc()
    lu = spla.splu(M, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True}, diag_pivot_thresh=0.1)
    return PolicySystem(policy, states, mdp.R[np.arange(S), policy], lu, S)


def _ssp_bound(mdp: MDP, V_pi: np.ndarray) -> tuple[float, float]:
    """Certified ``||V_pi - V*||_inf`` bound for the exact value ``V_pi`` of a proper policy.

    With ``e = T V_pi - V_pi >= 0`` and ``pi*`` an optimal proper policy,
    ``0 <= V* - V_pi = N_{pi*} (T_{pi*} V_pi - V_pi) <= ||e||_inf L_{pi*}``, where ``N_{pi*}`` is the
    fundamental matrix and ``L_{pi*}`` the expected episode length of ``pi*``. If every transient reward
    is at most ``-c < 0`` then ``L_{pi*} <= -V*/c <= -V_pi / c``, which makes the bound computable.
    Returns ``(bound, residual)``; the bound is ``inf`` (with a warning) when rewards are not strictly
    negative on transient states.
    """
    e = np.maximum(_bellman(mdp, V_pi) - V_pi, 0.0)
    e[mdp.terminal] = 0.0
    residual = float(np.max(np.abs(_bellman(mdp, V_pi) - V_pi)))
    emax = float(e.max())
    c = -float(mdp.R[mdp.transient].max())
    if emax == 0.0:
        return 0.0, residual
    if c <= 0:
        warnings.warn(
            "SSP rewards are not strictly negative on transient states, so the episode length of an "
            "optimal policy is not bounded a priori and no certified bound on ||V - V*|| is available "
            "(bound = inf). Make every transient reward < 0 to get one.",
            stacklevel=3,
        )
        return float("inf"), residual
    L_bar = -V_pi[mdp.transient] / c
    return emax * float(L_bar.max()), residual


def value_iteration(mdp: MDP, *, tol: float = 1e-8, max_iter: int = 100_000, V0=None) -> PlanningResult:
    """Value iteration with a stopping rule that certifies ``||V - V*||_inf <= tol``.

    Discounted MDPs: iterate ``V_{k+1} = T V_k`` and stop as soon as
    ``gamma / (1 - gamma) * ||V_{k+1} - V_k||_inf <= tol``; since ``T`` is a ``gamma``-contraction this
    bounds ``||V_{k+1} - V*||_inf`` (the returned ``bound``). ``V = V_{k+1}`` is returned as is: it is the
    true value estimate, not one "converged in span" up to a constant.

    SSPs (``gamma == 1``, where ``T`` need not contract in the sup norm): the SSP assumptions are checked
    first, on the graph (:func:`~safeopt.mdp.properness.check_ssp_assumptions`: a :class:`ModelError`
    names the states of a zero-reward loop or other nonnegative-reward end component). At checkpoints
    (iterations 16, 32, 64, ..., and when ``||V_{k+1} - V_k|| <= tol`` with a greedy policy not yet
    checked) the greedy policy ``pi`` of the iterate is evaluated exactly; if it is proper, ``V = V^pi``
    is a lower bound on ``V*`` and ``V* - V^pi <= ||T V^pi - V^pi||_inf * L`` with ``L`` a bound on the
    optimal episode length (``-V^pi / c`` when every transient reward is ``<= -c < 0``). Iteration stops
    when that certified bound is ``<= tol`` and returns ``V = V^pi``; without strictly negative rewards
    it stops (bound ``inf``, with a warning) once the residual is ``<= tol`` and the greedy policy is
    proper. An exact fixed point (residual 0) always stops the iteration.

    Raises :class:`ModelError` if ``max_iter`` is reached without the certificate (the message states
    the residual and bound reached), or on an exact fixed point whose greedy policy is improper.
    """
    require_mdp(mdp, "value_iteration")
    tol = check_tol(tol)
    max_iter = check_count(max_iter, "max_iter")
    V = np.zeros(mdp.n_states) if V0 is None else _values(mdp, V0, "V0").copy()
    check_ssp_assumptions(mdp)
    V[mdp.terminal] = 0.0
    gamma = mdp.gamma
    next_check = 16
    bound = float("inf")
    residual = float("inf")
    checked = None  # the last greedy policy evaluated at a small residual
    for k in range(1, max_iter + 1):
        V_new = _bellman(mdp, V)
        residual = float(np.max(np.abs(V_new - V)))
        V = V_new
        if not mdp.is_episodic:
            bound = gamma / (1.0 - gamma) * residual
            if bound <= tol:
                return PlanningResult(V, greedy_policy(mdp, V), k, bellman_residual(mdp, V), bound,
                                      "value_iteration")
            continue
        small = residual <= tol
        if not (k >= next_check or small):
            continue
        pi = greedy_policy(mdp, V)
        if k < next_check and checked is not None and np.array_equal(pi, checked) and residual > 0:
            continue  # this policy was already evaluated at a small residual: wait for the checkpoint
        if k >= next_check:
            next_check = 2 * k
        if small:
            checked = pi
        out = _ssp_checkpoint(mdp, pi, k, residual, tol)
        if out is not None:
            return out
        bound = float("inf")
    raise ModelError(
        f"value iteration did not certify ||V - V*|| <= {tol:g} within max_iter={max_iter} iterations "
        f"(last residual {residual:.3g}, bound {bound:.3g}); raise max_iter or use policy_iteration."
    )


def _ssp_checkpoint(mdp: MDP, pi: np.ndarray, k: int, residual: float, tol: float) -> PlanningResult | None:
    """One SSP checkpoint of :func:`value_iteration`: evaluate the greedy policy ``pi`` exactly and
    return the certified result, or ``None`` to go on iterating."""
    bad = improper_states(mdp, pi)
    if bad.size:
        if residual == 0.0:
            raise ModelError(
                f"value iteration reached an exact fixed point of the Bellman operator whose greedy policy is "
                f"improper from state(s) {_list(bad)}; the SSP assumptions fail there (an improper policy "
                "has a finite value). Make the rewards on those cycles strictly negative."
            )
        return None
    V_pi = policy_evaluation(mdp, pi)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bound, res_pi = _ssp_bound(mdp, V_pi)
    if bound <= tol:
        return PlanningResult(V_pi, greedy_policy(mdp, V_pi, current=pi), k, res_pi, bound, "value_iteration")
    if not np.isfinite(bound) and residual <= tol:
        _ssp_bound(mdp, V_pi)  # re-issue the warning for the caller
        return PlanningResult(V_pi, pi, k, res_pi, bound, "value_iteration")
    return None


def policy_iteration(mdp: MDP, *, initial_policy=None, max_iter: int = 10_000) -> PlanningResult:
    """Howard's policy iteration with exact evaluation by sparse solves.

    Each step evaluates the current deterministic policy exactly (:func:`policy_evaluation`) and improves
    it greedily, keeping the current action on ties, until no state changes. For an SSP it must start
    from a proper policy: ``initial_policy`` if given (:class:`ModelError` if it is improper), otherwise
    one built by :func:`~safeopt.mdp.properness.proper_policy` (which raises if none exists). If an
    improvement step produced an improper policy the SSP violates the standard assumption that improper
    policies have value ``-inf``; this is reported as a :class:`ModelError`.

    The returned ``bound`` on ``||V - V*||_inf``: discounted ``||T V - V||_inf / (1 - gamma)``; SSP as in
    :func:`value_iteration`.
    """
    return solved_policy_iteration(mdp, initial_policy=initial_policy, max_iter=max_iter)[0]


def solved_policy_iteration(mdp: MDP, *, initial_policy=None, max_iter: int = 10_000,
                            stop_rtol: float = 0.0) -> tuple[PlanningResult, PolicySystem]:
    """:func:`policy_iteration` (same arguments and errors), with the :class:`PolicySystem` of the returned
    policy: its factor gives the policy's occupancy (:meth:`PolicySystem.visits`) without a new one.

    ``stop_rtol``: also stop as soon as the Bellman residual ``||T V - V||_inf`` of the current policy's
    exact value is at most ``stop_rtol (1 + ||R||_inf)`` (0, the default: only when no action changes): the
    scale of the dual residual of the LP certificate, ``(V, mu)`` then being certified to about that. Where
    many actions nearly tie, Howard's last iterations chase gains far below any tolerance: on the 100 x 100
    gridworld's least-episode-length problem 13 of 28 iterations came after the residual had fallen below
    1e-9. The returned ``bound`` certifies how far the value is from ``V*`` either way.
    """
    require_mdp(mdp, "policy_iteration")
    max_iter = check_count(max_iter, "max_iter")
    check_ssp_assumptions(mdp)
    if initial_policy is None:
        policy = proper_policy(mdp) if mdp.is_episodic else np.argmax(mdp.R, axis=1)
    else:
        policy = np.asarray(initial_policy)
        if policy.ndim != 1:
            raise ModelError("policy_iteration needs a deterministic initial policy of shape (S,).")
        mdp.as_stochastic_policy(policy)  # validates
        policy = policy.astype(int)
        if mdp.is_episodic and improper_states(mdp, policy).size:
            raise ModelError(
                f"the initial policy is improper from state(s) {_list(improper_states(mdp, policy))}; "
                "policy iteration for an SSP must start from a proper policy (omit initial_policy to "
                "have one built)."
            )
    return _iterate(mdp, policy, max_iter, stop_rtol)


def _iterate(mdp: MDP, policy: np.ndarray, max_iter: int, stop_rtol: float) -> tuple[PlanningResult, PolicySystem]:
    """Howard's iterations from the (proper, validated) deterministic ``policy``: the result and the
    :class:`PolicySystem` of the returned policy (its factor, for the occupancy; :func:`policy_iteration`)."""
    stop = stop_rtol * (1.0 + float(np.max(np.abs(mdp.R))))
    for k in range(1, max_iter + 1):
        system = policy_system(mdp, policy)  # proper: built so, checked on entry or after each improvement
        V = system.values()
        new = greedy_policy(mdp, V, current=policy)
        if np.array_equal(new, policy) or (stop_rtol > 0 and bellman_residual(mdp, V) <= stop):
            if mdp.is_episodic:
                bound, residual = _ssp_bound(mdp, V)
            else:
                residual = bellman_residual(mdp, V)
                bound = residual / (1.0 - mdp.gamma)
            return PlanningResult(V, policy, k, residual, bound, "policy_iteration"), system
        if mdp.is_episodic and improper_states(mdp, new).size:
            raise ModelError(
                "policy improvement produced a policy that is improper from state(s) "
                f"{_list(improper_states(mdp, new))}: some improper policy has a finite (non -inf) value, "
                "which violates the SSP assumptions (every cycle avoiding termination must have negative "
                "total reward). Make transient rewards strictly negative."
            )
        policy = new
    raise ModelError(f"policy iteration did not converge within max_iter={max_iter} improvements.")
