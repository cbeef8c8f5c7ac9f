"""Result dataclasses of the imitation methods, and the policy checks they share.

Every result holds the returned ``policy`` (``(S, A)`` stochastic), the occupancy ``mu`` (``(S, A)``,
scaled as in :mod:`safeopt.mdp.occupancy`), the method's ``objective``, the optimisation
``certificate`` (a :class:`~safeopt.solvers.certification.Certificate`: primal residual, dual residual,
gap, tolerance, status and backend of the method's last program, or ``None`` for behaviour cloning, which
solves none), the theoretical ``bound`` where one applies, and ``episode_length``: the expected
number of steps from ``d0`` under the returned policy (SSP), ``1 / (1 - gamma)`` when discounted.
Arrays in a result are read-only.

Sign convention: ``objective`` is the quantity the method optimises, in the sense and units stated by
each result class (for example ``||Phi^T (mu - mu_hat)||_1``, minimised, or LPAL's margin ``beta``,
maximised). ``to_dict()["objective"]`` (the output form) is the same number; ``certificate.primal_objective``
(``to_dict()["program_objective"]``) is ``c'x`` of the (scaled, minimisation-form) program the backend
solved, which may differ in sign and scale. ``print(res)`` shows a one-line summary (scalars, array
shapes), not the arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from safeopt.errors import ModelError
from safeopt.mdp.model import MDP
from safeopt.solvers.certification import Certificate

__all__ = [
    "ImitationResult",
    "L1Result",
    "LPALResult",
    "MaxMarginResult",
    "MaxEntResult",
    "TabularBCResult",
    "PolicyEvaluation",
    "evaluate_policy",
    "policy_value",
]


def _freeze(obj) -> None:
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray):
            v.setflags(write=False)


@dataclass(frozen=True, eq=False, repr=False)
class ImitationResult:
    """Fields shared by every imitation method (see the module docstring)."""

    method: str
    mu: np.ndarray
    policy: np.ndarray
    objective: float
    certificate: Certificate | None
    bound: float | None
    episode_length: float
    wall_time: float

    def __post_init__(self) -> None:
        _freeze(self)

    def to_dict(self) -> dict | None:
        """The certificate as a plain dict (output), ``None`` without one. One sign convention:
        ``objective`` is the result's objective; ``program_objective`` the backend's ``c'x`` of the scaled
        minimisation program it solved."""
        if self.certificate is None:
            return None
        return {**self.certificate.to_dict(), "objective": self.objective,
                "program_objective": self.certificate.primal_objective}

    def __repr__(self) -> str:
        from safeopt.summary import summary_repr

        return summary_repr(self)

    def value(self, mdp: MDP, R=None) -> float:
        """Expected return ``d0 . V^pi`` of the returned policy under reward ``R`` (default ``mdp.R``)."""
        return policy_value(mdp if R is None else mdp.with_rewards(R), self.policy)


@dataclass(frozen=True, eq=False, repr=False)
class L1Result(ImitationResult):
    """Result of :func:`~safeopt.imitation.l1.imitate_l1` and ``distribution_matching``.

    ``objective`` is ``||Phi^T (mu - mu_hat)||_1`` at the returned ``mu`` (the worst value gap to the
    empirical expert over ``||w||_inf <= 1``, eq. 4.9); ``bound`` equals it (see
    :meth:`value_gap_bound`). ``l1_optimum`` is the optimum of the first LP, ``tie_break`` the rule that
    picked ``mu`` on the optimal face and ``tie_break_objective`` its value (expected episode length for
    ``"shortest"``, ``||mu - mu_hat||_1`` for ``"closest"``). ``adversary`` is a maximiser ``w*``
    (``(k,)``, entries in ``[-1, 1]``) of the inner problem of eq. 4.7: the reward direction ``Phi w*``
    along which the learner's feature counts differ most from the expert's. ``extraction_error`` is
    ``||occupancy(policy) - mu||_1`` (Theorem 3.1.2 says 0). ``certificates`` holds one certificate per
    LP solved (``certificate`` is the last). ``scale`` is the factor by which the LPs' right-hand side
    was multiplied (their certificates are in those scaled units).
    """

    adversary: np.ndarray
    l1_optimum: float
    tie_break: str
    tie_break_objective: float
    extraction_error: float
    certificates: tuple
    scale: float

    def value_gap_bound(self, eps: float) -> float:
        """Bound on ``|J_w(pi) - J_w(pi_exp)|`` for every ``||w||_inf <= 1`` (analogue of eq. 4.10):
        ``objective + eps <= 2 eps`` when ``eps >= ||Phi^T (mu_exp - mu_hat)||_1``."""
        return float(self.objective + eps)


@dataclass(frozen=True, eq=False, repr=False)
class LPALResult(ImitationResult):
    """Result of :func:`~safeopt.imitation.lpal.lpal` (Algorithm 3).

    ``objective`` is the optimal margin ``beta``; ``margins`` ``(k,)`` are
    ``Phi^T mu_policy - v_hat`` feature by feature (each ``>= beta`` up to solver tolerance), with
    ``mu_policy`` the exact occupancy of the returned policy. ``bound`` is ``beta``: for every convex
    combination ``w`` of the features, ``J_w(pi) >= J_w(expert, empirical) + beta``.
    """

    beta: float
    margins: np.ndarray
    v_hat: np.ndarray
    tie_break: str
    extraction_error: float
    certificates: tuple
    scale: float


@dataclass(frozen=True, eq=False, repr=False)
class MaxMarginResult(ImitationResult):
    """Result of :func:`~safeopt.imitation.max_margin.max_margin` (Algorithm 4 and QP 3.32).

    ``weights`` ``(n,)`` is the mixture ``lambda`` over ``policies`` (``(n, S, A)``, deterministic
    policies one-hot encoded) whose feature expectations are ``feature_expectations`` ``(n, k)``;
    ``policy`` is the stationary policy of the mixed occupancy ``mu = sum_i lambda_i mu_i``
    (Theorem 3.1.2), which has the mixed feature expectations. ``objective`` and ``bound`` are
    ``||v_hat - sum_i lambda_i v_i||_2``: by eq. 3.31 every reward ``w . phi`` with ``||w||_2 <= 1``
    has ``|J_w(pi) - J_w(expert, empirical)| <= bound``. ``margins`` is the history of ``t^(i)``,
    ``lower_bound`` the best certified lower bound on the distance from ``v_hat`` to the achievable
    feature expectations, ``reward_weights`` ``(n - 1, k)`` the ``w^(i)`` of each iteration;
    ``converged`` says whether the stopping rule held within ``max_iter``.
    """

    weights: np.ndarray
    policies: np.ndarray
    feature_expectations: np.ndarray
    v_hat: np.ndarray
    margins: np.ndarray
    lower_bound: float
    reward_weights: np.ndarray
    converged: bool


@dataclass(frozen=True, eq=False, repr=False)
class MaxEntResult(ImitationResult):
    """Result of :func:`~safeopt.imitation.maxent.maxent_irl` (Algorithms 5-6, eqs. 3.33-3.40).

    ``w`` ``(k,)`` are the reward weights (``R = Phi w``). ``policy`` is the soft-optimal policy:
    ``(S, A)`` when stationary (``horizon=None``) or ``(T, S, A)`` for a finite horizon, in which case
    ``mu`` is the expected (``gamma^t``-weighted) state-action count over the horizon. ``objective`` is
    the final dual objective ``w . v_hat - d0 . V_soft`` (whose gradient is eq. 3.40, minus the l2
    term); ``log_likelihood`` the history of the mean causal log-likelihood of the demonstrated actions,
    ``dual_history`` that of the objective, ``gradient_norm`` the final ``||grad||_inf`` and
    ``converged`` whether it reached ``grad_tol``.
    """

    w: np.ndarray
    horizon: int | None
    log_likelihood: np.ndarray
    dual_history: np.ndarray
    gradient_norm: float
    converged: bool
    iterations: int


@dataclass(frozen=True, eq=False, repr=False)
class TabularBCResult(ImitationResult):
    """Result of :func:`~safeopt.imitation.bc_tabular.behavioral_cloning_tabular`.

    ``objective`` is the mean log-likelihood per demonstrated step (maximised by the cloned policy),
    ``counts`` ``(S, A)`` the demonstrated counts and ``visited`` ``(S,)`` the states seen.
    """

    counts: np.ndarray
    visited: np.ndarray


@dataclass(frozen=True)
class PolicyEvaluation:
    """Exact occupancy ``mu`` ``(S, A)`` and expected episode length from ``d0`` of a policy."""

    mu: np.ndarray
    episode_length: float


def evaluate_policy(mdp: MDP, policy) -> PolicyEvaluation:
    """Occupancy and expected episode length of ``policy`` by sparse solves.

    Raises
    ------
    ModelError
        If an SSP policy is improper (it never terminates with probability 1 from some state).
    """
    from safeopt.mdp.occupancy import occupancy

    mu = occupancy(mdp, policy)
    length = float(mu.sum()) if mdp.is_episodic else 1.0 / (1.0 - mdp.gamma)
    return PolicyEvaluation(mu, length)


def policy_value(mdp: MDP, policy) -> float:
    """``J(pi) = d0 . V^pi`` by exact policy evaluation (``mdp.R`` is the reward)."""
    from safeopt.mdp.model import require_mdp
    from safeopt.mdp.planning import policy_evaluation

    require_mdp(mdp, "policy_value")
    pi = np.asarray(policy)
    if pi.ndim == 3:
        raise ModelError("a time-dependent (T, S, A) policy has no stationary value; evaluate it per step.")
    return float(mdp.d0 @ policy_evaluation(mdp, policy))
