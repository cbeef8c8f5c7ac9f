"""Linear Programming Apprenticeship Learning, LPAL (thesis Algorithm 3, eq. 3.24; Syed & Schapire 2008).

The features are basis *rewards* and the unknown reward a convex combination of them (eq. 3.22 with
``w >= 0``, ``sum w = 1``). LPAL finds the occupancy measure that beats the expert's empirical basis
values ``v_hat_i = sum_{s,a} phi_i(s, a) mu_hat(s, a)`` (eq. 3.23) by the largest uniform margin:

    max_{beta, mu}  beta   s.t.   beta <= sum_{s,a} phi_i(s, a) mu(s, a) - v_hat_i  (i = 1..k),   mu in K

so ``J_w(pi) >= J_w(expert) + beta`` for every convex combination ``w``. The flow polytope ``K`` is that
of :mod:`safeopt.mdp.occupancy` (discounted, eq. 3.11 normalised, or SSP). Costs enter as negative
features (for example :func:`~safeopt.imitation.features.state_features` with ``sign=-1``): in an SSP,
positive features reward long episodes, and the LP is unbounded when an improper policy exists.

Ties among optimal ``mu`` are resolved as in :func:`safeopt.imitation.l1.imitate_l1` (``tie_break``).
LPAL's max-min optimum binds only a few features, so even at the minimal episode length several
policies may remain (the episode length is then solver-independent, the value nearly so).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from safeopt.errors import ModelError
from safeopt.imitation.empirical import demonstration_occupancy
from safeopt.imitation.features import feature_matrix
from safeopt.imitation.occupancy_lp import (
    certified_solve,
    check_tolerances,
    default_tie_break,
    extract_policy,
    face_slack,
    optimal_face,
    scaled_flow,
    solve_on_face,
)
from safeopt.imitation.results import LPALResult
from safeopt.mdp.model import MDP
from safeopt.solvers import DEFAULT_TOL, LinearProgram

__all__ = ["lpal", "demonstration_occupancy"]

_HINT = (
    "If unbounded, some policy collects unbounded feature counts (an SSP with an improper "
    "policy and features >= 0 somewhere): use cost features (state_features(mdp, sign=-1)) or check "
    "safeopt.mdp.properness.check_every_policy_proper."
)



def lpal(
    mdp: MDP,
    demos,
    phi,
    *,
    tie_break: str | None = None,
    backend: str = "auto",
    tol: float = DEFAULT_TOL,
    face_tol: float = 1e-6,
    tie_tol: float = 1e-4,
    **options,
) -> LPALResult:
    """LPAL (Algorithm 3): the occupancy measure with the largest margin ``beta`` over the expert.

    Parameters
    ----------
    demos:
        Expert trajectories, or their empirical occupancy ``mu_hat`` ``(S, A)``.
    phi:
        Reward basis features ``(S, A, k)`` or ``(S*A, k)``.
    tie_break, backend, tol, face_tol, tie_tol, options:
        As for :func:`safeopt.imitation.l1.imitate_l1`.

    Returns
    -------
    LPALResult
        ``beta`` (= ``objective`` = ``bound``), ``margins`` of the extracted policy per feature,
        ``v_hat``, the certificates, the policy and its occupancy.

    Raises
    ------
    InfeasibleError
        Empty flow polytope, or an unbounded margin (message says what to change).
    """
    t0 = time.perf_counter()
    tol, face_tol, tie_tol = check_tolerances(tol, face_tol, tie_tol)
    mu_hat = demonstration_occupancy(mdp, demos)
    Phi = feature_matrix(mdp, phi)
    tie_break = default_tie_break(mdp, tie_break)
    fl = scaled_flow(mdp)
    n, k, m = fl.n, Phi.shape[1], fl.A_eq.shape[0]
    PhiT = Phi[fl.pairs].T.tocsr()
    mh = mu_hat.ravel()[fl.pairs] * fl.scale
    v_hat_s = PhiT @ mh
    ones = sp.csr_matrix(np.ones((k, 1)))
    A_ub = sp.hstack([-PhiT, ones], format="csr")
    A_eq = sp.hstack([fl.A_eq, sp.csr_matrix((m, 1))], format="csr")
    lb = np.concatenate([np.zeros(n), [-np.inf]])
    cost = np.concatenate([np.zeros(n), [-1.0]])
    lp1 = LinearProgram(cost, A_eq=A_eq, b_eq=fl.b_eq, A_ub=A_ub, b_ub=-v_hat_s, lb=lb)
    first = certified_solve(lp1, backend=backend, tol=tol, what="lpal", hint=_HINT, mdp=mdp, **options)
    beta_s = -first.objective
    sols = [first]
    x = first.x[:n]
    if tie_break != "none":
        fixed, x_fixed, tight = optimal_face(lp1, first)
        kw = dict(tight=tight, slack=face_slack(first.objective, v_hat_s, face_tol), backend=backend,
                  tol=tie_tol,
                  what="lpal (tie-break)", hint=_HINT)
        if tie_break == "shortest":
            c2 = np.concatenate([np.ones(n), [0.0]])
            z, sol2 = solve_on_face(lp1, first.objective, fixed, x_fixed, c2, **kw, **options)
            x = z[:n]
        else:  # closest: mu = mu_hat + u - v, 0 <= v <= mu_hat on its support
            x, sol2 = _closest_on_face(lp1, first, fl, PhiT, mh, fixed, kw, options)
        sols.append(sol2)
    mu = fl.to_full(x)
    pi, ev, extraction_error = extract_policy(mdp, mu)
    v_hat = v_hat_s / fl.scale
    margins = np.asarray(Phi.T @ ev.mu.ravel()).ravel() - v_hat
    beta = beta_s / fl.scale
    if not np.isfinite(beta):
        raise ModelError("LPAL returned a non-finite margin; check the features for huge values.")
    return LPALResult(
        method="lpal",
        mu=mu,
        policy=pi,
        objective=float(beta),
        certificate=sols[-1].certificate,
        bound=float(beta),
        episode_length=ev.episode_length,
        wall_time=time.perf_counter() - t0,
        beta=float(beta),
        margins=margins,
        v_hat=v_hat,
        tie_break=tie_break,
        extraction_error=extraction_error,
        certificates=tuple(s.certificate for s in sols),
        scale=float(fl.scale),
    )


def _closest_on_face(lp1, first, fl, PhiT, mh, fixed, kw, options):
    """LPAL's "closest" tie-break: on the optimal face, the occupancy nearest (l1) to ``mu_hat``.

    Writes mu = mu_hat + u - v with u >= 0 and 0 <= v <= mu_hat on mu_hat's support, keeps the margin
    columns of ``lp1`` (so the face is the first LP's), and minimises sum(u) + sum(v) on it. Returns
    the scaled occupancy ``(n,)`` over the flow's pairs and the face LP's solution."""
    n, k, m = fl.n, PhiT.shape[0], fl.A_eq.shape[0]
    ones = sp.csr_matrix(np.ones((k, 1)))
    supp = np.flatnonzero(mh > 0)
    ns = supp.size
    A2_eq = sp.hstack([fl.A_eq, -fl.A_eq[:, supp], sp.csr_matrix((m, 1))], format="csr")
    A2_ub = sp.hstack([-PhiT, PhiT[:, supp], ones], format="csr")
    ub = np.concatenate([np.full(n, np.inf), mh[supp], [np.inf]])
    lb2 = np.concatenate([np.zeros(n + ns), [-np.inf]])
    lp2 = LinearProgram(np.concatenate([np.zeros(n + ns), [-1.0]]), A_eq=A2_eq,
                        b_eq=fl.b_eq - fl.A_eq @ mh, A_ub=A2_ub, b_ub=np.zeros(k), lb=lb2, ub=ub)
    mu_zero = fixed[:n]
    fixed2 = np.concatenate([mu_zero, mu_zero[supp], [False]])
    x_fixed2 = np.zeros(n + ns + 1)
    x_fixed2[n : n + ns][mu_zero[supp]] = mh[supp][mu_zero[supp]]
    c2 = np.concatenate([np.ones(n + ns), [0.0]])
    z, sol2 = solve_on_face(lp2, first.objective, fixed2, x_fixed2, c2, **kw, **options)
    x = mh + z[:n]
    x[supp] -= z[n : n + ns]
    return x, sol2
