"""Soft (maximum causal entropy) backward and forward passes on sparse transitions.

The reward ``R`` is an ``(S, A)`` array; ``Q(s, a) = R(s, a) + gamma sum_s' P(s'|s, a) V(s')``,
``V(s) = log sum_a exp Q(s, a)`` and the Boltzmann policy ``pi(a|s) = exp(Q(s, a) - V(s))`` (thesis
Algorithm 5 in log space; SSP: ``V = 0`` on terminal states). Two settings:

* stationary (``horizon=None``): the soft-optimal policy of the discounted MDP or the SSP, by soft policy
  iteration (exact sparse evaluation of the entropy-regularised value, then soft improvement; a handful of
  sparse solves) or by plain soft value iteration (``method="value"``, the fixed point iteration of the
  soft Bellman operator, a ``gamma``-contraction when discounted);
* finite horizon ``T``: the time-dependent policy ``(T, S, A)`` of the backward pass.

The log-sum-exp is the plain numpy form ``m + log sum exp(Q - m)``, ``m = max_a Q``: measured on
``(S, 5)`` arrays, 21 times faster than ``scipy.special.logsumexp`` at ``S = 100`` (11 against 240 us, where
scipy's overhead dominated the backward pass) and 2.5-2.7 times at ``S = 2,500`` and ``40,000``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from safeopt.errors import ModelError, SolverError
from safeopt.mdp.model import MDP
from safeopt.solvers.status import Status

__all__ = ["SoftSolution", "soft_value_iteration", "soft_occupancy", "soft_policy", "finite_horizon_soft_policy",
           "logsumexp_rows"]


def logsumexp_rows(Q: np.ndarray) -> np.ndarray:
    """``log sum_a exp Q[s, a]`` per row of an ``(S, A)`` array (numerically stable, numpy only)."""
    m = Q.max(axis=1)
    m = np.where(np.isfinite(m), m, 0.0)
    return m + np.log(np.exp(Q - m[:, None]).sum(axis=1))


#: Soft values beyond this magnitude are treated as divergent (an improper loop with positive reward).
_SOFT_VALUE_LIMIT = 1e8


def _entropy(pi: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return -np.sum(np.where(pi > 0, pi * np.log(pi), 0.0), axis=1)


def soft_policy(
    mdp: MDP, R, *, tol: float = 1e-10, max_iter: int = 200, max_episode_length: float = 1e7
) -> tuple[np.ndarray, np.ndarray]:
    """Stationary soft-optimal (maximum causal entropy) policy for reward ``R`` ``(S, A)``.

    Soft policy iteration: evaluate the Boltzmann policy's entropy-regularised value exactly, by one
    sparse solve of ``(I - gamma P_pi) V = r_pi + H_pi`` (SSP: on the transient states, ``V = 0`` on
    terminal ones), then improve ``pi = softmax(R + gamma P V)``; stop when the soft Bellman residual
    ``||logsumexp(R + gamma P V) - V||_inf <= tol * max(1, ||V||_inf)``.

    Returns ``(pi, V)``: the ``(S, A)`` policy and the ``(S,)`` soft value.

    Raises
    ------
    ModelError
        If the soft value diverges: an SSP where a loop of states has reward plus entropy bonus ``>= 0``
        and can be repeated forever. Such a loop drives the Boltzmann policy towards never terminating
        while the Bellman residual vanishes, so divergence is detected by the expected episode length of
        the iterates exceeding ``max_episode_length`` steps (or the value exceeding 1e8).
    SolverError
        If the residual does not fall below ``tol`` in ``max_iter`` improvements.
    """
    pi, V, _ = _soft_policy_iteration(mdp, R, tol=tol, max_iter=max_iter, max_episode_length=max_episode_length)
    return pi, V


_DIVERGED = (
    "the soft (maximum-entropy) value diverges for this reward: some loop of states has reward plus entropy "
    "bonus >= 0 and can be repeated forever. Use more negative rewards (or a negative initial w0), a "
    "discount gamma < 1, or a finite horizon."
)


def _soft_policy_iteration(mdp: MDP, R, *, tol: float, max_iter: int, max_episode_length: float = 1e7):
    """Soft policy iteration; returns ``(pi, V, log_pi)`` (see :func:`soft_policy`)."""
    S, A = mdp.n_states, mdp.n_actions
    R = np.asarray(R, dtype=float)
    g = mdp.gamma
    T = mdp.transient if mdp.is_episodic else np.arange(S)
    pi = np.full((S, A), 1.0 / A)
    V = np.zeros(S)
    eye = sp.identity(T.size, format="csc")
    for _ in range(max_iter):
        r = (pi * R).sum(axis=1) + _entropy(pi)
        Ppi = mdp.transition_under(pi)
        M = (eye - g * Ppi[T][:, T]).tocsc()
        V = np.zeros(S)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                lu = spla.splu(M)
                V[T] = lu.solve(r[T])
                length = lu.solve(np.ones(T.size)) if mdp.is_episodic else None
            except (RuntimeError, RuntimeWarning) as exc:
                raise ModelError(_DIVERGED + f" (the evaluation matrix is singular: {exc})") from exc
        if not np.all(np.isfinite(V)) or np.max(np.abs(V)) > _SOFT_VALUE_LIMIT:
            raise ModelError(_DIVERGED)
        if length is not None and (not np.all(np.isfinite(length)) or np.max(length) > max_episode_length):
            raise ModelError(_DIVERGED + f" (expected episode length above {max_episode_length:g} steps)")
        Q = R + g * (mdp.P @ V).reshape(S, A)
        V_new = logsumexp_rows(Q)
        log_pi = Q - V_new[:, None]
        pi = np.exp(log_pi)
        pi /= pi.sum(axis=1, keepdims=True)  # exact normalisation despite rounding in logsumexp
        if mdp.is_episodic:
            V_new[mdp.terminal] = 0.0
        if np.max(np.abs(V_new - V)) <= tol * max(1.0, np.max(np.abs(V))):
            return pi, V_new, log_pi
    raise SolverError(
        f"soft policy iteration did not converge in {max_iter} improvements (residual "
        f"{np.max(np.abs(V_new - V)):.3g}); raise max_iter or use a finite horizon.",
        solver="soft_policy_iteration",
        status=Status.MAX_ITER,
    )


def finite_horizon_soft_policy(mdp: MDP, R, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Backward pass of Algorithm 5 in log space: ``(pi, V0)``, ``pi`` of shape ``(T, S, A)``.

    ``log(pi)`` is ``Q_t - V_t``; memory is ``O(T S A)``.

    ``V_T = 0``; ``Q_t = R + gamma P V_{t+1}``, ``V_t = logsumexp_a Q_t``, ``pi_t = exp(Q_t - V_t)``
    (SSP: ``V_t = 0`` on terminal states, where the episode has ended).
    """
    S, A = mdp.n_states, mdp.n_actions
    R = np.asarray(R, dtype=float)
    pi = np.empty((horizon, S, A))
    V = np.zeros(S)
    for t in range(horizon - 1, -1, -1):
        Q = R + mdp.gamma * (mdp.P @ V).reshape(S, A)
        V = logsumexp_rows(Q)
        pi[t] = np.exp(Q - V[:, None])
        pi[t] /= pi[t].sum(axis=1, keepdims=True)
        if mdp.is_episodic:
            V[mdp.terminal] = 0.0
    return pi, V


def _forward_counts(mdp: MDP, pi_t: np.ndarray) -> tuple[np.ndarray, float]:
    """Forward pass of Algorithm 5: ``sum_t gamma^t D_t(s) pi_t(a|s)`` ``(S, A)`` and the expected number
    of steps taken within the horizon (undiscounted)."""
    S, A = mdp.n_states, mdp.n_actions
    D = mdp.d0.copy()
    if mdp.is_episodic:
        D[mdp.terminal] = 0.0
    mu = np.zeros((S, A))
    PT = mdp.P.T.tocsr()
    steps = 0.0
    for t in range(pi_t.shape[0]):
        x = D[:, None] * pi_t[t]
        mu += mdp.gamma**t * x
        steps += float(D.sum())
        D = PT @ x.ravel()
        if mdp.is_episodic:
            D[mdp.terminal] = 0.0
    return mu, steps




@dataclass(frozen=True, eq=False)
class SoftSolution:
    """Result of :func:`soft_value_iteration`.

    ``policy``: ``(S, A)`` (stationary) or ``(T, S, A)`` (finite horizon); ``V``: ``(S,)`` soft value
    (at ``t = 0`` for a finite horizon); ``Q``: ``(S, A)`` soft Q-values (``t = 0``); ``residual``: the
    final soft Bellman residual ``||logsumexp(Q) - V||_inf`` (0 for a finite horizon, computed exactly);
    ``iterations``: improvements (policy iteration), sweeps (value iteration) or ``T``.
    """

    policy: np.ndarray
    V: np.ndarray
    Q: np.ndarray
    residual: float
    iterations: int
    horizon: int | None
    method: str


def _check_reward(mdp: MDP, R) -> np.ndarray:
    R = np.array(R, dtype=float)
    if R.shape != (mdp.n_states, mdp.n_actions):
        raise ModelError(f"the reward must have shape (S, A) = ({mdp.n_states}, {mdp.n_actions}); got {R.shape}.")
    if not np.all(np.isfinite(R)):
        raise ModelError("the reward has NaN or infinite entries.")
    if mdp.is_episodic:
        R[mdp.terminal] = 0.0
    return R


def _soft_value_sweeps(mdp: MDP, R: np.ndarray, *, tol: float, max_iter: int):
    """Plain soft value iteration ``V <- logsumexp(R + gamma P V)``; returns ``(V, Q, residual, sweeps)``."""
    S, A = mdp.n_states, mdp.n_actions
    V = np.zeros(S)
    for it in range(1, max_iter + 1):
        Q = R + mdp.gamma * (mdp.P @ V).reshape(S, A)
        V_new = logsumexp_rows(Q)
        if mdp.is_episodic:
            V_new[mdp.terminal] = 0.0
        if not np.all(np.isfinite(V_new)) or np.max(np.abs(V_new)) > _SOFT_VALUE_LIMIT:
            raise ModelError(_DIVERGED)
        res = float(np.max(np.abs(V_new - V)))
        V = V_new
        if res <= tol * max(1.0, float(np.max(np.abs(V)))):
            Q = R + mdp.gamma * (mdp.P @ V).reshape(S, A)
            return V, Q, res, it
    raise SolverError(f"soft value iteration did not converge in {max_iter} sweeps (residual {res:.3g}); raise "
                      "max_iter or use method='policy'.", solver="soft_value_iteration", status=Status.MAX_ITER)


def soft_value_iteration(mdp: MDP, R, *, horizon: int | None = None, method: str = "policy",
                         tol: float = 1e-10, max_iter: int | None = None) -> SoftSolution:
    """The soft-optimal (maximum causal entropy) policy of reward ``R`` ``(S, A)`` (module docstring).

    Parameters
    ----------
    horizon:
        ``None``: stationary; ``T >= 1``: the finite-horizon backward pass (Algorithm 5).
    method:
        Stationary only: ``"policy"`` (soft policy iteration, default; exact sparse evaluations) or
        ``"value"`` (plain soft value iteration, an independent fixed-point check).
    tol:
        Stop when the soft Bellman residual is ``<= tol * max(1, ||V||_inf)``.

    Raises
    ------
    ModelError
        A bad reward, horizon or method, or a soft value that diverges (an SSP loop whose reward plus
        entropy bonus is ``>= 0``).
    SolverError
        No convergence within ``max_iter`` (default 200 improvements or 100,000 sweeps).
    """
    R = _check_reward(mdp, R)
    S, A = mdp.n_states, mdp.n_actions
    if horizon is not None:
        horizon = int(horizon)
        if horizon < 1:
            raise ModelError(f"horizon must be a positive number of steps or None; got {horizon}.")
        pi, V0 = finite_horizon_soft_policy(mdp, R, horizon)
        with np.errstate(divide="ignore"):
            Q0 = np.log(pi[0]) + V0[:, None]  # Q_0 = log pi_0 + V_0
        return SoftSolution(pi, V0, Q0, 0.0, horizon, horizon, "backward")
    if method == "policy":
        pi, V, _ = _soft_policy_iteration(mdp, R, tol=tol, max_iter=max_iter or 200)
        Q = R + mdp.gamma * (mdp.P @ V).reshape(S, A)
        return SoftSolution(pi, V, Q, float(np.max(np.abs(_masked_lse(mdp, Q) - V))), -1, None, "policy")
    if method == "value":
        V, Q, res, it = _soft_value_sweeps(mdp, R, tol=tol, max_iter=max_iter or 100_000)
        pi = np.exp(Q - logsumexp_rows(Q)[:, None])
        pi /= pi.sum(axis=1, keepdims=True)
        return SoftSolution(pi, V, Q, res, it, None, "value")
    raise ModelError(f"method must be 'policy' or 'value'; got {method!r}.")


def _masked_lse(mdp: MDP, Q: np.ndarray) -> np.ndarray:
    V = logsumexp_rows(Q)
    if mdp.is_episodic:
        V[mdp.terminal] = 0.0
    return V


def soft_occupancy(mdp: MDP, R, *, horizon: int | None = None) -> np.ndarray:
    """Expected state-action counts ``(S, A)`` of the soft-optimal policy of ``R`` (the forward pass).

    ``horizon=None``: the occupancy of the stationary soft policy in the scaling of
    :mod:`safeopt.mdp.occupancy` (discounted: sums to 1; SSP: expected visits); ``horizon=T``:
    ``sum_{t < T} gamma^t D_t(s) pi_t(a|s)`` from ``d0`` (terminal states of an SSP end the episode).
    """
    sol = soft_value_iteration(mdp, R, horizon=horizon)
    if horizon is None:
        from safeopt.mdp.occupancy import occupancy

        return occupancy(mdp, sol.policy)
    return _forward_counts(mdp, sol.policy)[0]
