"""Tabular GAIL solved exactly, as one exponential-cone program over the flow polytope (eq. 3.49).

GAIL's saddle point (eq. 3.50) over a tabular discriminator has the closed-form inner maximiser
``D* = mu / (mu + mu_hat)`` (eq. 3.47), which turns the game into (eqs. 3.48-3.49)::

    minimise  D_JS(mu || mu_hat) - lam H(mu)   over mu in K (the flow polytope),

``D_JS`` the Jensen-Shannon divergence of nonnegative measures and ``H`` the causal entropy in occupancy
form (:mod:`safeopt.imitation.causal_entropy`). ``D_JS`` is convex and ``H`` concave, so the program is
convex: one solve replaces the adversarial training loop, and its answer carries a certificate.

Stationarity in ``mu(s, a)`` reads ``lam log pi(a|s) = -(1/2) log(2 D*(s, a)) + gamma P V - V(s)`` with
``V`` the duals of the flow rows: ``policy`` is the soft-optimal policy of the reward
``R = -log(2 D*) / (2 lam)`` (checked by soft value iteration in the tests), an AIRL-like reward
(eq. 3.52).

Variables ``x = [mu (n), t (n), r (n1), u (n1)]`` with ``n1`` the pairs where ``mu_hat > 0``; objective
``min 1/2 sum r + 1/2 sum mu_hat u + (log 2 / 2) sum_{mu_hat = 0} mu - lam sum t`` (plus the constant
``1/2 sum mu_hat log mu_hat``); cones: zero rows for the flow constraints, one entropy cone
``(t_j, mu_j, rho_s(j))`` per pair (when ``lam > 0``; otherwise ``mu >= 0`` rows), and per pair with
``mu_hat > 0`` the cones ``(-r_j, mu_j, m_j)`` and ``(-u_j, 1, m_j)``, ``m_j = (mu_j + mu_hat_j) / 2``.
``(d0, mu_hat)`` are multiplied by ``scale = 1 / max(b_eq)``: the objective is positively homogeneous
in ``(mu, mu_hat)``, so ``mu`` scales and the duals do not.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import scipy.sparse as sp

from safeopt.errors import ModelError
from safeopt.imitation.causal_entropy import (
    GAILResult,
    causal_entropy,
    entropy_cone_rows,
    js_divergence,
    occupancy_target,
    policy_residual,
)
from safeopt.imitation.occupancy_lp import extract_policy, scaled_flow
from safeopt.mdp.model import MDP
from safeopt.solvers.conic import DISCOUNTED_HINT, ConicProgram, solve_conic

__all__ = ["gail_tabular"]


def _sel(rows: np.ndarray, cols: np.ndarray, vals, shape) -> sp.csr_matrix:
    return sp.csr_matrix((np.broadcast_to(vals, rows.shape).astype(float), (rows, cols)), shape=shape)


def _program(fl, mh: np.ndarray, lam: float) -> ConicProgram:
    """The scaled conic program of the module docstring; ``mh`` is the scaled ``mu_hat`` on ``fl``'s pairs."""
    n = fl.n
    supp = np.flatnonzero(mh > 0)
    off = np.flatnonzero(mh <= 0)
    n1 = supp.size
    n_t = n if lam > 0 else 0
    t0, r0, u0 = n, n + n_t, n + n_t + n1
    n_cols = u0 + n1
    m = fl.A_eq.shape[0]
    blocks = [sp.hstack([fl.A_eq, sp.csr_matrix((m, n_cols - n))])]
    b = [fl.b_eq]
    n_nonneg = 0
    if lam == 0 and off.size:  # mu >= 0 where no cone implies it
        blocks.append(_sel(np.arange(off.size), off, -1.0, (off.size, n_cols)))
        b.append(np.zeros(off.size))
        n_nonneg = off.size
    if lam > 0:
        blocks.append(entropy_cone_rows(fl, 0, t0, n_cols))
        b.append(np.zeros(3 * n))
    i = np.arange(n1)
    # (-r_j, mu_j, m_j): s = b - A x, so rows are +r, -mu, -mu/2 with b = (0, 0, mu_hat/2)
    js1 = (_sel(3 * i, r0 + i, 1.0, (3 * n1, n_cols)) + _sel(3 * i + 1, supp, -1.0, (3 * n1, n_cols))
           + _sel(3 * i + 2, supp, -0.5, (3 * n1, n_cols)))
    # (-u_j, 1, m_j): rows +u, 0, -mu/2 with b = (0, 1, mu_hat/2)
    js2 = _sel(3 * i, u0 + i, 1.0, (3 * n1, n_cols)) + _sel(3 * i + 2, supp, -0.5, (3 * n1, n_cols))
    half = 0.5 * mh[supp]
    b1 = np.column_stack([np.zeros(n1), np.zeros(n1), half]).ravel()
    b2 = np.column_stack([np.zeros(n1), np.ones(n1), half]).ravel()
    blocks += [js1, js2]
    b += [b1, b2]
    c = np.zeros(n_cols)
    c[off] = 0.5 * np.log(2.0)
    c[t0:t0 + n_t] = -lam
    c[r0:r0 + n1] = 0.5
    c[u0:u0 + n1] = 0.5 * mh[supp]
    return ConicProgram(c=c, A=sp.vstack(blocks, format="csc"), b=np.concatenate(b), n_zero=m,
                        n_nonneg=n_nonneg, n_exp=(n if lam > 0 else 0) + 2 * n1)


def _reward(mdp: MDP, mu: np.ndarray, mu_hat: np.ndarray, lam: float):
    """``(D*, reward)``: the discriminator of eq. 3.47 and ``-log(2 D*) / (2 lam)`` (``None`` if ``lam = 0``)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        D = mu / (mu + mu_hat)
        reward = -np.log(2.0 * D) / (2.0 * lam) if lam > 0 else None
    if reward is not None:
        reward = np.where(np.isfinite(reward), reward, 0.0)
        if mdp.is_episodic:
            reward[mdp.terminal] = 0.0
    return D, reward


def gail_tabular(mdp: MDP, data, *, lam: float = 0.01, tol: float = 1e-7, max_iter: int = 200) -> GAILResult:
    """Tabular GAIL, ``min_{mu in K} D_JS(mu || mu_hat) - lam H(mu)`` (eq. 3.49), as one certified program.

    Parameters
    ----------
    data:
        Demonstrations (a sequence of :class:`~safeopt.imitation.trajectories.Trajectory`; ``mu_hat`` is
        their empirical occupancy, eq. 3.15) or an ``(S, A)`` occupancy ``mu_hat``.
    lam:
        Weight ``>= 0`` of the causal entropy. ``lam = 0`` is the JS projection of ``mu_hat`` onto the flow
        polytope (no entropy cones; ``reward`` is then ``None``).
    tol:
        Acceptance tolerance of the conic certificate (scaled residuals and relative gap).

    Returns
    -------
    GAILResult
        ``policy`` (eq. 3.13 from ``mu``), ``mu``, ``js``, ``entropy``, ``objective = js - lam entropy``,
        the discriminator ``D*``, the reward and the certificate.

    Raises
    ------
    ModelError
        On a negative or non-finite ``lam``, or a bad ``mu_hat`` / demonstrations (``DataError``).
    InfeasibleError
        The program is unbounded: in an SSP, ``lam log A > (log 2) / 2`` can make endless episodes ever
        better (measured: ``lam = 1`` on 10 x 10 and 20 x 20 grids). Such a ``lam`` also warns.
    SolverError
        No certified optimum after the re-solves of :func:`~safeopt.solvers.conic.solve_conic`.
    """
    t_start = time.perf_counter()
    try:
        lam = float(lam)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"lam must be a number >= 0; got {lam!r}.") from exc
    if not (np.isfinite(lam) and lam >= 0):
        raise ModelError(f"lam must be a finite number >= 0 (the weight of the causal entropy); got {lam}.")
    mu_hat, _ = occupancy_target(mdp, data)
    if not np.any(mu_hat > 0):
        raise ModelError("mu_hat is zero everywhere: there is nothing to imitate (give demonstrations).")
    fl = scaled_flow(mdp)
    mh = fl.flow.from_full(mu_hat) * fl.scale
    prog = _program(fl, mh, lam)
    bound = np.log(2.0) / (2.0 * np.log(mdp.n_actions)) if mdp.n_actions > 1 else np.inf
    if mdp.is_episodic and lam >= bound:
        warnings.warn(
            f"lam = {lam:g} >= log 2 / (2 log A) = {bound:.3g}: in an SSP the entropy bonus then outgrows the JS "
            "cost per step, and the optimum favours very long (or endless) episodes (measured on a 4 x 4 grid: "
            "lam = 0.3 gave 1.6e5 expected steps against 5 demonstrated).", UserWarning, stacklevel=2)
    # K is not empty (it holds every proper policy's occupancy), so a verdict means unbounded
    sol = solve_conic(prog, tol=tol, max_iter=max_iter, what="the tabular GAIL program",
                      hint="" if mdp.is_episodic else DISCOUNTED_HINT, check_name="policy_residual",
                      verdict_hint=" In an SSP the entropy bonus lam log A per step can outgrow the JS cost "
                      f"(log 2) / 2 per step, so never-ending episodes win: use lam < log 2 / (2 log A) = {bound:.3g} "
                      "(or a discounted MDP).",
                      check=None if lam == 0 else
                      lambda x, z: policy_residual(mdp, fl.to_full(x[:fl.n]), _reward(mdp, fl.to_full(x[:fl.n]),
                                                                                      mu_hat, lam)[1]))
    mu = fl.to_full(sol.x[:fl.n])
    V = np.zeros(mdp.n_states)
    V[fl.flow.states] = sol.z[:fl.A_eq.shape[0]]
    D, reward = _reward(mdp, mu, mu_hat, lam)
    pi, ev, extraction_error = extract_policy(mdp, mu)
    js, H = js_divergence(mu, mu_hat), causal_entropy(mu)
    return GAILResult(
        method="gail_tabular", mu=mu, policy=pi, objective=js - lam * H, certificate=sol.certificate,
        bound=None, episode_length=ev.episode_length, wall_time=time.perf_counter() - t_start, lam=lam,
        js=js, entropy=H, discriminator=D, reward=reward, V=V, extraction_error=extraction_error,
        certificates=(sol.certificate,), scale=fl.scale, resolves=sol.resolves,
        policy_residual=float(sol.extra.get("policy_residual", 0.0)),
    )
