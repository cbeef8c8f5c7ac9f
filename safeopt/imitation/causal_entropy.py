"""Causal entropy and Jensen-Shannon divergence of occupancy measures, and their exponential-cone forms.

Occupancy form of the causal entropy (the scaling of :mod:`safeopt.mdp.occupancy`)::

    H(mu) = - sum_{s, a} mu(s, a) log( mu(s, a) / rho(s) ),      rho(s) = sum_a mu(s, a),

which is ``sum_s rho(s) H(pi(.|s))`` for the policy ``pi = mu / rho`` of eq. 3.13: the expected total
entropy of the actions until termination (SSP), or ``(1 - gamma)`` times the discounted causal entropy
``E sum_t gamma^t H(pi(.|s_t))`` (discounted). Each term is minus the relative entropy
``x log(x / y)`` at ``(mu(s, a), rho(s))``, the perspective of ``x log x``, which is jointly convex; a
linear map ``mu -> (mu, rho)`` keeps it convex, so ``H`` is concave on the flow polytope (see
``proofs/causal_entropy_concave.md``). In cone form ``t <= -mu log(mu / rho)`` is ``(t, mu, rho) in
K_exp``, one cone per state-action pair.

Jensen-Shannon divergence of nonnegative measures (eq. 3.49), with ``m = (mu + mu_hat) / 2``::

    D_JS(mu || mu_hat) = 1/2 sum [ mu log(mu / m) + mu_hat log(mu_hat / m) ]  >= 0  (= 0 iff mu = mu_hat).

For probability measures it is the usual JS divergence (eq. 3.48: ``psi_GAIL* = 2 D_JS - log 4``).
Where ``mu_hat = 0`` the term is ``mu log 2 / 2`` (linear); elsewhere ``mu log(mu / m) <= r`` is
``(-r, mu, m) in K_exp`` and ``-log m <= u`` is ``(-u, 1, m) in K_exp``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from safeopt.imitation.results import ImitationResult

__all__ = ["causal_entropy", "js_divergence", "entropy_cone_rows", "GAILResult", "MCEResult"]


def _xlogy_ratio(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``x log(x / y)`` elementwise with ``0 log 0 = 0``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(x > 0, x * np.log(np.where(x > 0, x, 1.0) / np.where(y > 0, y, 1.0)), 0.0)


def causal_entropy(mu) -> float:
    """``H(mu) = -sum mu log(mu / rho)`` of an ``(S, A)`` occupancy measure (module docstring), nats."""
    mu = np.maximum(np.asarray(mu, dtype=float), 0.0)
    rho = np.broadcast_to(mu.sum(axis=1, keepdims=True), mu.shape)
    return float(-_xlogy_ratio(mu, rho).sum())


def js_divergence(mu, mu_hat) -> float:
    """``D_JS(mu || mu_hat)`` of two nonnegative ``(S, A)`` measures (module docstring), nats."""
    mu = np.maximum(np.asarray(mu, dtype=float), 0.0)
    mu_hat = np.maximum(np.asarray(mu_hat, dtype=float), 0.0)
    m = 0.5 * (mu + mu_hat)
    return float(0.5 * (_xlogy_ratio(mu, m).sum() + _xlogy_ratio(mu_hat, m).sum()))


def entropy_cone_rows(fl, mu_col: int, t_col: int, n_cols: int) -> sp.csr_matrix:
    """Rows ``-(t_j, mu_j, rho_s(j))`` of the entropy cones in Clarabel's ``A x + s = b`` form, ``b = 0``.

    ``fl`` is the (scaled) flow polytope: column ``j`` of its ``A_eq`` is pair ``fl.pairs[j]``; the LP
    vector ``mu`` starts at column ``mu_col``, ``t`` at ``t_col``. Returns a ``(3 n, n_cols)`` CSR matrix,
    rows ``3j, 3j + 1, 3j + 2`` for pair ``j``. No loop over states: ``rho`` rows are gathered from the
    pair-to-state incidence.
    """
    n = fl.n
    A = fl.flow.shape[1]
    col_state = fl.pairs // A
    # columns of the same state are contiguous in fl.pairs (all actions of each state, in order)
    first = np.searchsorted(col_state, col_state, side="left")
    j = np.arange(n)
    rho_cols = (first[:, None] + np.arange(A)[None, :]).ravel()
    rows = np.concatenate([3 * j, 3 * j + 1, np.repeat(3 * j + 2, A)])
    cols = np.concatenate([t_col + j, mu_col + j, mu_col + rho_cols])
    return sp.csr_matrix((-np.ones(rows.size), (rows, cols)), shape=(3 * n, n_cols))


@dataclass(frozen=True, eq=False, repr=False)
class MCEResult(ImitationResult):
    """Result of :func:`~safeopt.imitation.mce_convex.mce_irl_convex`.

    ``objective`` and ``entropy`` are ``H(mu)`` (nats, the scaling of :mod:`safeopt.mdp.occupancy`),
    evaluated from ``mu``. ``reward`` ``(S, A)`` is ``Phi w`` with ``w`` ``(k,)`` the duals of the
    feature constraints (0 on terminal states of an SSP): the soft-optimal policy for ``reward``
    (:func:`~safeopt.imitation.soft.soft_value_iteration`) is ``policy``. ``V`` ``(S,)`` are the duals
    of the flow constraints (the soft value). ``eps`` is the l1 budget ``||Phi^T mu - v_hat||_1 <= eps``
    (``None``: exact matching), ``eps_min`` the smallest feasible budget (the l1 LP's optimum) when it
    was computed, ``feature_gap`` ``||Phi^T mu - v_hat||_1`` at the answer. ``certificate`` is the conic
    certificate of :func:`safeopt.solvers.conic.certify_conic` (scaled program, ``scale`` stored);
    ``certificates`` also holds the l1 LP's when ``eps="min"``. ``resolves``: the conic program's re-solves;
    ``policy_residual``: its accuracy check (how far ``policy`` is from the soft-optimal policy of
    ``reward``, :func:`policy_residual`).
    """

    w: np.ndarray
    reward: np.ndarray
    V: np.ndarray
    entropy: float
    eps: float | None
    eps_min: float | None
    feature_gap: float
    extraction_error: float
    certificates: tuple
    scale: float
    resolves: int = 0
    policy_residual: float = 0.0


@dataclass(frozen=True, eq=False, repr=False)
class GAILResult(ImitationResult):
    """Result of :func:`~safeopt.imitation.gail.gail_tabular`.

    ``objective`` is ``D_JS(mu || mu_hat) - lam H(mu)`` (eq. 3.49) evaluated from ``mu``; ``js`` and
    ``entropy`` its two parts (nats). ``discriminator`` ``(S, A)`` is the optimal
    ``D*(s, a) = mu / (mu + mu_hat)`` of eq. 3.47 (``nan`` where both vanish) and ``reward`` ``(S, A)``
    ``-log(2 D*) / (2 lam)``, the reward for which ``policy`` is soft-optimal (stationarity of eq. 3.49;
    ``None`` when ``lam == 0``). ``V`` ``(S,)``: duals of the flow constraints. ``certificate``: the
    conic certificate (scaled program, ``scale`` stored); ``resolves`` and ``policy_residual`` as for
    :class:`MCEResult` (the check is 0 when ``lam == 0``, where there is no reward).
    """

    lam: float
    js: float
    entropy: float
    discriminator: np.ndarray
    reward: np.ndarray | None
    V: np.ndarray
    extraction_error: float
    certificates: tuple
    scale: float
    resolves: int = 0
    policy_residual: float = 0.0


def occupancy_target(mdp, data, *, flow: bool = True) -> tuple[np.ndarray, bool]:
    """``(mu_hat, from_demos)`` from demonstrations (a sequence of ``Trajectory``) or an ``(S, A)`` array.

    Arrays are validated by :func:`~safeopt.imitation.empirical.check_occupancy` (its flow-scale check
    only with ``flow=True``: finite-horizon counts are not a flow); demonstrations by
    :func:`~safeopt.imitation.trajectories.check_trajectories` and turned into the empirical occupancy
    (eq. 3.15).
    """
    from safeopt.imitation.empirical import check_occupancy, empirical_occupancy
    from safeopt.imitation.trajectories import Trajectory

    if isinstance(data, np.ndarray) or (isinstance(data, (list, tuple)) and data
                                        and not isinstance(data[0], Trajectory)):
        return check_occupancy(mdp, data, name="mu_hat", flow=flow), False
    return empirical_occupancy(mdp, data), True


def policy_residual(mdp, mu: np.ndarray, reward: np.ndarray) -> float:
    """``max |mu / rho - pi_soft|`` over visited states, ``pi_soft`` the soft-optimal policy of ``reward``.

    The programs' optimality conditions say the two policies coincide (stationarity in ``mu``); the value
    measures how far an interior-point answer is from that, and is ``inf`` where the soft value of
    ``reward`` diverges. Visited: ``rho(s) > 1e-9 max rho``.
    """
    from safeopt.errors import SafeoptError
    from safeopt.imitation.soft import soft_value_iteration

    mu = np.maximum(mu, 0.0)
    rho = mu.sum(axis=1)
    vis = rho > 1e-9 * float(np.max(rho, initial=0.0))
    try:
        pi_soft = soft_value_iteration(mdp, reward).policy
    except SafeoptError:
        return float("inf")
    return float(np.max(np.abs(mu[vis] / rho[vis, None] - pi_soft[vis]), initial=0.0))
