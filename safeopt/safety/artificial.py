"""The artificial reward of thesis eq. 4.13 and the safe policy ``pi_safe`` that is optimal for it.

The artificial reward knows only the forbidden set ``F`` and the terminal set::

    Rbar(s) = 0          if s is terminal
            = -alpha z   if s in F
            = -z         otherwise              (for every action a)

``z > 0`` is the cost of a step and ``alpha >= 1`` scales the cost of standing in a forbidden state. In
the episodic (SSP) setting ``pi_safe`` minimises ``E[steps] + (alpha - 1) E[visits to F]`` (times ``z``):
it heads for termination while avoiding ``F``; a larger ``alpha`` trades episode length for safety.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.errors import ModelError
from safeopt.mdp.model import MDP
from safeopt.mdp.planning import PlanningResult, policy_iteration
from safeopt.mdp.properness import check_termination_reachable
from safeopt.safety.forbidden import state_mask

__all__ = ["DEFAULT_ALPHA", "SafePolicy", "artificial_reward", "safe_policy"]

#: Default ``alpha`` of eq. 4.13 (the thesis gives no value): one step in ``F`` costs as much as 100.
DEFAULT_ALPHA = 100.0


def _check_z_alpha(z, alpha) -> tuple[float, float]:
    try:
        z, alpha = float(z), float(alpha)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"z and alpha must be numbers; got z={z!r}, alpha={alpha!r}.") from exc
    if not (np.isfinite(z) and z > 0):
        raise ModelError(f"z must be a finite number > 0 (the cost of one step, eq. 4.13); got {z}.")
    if not (np.isfinite(alpha) and alpha >= 1):
        raise ModelError(
            f"alpha must be a finite number >= 1 (a forbidden state costs alpha times a safe one, "
            f"eq. 4.13); got {alpha}."
        )
    return z, alpha


def artificial_reward(mdp: MDP, forbidden, *, z: float = 1.0, alpha: float = DEFAULT_ALPHA) -> np.ndarray:
    """The artificial reward ``Rbar`` of thesis eq. 4.13, shape ``(S, A)`` (the same for every action).

    ``forbidden``: boolean mask ``(S,)`` or indices (nonempty, not terminal). Raises :class:`ModelError`
    for ``z <= 0`` or ``alpha < 1``.
    """
    F = state_mask(mdp, forbidden)
    z, alpha = _check_z_alpha(z, alpha)
    r = np.where(F, -alpha * z, -z)
    r[mdp.terminal] = 0.0
    return np.repeat(r[:, None], mdp.n_actions, axis=1)


@dataclass(frozen=True, eq=False)
class SafePolicy:
    """``pi_safe`` with the planning result that certifies it.

    Attributes
    ----------
    policy:
        ``(S,)`` int, optimal for the artificial reward.
    reward:
        ``(S, A)``, the artificial reward ``Rbar``.
    planning:
        The :class:`~safeopt.mdp.planning.PlanningResult` (values under ``Rbar``, residual, bound).
    z, alpha:
        The parameters of eq. 4.13.
    """

    policy: np.ndarray
    reward: np.ndarray
    planning: PlanningResult
    z: float
    alpha: float


def safe_policy(mdp: MDP, forbidden, *, z: float = 1.0, alpha: float = DEFAULT_ALPHA) -> SafePolicy:
    """``pi_safe``: optimal for the artificial reward of eq. 4.13 (thesis 4.2.1), by policy iteration.

    The rewards of ``mdp`` are ignored (only its dynamics, ``d0``, ``gamma`` and terminal set are used).
    In the SSP setting every transient reward of ``Rbar`` is ``<= -z < 0``, so improper policies have
    value ``-inf`` and the problem is well posed as soon as termination is reachable from every state
    (Assumption 4.1.1, checked: :class:`ModelError` names the states where it fails).
    """
    Rbar = artificial_reward(mdp, forbidden, z=z, alpha=alpha)
    check_termination_reachable(mdp)
    res = policy_iteration(mdp.with_rewards(Rbar))
    z, alpha = _check_z_alpha(z, alpha)
    return SafePolicy(res.policy, Rbar, res, z, alpha)
