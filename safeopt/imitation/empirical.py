"""Empirical occupancy measures and feature expectations of demonstrations (thesis eqs. 3.15, 3.36).

The estimate uses the same scaling as :mod:`safeopt.mdp.occupancy`, so that it can be compared with
(and matched by) a point of the flow polytope:

* discounted: ``mu_hat(s, a) = (1 - gamma) / m * sum_i sum_t gamma^t 1(s_t^i = s, a_t^i = a)``
  (eq. 3.15 with the normalisation of eq. 3.9, so ``mu_hat`` sums to at most 1);
* SSP: ``mu_hat(s, a)`` is the mean number of visits to ``(s, a)`` per episode, the unbiased estimate
  of the expected visit counts that the SSP flow constraints describe.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable

import numpy as np

from safeopt.errors import ModelError
from safeopt.imitation.features import feature_matrix
from safeopt.imitation.trajectories import Trajectory, check_trajectories
from safeopt.mdp.model import MDP

__all__ = ["empirical_occupancy", "empirical_feature_expectations", "check_occupancy", "step_weights"]


def step_weights(mdp: MDP, T: int, *, horizon: int | None = None) -> np.ndarray:
    """Weights of steps ``t = 0 .. T-1`` in the occupancy: ``(1 - gamma) gamma^t`` (discounted),
    ``1`` (SSP), or ``gamma^t`` for ``t < horizon`` (finite horizon, used by MaxEnt IRL)."""
    t = np.arange(T)
    if horizon is not None:
        return np.where(t < horizon, mdp.gamma**t, 0.0)
    if mdp.is_episodic:
        return np.ones(T)
    return (1.0 - mdp.gamma) * mdp.gamma**t


def empirical_occupancy(
    mdp: MDP, trajectories: Iterable[Trajectory], *, horizon: int | None = None
) -> np.ndarray:
    """The empirical occupancy ``mu_hat`` of the demonstrations, shape ``(S, A)`` (eq. 3.15).

    Parameters
    ----------
    trajectories:
        Demonstrations (validated with :func:`check_trajectories`).
    horizon:
        If given, count only steps ``t < horizon`` with weight ``gamma^t`` (the finite-horizon measure of
        MaxEnt IRL, Algorithm 5) instead of the stationary scaling above.

    Warns
    -----
    UserWarning
        For an SSP with truncated trajectories (their visit counts are cut short, so the estimate is
        biased low) and for a discounted MDP whose trajectories are too short for the discount tail
        (the missing weight ``gamma^T`` exceeds 1e-3).
    """
    trajs = check_trajectories(mdp, trajectories)
    S, A = mdp.n_states, mdp.n_actions
    lengths = np.array([len(tr) for tr in trajs])
    if horizon is None and mdp.is_episodic and any(tr.truncated and not tr.terminated for tr in trajs):
        n_trunc = sum(tr.truncated and not tr.terminated for tr in trajs)
        warnings.warn(
            f"{n_trunc} of {len(trajs)} SSP trajectories were truncated before terminating; their visit "
            "counts are cut short, so mu_hat is biased low. Use complete episodes where possible.",
            UserWarning,
            stacklevel=2,
        )
    if horizon is None and not mdp.is_episodic and lengths.size and mdp.gamma ** lengths.min() > 1e-3:
        warnings.warn(
            f"the shortest trajectory has {lengths.min()} steps, so the discount tail gamma^T = "
            f"{mdp.gamma ** lengths.min():.3g} of its occupancy is missing; sample longer episodes.",
            UserWarning,
            stacklevel=2,
        )
    if lengths.sum() == 0:
        return np.zeros((S, A))
    s = np.concatenate([tr.states[:-1] for tr in trajs])
    a = np.concatenate([tr.actions for tr in trajs])
    w = step_weights(mdp, int(lengths.max()), horizon=horizon)
    wt = np.concatenate([w[: len(tr)] for tr in trajs])
    counts = np.bincount(s * A + a, weights=wt, minlength=S * A)
    return (counts / len(trajs)).reshape(S, A)


def empirical_feature_expectations(
    mdp: MDP, trajectories: Iterable[Trajectory], phi, *, horizon: int | None = None
) -> np.ndarray:
    """Empirical feature expectations ``v_hat = Phi^T mu_hat``, shape ``(k,)`` (eqs. 3.23, 3.28, 3.36)."""
    Phi = feature_matrix(mdp, phi)
    mu_hat = empirical_occupancy(mdp, trajectories, horizon=horizon)
    return np.asarray(Phi.T @ mu_hat.ravel()).ravel()


def check_occupancy(mdp: MDP, mu, *, name: str = "mu_hat") -> np.ndarray:
    """Validate an ``(S, A)`` occupancy-like array (for example an empirical ``mu_hat``).

    Raises
    ------
    ModelError
        On a wrong shape, non-finite or negative entries, or (SSP) mass on terminal states, where the
        SSP measure counts visits to transient states only.
    """
    S, A = mdp.n_states, mdp.n_actions
    try:
        arr = np.asarray(mu, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name} must be a numeric (S, A) array; could not convert it ({exc}).") from exc
    if arr.shape != (S, A):
        if arr.shape == (S * A,):
            hint = f" (reshape the flat vector with {name}.reshape({S}, {A}))"
        else:
            hint = ""
        raise ModelError(f"{name} must have shape (S, A) = ({S}, {A}); got {arr.shape}{hint}.")
    if not np.all(np.isfinite(arr)):
        s, a = np.argwhere(~np.isfinite(arr))[0]
        raise ModelError(f"{name}[{s}, {a}] = {arr[s, a]} is not finite; an occupancy measure is finite.")
    if np.any(arr < 0):
        s, a = np.argwhere(arr < 0)[0]
        raise ModelError(
            f"{name}[{s}, {a}] = {arr[s, a]:.6g} is negative; an occupancy measure is >= 0 "
            "(use empirical_occupancy to build one from trajectories)."
        )
    if mdp.is_episodic and np.any(arr[mdp.terminal] != 0):
        s = int(mdp.terminal.nonzero()[0][np.argmax(arr[mdp.terminal].sum(axis=1) != 0)])
        raise ModelError(
            f"{name} puts mass on terminal state {s}; the SSP occupancy counts visits to transient states "
            "only, so set its terminal rows to 0."
        )
    return arr
