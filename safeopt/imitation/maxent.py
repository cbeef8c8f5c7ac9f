"""Maximum (causal) entropy IRL with state-action features (thesis Algorithms 5-6, eqs. 3.33-3.40).

The reward is ``R_w(s, a) = w . phi(s, a)`` (eq. 3.33). The soft backward pass (Algorithm 5, in log
space) gives ``Q(s, a) = R_w(s, a) + gamma sum_s' P(s'|s, a) V(s')`` and
``V(s) = log sum_a exp Q(s, a)``, and the Boltzmann policy ``pi(a|s) = exp(Q(s, a) - V(s))`` (the local
action probabilities ``Z_a / Z_s``); the forward pass gives its expected state-action counts ``mu_w``.
The weights maximise the concave dual

    g(w) = w . v_hat - c * d0 . V_w(s_0) - (l2 / 2) ||w||^2,        grad g = v_hat - Phi^T mu_w - l2 w

(eq. 3.40, with ``c = 1 - gamma`` in the normalised discounted scaling and ``c = 1`` otherwise), whose
maximiser matches the feature expectations ``v_hat = Phi^T mu_hat`` (eq. 3.35). Two settings:

* ``horizon=T`` (Algorithm 5 as printed): a time-dependent policy over ``T`` steps; the counts weigh step
  ``t`` by ``gamma^t``; terminal states of an SSP end the episode (``V = 0`` there).
* ``horizon=None``: the stationary soft-optimal policy of the discounted MDP or the SSP, computed by soft
  policy iteration (exact sparse evaluation of the entropy-regularised value, then soft improvement),
  which converges in a handful of sparse solves; its counts are the occupancy of
  :mod:`safeopt.mdp.occupancy`.

Unlike the MCE-IRL of the ``imitation`` library (fixed horizon, dense transitions, state-only rewards),
transitions stay sparse, rewards may depend on the action, and SSPs are supported.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Iterable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from safeopt.errors import DataError, ModelError
from safeopt.imitation.empirical import empirical_occupancy
from safeopt.imitation.features import feature_matrix
from safeopt.imitation.results import MaxEntResult
from safeopt.imitation.soft import (
    _forward_counts,
    _soft_policy_iteration,
    finite_horizon_soft_policy,
    soft_policy,
)
from safeopt.imitation.trajectories import Trajectory, check_trajectories
from safeopt.mdp.model import MDP
from safeopt.solvers.certification import Certificate
from safeopt.solvers.status import Status

__all__ = ["maxent_irl", "soft_policy", "finite_horizon_soft_policy"]

#: Stall rule of the L-BFGS ascent: stop when the dual rose by at most ``_STALL_REL`` (relative) over the
#: last ``_STALL`` iterations. Measured on a 10 x 10 grid with l2 = 1e-3: the gradient floors at 1.5e-8
#: while the dual moves by 1e-14 relative (the noise of the sparse solves), and grad_tol = 1e-8 used to
#: spend 200 iterations (2,500 soft-value solves, 20-50 s) there.
_STALL = 5
_STALL_REL = 1e-13


def _lbfgs_ascent(fg, w0: np.ndarray, *, grad_tol: float, max_iter: int, callback, memory: int = 20):
    """Maximise a concave ``f`` by L-BFGS with a backtracking (Armijo) line search.

    ``fg(w) -> (f, grad)``; ``f = -inf`` marks a point where ``f`` is undefined (divergent soft values),
    which the line search treats as a failed step. Stops when ``||grad||_inf <= grad_tol``. Returns
    ``(w, iterations, message)``.
    """
    w = w0.copy()
    f, g = fg(w)
    callback(w)
    s_hist: list[np.ndarray] = []
    y_hist: list[np.ndarray] = []
    f_hist: list[float] = []
    for it in range(max_iter):
        f_hist.append(f)
        if np.max(np.abs(g)) <= grad_tol:
            return w, it, "gradient tolerance reached"
        # two-loop recursion on h = -f: direction p = -H grad h = H g
        q = g.copy()
        alphas = []
        for s_, y_ in zip(reversed(s_hist), reversed(y_hist)):
            a = (s_ @ q) / (y_ @ s_)
            alphas.append(a)
            q -= a * y_
        if s_hist:
            q *= (s_hist[-1] @ y_hist[-1]) / (y_hist[-1] @ y_hist[-1])
        else:
            q /= max(1.0, float(np.max(np.abs(g))))
        for (s_, y_), a in zip(zip(s_hist, y_hist), reversed(alphas)):
            q += (a - (y_ @ q) / (y_ @ s_)) * s_
        p = q
        slope = float(g @ p)
        if slope <= 0:  # not an ascent direction (lost curvature): restart from the gradient
            s_hist.clear()
            y_hist.clear()
            p = g / max(1.0, float(np.max(np.abs(g))))
            slope = float(g @ p)
        if len(f_hist) > _STALL and f - f_hist[-_STALL - 1] <= _STALL_REL * max(1.0, abs(f)):
            # the dual no longer increases beyond the rounding noise of its inner solves: a smaller gradient
            # is not attainable from here, and further line searches only burn soft-value solves
            return w, it, (f"stalled (the dual rose by less than {_STALL_REL:g} relative in {_STALL} iterations; "
                           f"||grad||_inf = {np.max(np.abs(g)):.2g} is the attainable floor)")
        step = 1.0
        for _ in range(60):
            w_new = w + step * p
            f_new, g_new = fg(w_new)
            if np.isfinite(f_new) and f_new >= f + 1e-4 * step * slope:
                break
            step *= 0.5
        else:
            return w, it, "line search failed (no ascent step found)"
        s_vec, y_vec = w_new - w, g - g_new  # y for the convex h = -f
        if y_vec @ s_vec > 1e-12 * max(1.0, float(s_vec @ s_vec)):
            s_hist.append(s_vec)
            y_hist.append(y_vec)
            if len(s_hist) > memory:
                s_hist.pop(0)
                y_hist.pop(0)
        w, f, g = w_new, f_new, g_new
        callback(w)
    if np.max(np.abs(g)) <= grad_tol:
        return w, max_iter, "gradient tolerance reached"
    return w, max_iter, "max_iter reached"


def _default_w0(mdp: MDP, Phi: sp.csr_matrix) -> np.ndarray:
    """Zeros when discounted; for an SSP the least-squares ``w`` with ``Phi w ~ -(1 + log A)`` on the
    transient pairs (a cost per step above the largest entropy bonus ``log A``, under which soft values
    stay finite), or zeros if that fit is poor."""
    k = Phi.shape[1]
    if not mdp.is_episodic:
        return np.zeros(k)
    F = Phi[mdp.transient_pairs]
    target = np.full(F.shape[0], -(1.0 + np.log(mdp.n_actions)))
    w = spla.lsqr(F, target, atol=1e-10, btol=1e-10)[0]
    if np.max(np.abs(F @ w - target)) <= 0.5:  # every step still costs more than log A + 0.5
        return w
    return np.zeros(k)


def _target(mdp: MDP, data, horizon: int | None):
    """``(mu_hat, (s, a, t, m))`` from demonstrations or an ``(S, A)`` occupancy target (``m = 0``: none).

    Demonstrations shorter than ``horizon`` that neither terminated nor are complete SSP episodes would
    count too few steps (their feature expectations biased low): :class:`DataError`.
    """
    from safeopt.imitation.causal_entropy import occupancy_target

    if isinstance(data, np.ndarray) or (isinstance(data, (list, tuple)) and data
                                        and not isinstance(data[0], Trajectory)):
        mu_hat, _ = occupancy_target(mdp, data, flow=horizon is None)
        empty = np.zeros(0, dtype=int)
        return mu_hat, (empty, empty, empty, 0)
    trajs = check_trajectories(mdp, data)
    if horizon is not None:
        short = [i for i, tr in enumerate(trajs) if len(tr) < horizon and not tr.terminated]
        if short:
            raise DataError(
                f"{len(short)} of {len(trajs)} demonstrations (first: index {short[0]}, {len(trajs[short[0]])} "
                f"steps) are shorter than horizon = {horizon} and did not terminate, so their feature counts "
                "stop early and the fit would match biased expectations. Sample at least horizon steps, or "
                "use a horizon no longer than the shortest demonstration.")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # truncation bias is irrelevant within a horizon
        mu_hat = empirical_occupancy(mdp, trajs, horizon=horizon)
    s_dem = np.concatenate([tr.states[:-1] for tr in trajs])
    a_dem = np.concatenate([tr.actions for tr in trajs])
    t_dem = np.concatenate([np.arange(len(tr)) for tr in trajs])
    if horizon is not None:
        keep = t_dem < horizon
        s_dem, a_dem, t_dem = s_dem[keep], a_dem[keep], t_dem[keep]
    return mu_hat, (s_dem, a_dem, t_dem, len(trajs))


def _warn_fit(iterations, gnorm, grad_tol, message, converged, l2, feature_gap) -> None:
    """The two warnings of :func:`maxent_irl`: not converged, or converged but biased by the ridge."""
    if not converged:
        warnings.warn(
            f"maxent_irl stopped after {iterations} iterations with ||grad||_inf = {gnorm:.3g} > grad_tol = "
            f"{grad_tol:g} ({message}); the weights may be unbounded (add l2 > 0) or need more iterations.",
            UserWarning, stacklevel=3)
    elif l2 > 0 and feature_gap > 100 * grad_tol:
        warnings.warn(
            f"maxent_irl converged for the ridge-regularised dual, but the ridge l2 = {l2:g} leaves the feature "
            f"expectations {feature_gap:.3g} (sup norm) away from the demonstrations' (grad_tol = {grad_tol:g}); "
            "use a smaller l2, or mce_irl_convex with an l1 budget eps for a certified relaxed match.",
            UserWarning, stacklevel=3)


def maxent_irl(
    mdp: MDP,
    demos: Iterable[Trajectory] | np.ndarray,
    phi,
    *,
    horizon: int | None = None,
    l2: float = 0.0,
    grad_tol: float = 1e-6,
    max_iter: int = 200,
    w0=None,
) -> MaxEntResult:
    """Maximum-entropy IRL (Algorithm 6) by L-BFGS ascent on the concave dual (see the module docstring).

    The gradient steps of Algorithm 6 use eq. 3.40; L-BFGS uses the same gradient with curvature
    information and a backtracking line search (which also steps back from rewards whose soft value
    diverges).

    Parameters
    ----------
    demos:
        Expert trajectories, ``v_hat = Phi^T mu_hat`` with ``mu_hat`` from
        :func:`~safeopt.imitation.empirical.empirical_occupancy` (with ``horizon`` when given); or an
        ``(S, A)`` occupancy target ``mu_hat`` itself (finite-horizon counts when ``horizon`` is given; the
        log-likelihood history is then ``nan``). With a horizon, a demonstration shorter than it that did
        not terminate raises :class:`~safeopt.errors.DataError`.
    phi:
        Features, ``(S, A, k)`` or ``(S*A, k)`` (dense or sparse).
    horizon:
        ``None`` for the stationary soft policy (discounted or SSP), or ``T`` steps.
    l2:
        Optional ridge ``(l2 / 2) ||w||^2``; it keeps ``w`` finite when ``v_hat`` lies on the boundary of
        the achievable feature expectations (for example a feature the demonstrations never touch).
    grad_tol:
        Stop when ``||grad g(w)||_inf <= grad_tol`` (gradient of eq. 3.40 plus the ridge term).
    max_iter:
        Maximum number of L-BFGS iterations; if reached first, ``converged`` is False and a
        ``UserWarning`` says so.
    w0:
        Initial weights ``(k,)``. Default: zeros when discounted; for an SSP the least-squares fit of a
        cost per step above the entropy bonus, ``Phi w0 ~ -(1 + log A)`` (zero reward makes the entropy
        bonus favour never-ending episodes), or zeros if the features cannot express it.
    """
    t0 = time.perf_counter()
    Phi = feature_matrix(mdp, phi)
    k = Phi.shape[1]
    if horizon is not None:
        horizon = int(horizon)
        if horizon < 1:
            raise ModelError(f"horizon must be a positive number of steps or None; got {horizon}.")
    if l2 < 0:
        raise ModelError(f"l2 must be >= 0; got {l2}.")
    mu_hat, dem = _target(mdp, demos, horizon)
    v_hat = np.asarray(Phi.T @ mu_hat.ravel()).ravel()
    c = 1.0 if (horizon is not None or mdp.is_episodic) else 1.0 - mdp.gamma

    cache: dict = {}

    def solve(w: np.ndarray):
        key = w.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = _dual_and_gradient(mdp, Phi, w, v_hat, c, l2, horizon, dem)
        return cache[key]

    duals: list[float] = []
    logliks: list[float] = []

    def fg(w):
        try:
            dual, grad, *_ = solve(w)
        except ModelError:
            return -np.inf, None  # the soft value diverges here: the line search steps back
        return dual, grad

    w_init = _default_w0(mdp, Phi) if w0 is None else np.asarray(w0, dtype=float)
    if w_init.shape != (k,):
        raise ModelError(f"w0 must have shape ({k},); got {w_init.shape}.")
    solve(w_init)  # raises a clear ModelError if the soft value diverges at the start

    def record(w):
        dual, _, _, _, _, ll = solve(w)
        duals.append(dual)
        logliks.append(ll)

    w, iterations, message = _lbfgs_ascent(fg, w_init, grad_tol=grad_tol, max_iter=max_iter, callback=record)
    dual, grad, pi, mu, steps, _ = solve(w)
    gnorm = float(np.max(np.abs(grad)))
    converged = gnorm <= grad_tol
    feature_gap = float(np.max(np.abs(grad + l2 * w)))  # ||v_hat - Phi^T mu_w||_inf, the ridge term removed
    _warn_fit(iterations, gnorm, grad_tol, message, converged, l2, feature_gap)
    return MaxEntResult(
        method="maxent_irl", mu=mu, policy=pi, objective=dual,
        certificate=Certificate(gnorm, 0.0, 0.0, float(grad_tol), Status.OPTIMAL if converged else Status.MAX_ITER,
                                "L-BFGS", f"{message}; feature gap {feature_gap:.3g}", dual, dual,
                                int(iterations), time.perf_counter() - t0),
        bound=None, episode_length=steps, wall_time=time.perf_counter() - t0, w=w, horizon=horizon,
        log_likelihood=np.array(logliks), dual_history=np.array(duals), gradient_norm=gnorm,
        converged=converged,
        iterations=int(iterations),
    )


def _dual_and_gradient(mdp: MDP, Phi, w: np.ndarray, v_hat: np.ndarray, c: float, l2: float,
                       horizon: int | None, dem) -> tuple:
    """The dual g(w) of eq. 3.40 with the ridge term, its gradient ``(k,)``, and what the soft policy
    of the reward ``Phi w`` gives: ``(dual, grad, pi, mu, steps, loglik)``. ``pi`` is ``(S, A)``
    (stationary) or ``(T, S, A)`` (horizon ``T``); ``mu`` is ``(S, A)``; ``loglik`` is the mean
    log-likelihood of the demonstrations ``dem`` per trajectory (nan without trajectories)."""
    S, A = mdp.n_states, mdp.n_actions
    s_dem, a_dem, t_dem, n_traj = dem
    R = np.asarray(Phi @ w).reshape(S, A)
    if mdp.is_episodic:
        R[mdp.terminal] = 0.0
    if horizon is None:
        pi, V, log_pi = _soft_policy_iteration(mdp, R, tol=1e-10, max_iter=200)
        from safeopt.mdp.occupancy import occupancy

        mu = occupancy(mdp, pi)
        steps = float(mu.sum()) if mdp.is_episodic else 1.0 / (1.0 - mdp.gamma)
        loglik = float(log_pi[s_dem, a_dem].sum() / n_traj) if n_traj else float("nan")
    else:
        pi, V = finite_horizon_soft_policy(mdp, R, horizon)
        mu, steps = _forward_counts(mdp, pi)
        with np.errstate(divide="ignore"):
            loglik = float(np.log(pi[t_dem, s_dem, a_dem]).sum() / n_traj) if n_traj else float("nan")
    dual = float(w @ v_hat - c * mdp.d0 @ V - 0.5 * l2 * w @ w)
    grad = v_hat - np.asarray(Phi.T @ mu.ravel()).ravel() - l2 * w
    return dual, grad, pi, mu, steps, loglik
