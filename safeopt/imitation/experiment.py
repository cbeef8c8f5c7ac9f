"""The gridworld imitation experiment behind ``safeopt imitate`` (pure: builds, solves, measures; no I/O).

On the ``N x N`` gridworld of thesis section 4.3 (episodic) with a seeded random ground-truth reward,
the expert is the optimal policy (policy iteration). For each number of demonstrations every method is
run on the same demonstrations, and its returned policy is evaluated EXACTLY (policy evaluation and
occupancy by sparse solves):

* ``value_error`` ``|J(pi) - J(pi_exp)|`` with ``J = d0 . V`` under the true reward, and
  ``rel_value_error`` the same divided by ``|J(pi_exp)|`` (the thesis's relative error);
* ``occupancy_l1`` ``||mu_pi - mu_exp||_1``;
* ``episode_length`` the expected number of steps from ``d0``;
* ``seconds`` the method's wall time, ``certificate`` the largest scaled duality gap of its LPs/QP or
  conic programs (exact MCE IRL: the l1 LP that sets ``eps`` and the exponential-cone program; GAIL: its
  exponential-cone program), recomputed by safeopt; for MaxEnt the final ``||grad||_inf``; ``nan`` for
  behavioural cloning, which solves no program.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence

import numpy as np

from safeopt.envs import GridWorld
from safeopt.imitation.bc_tabular import behavioral_cloning_tabular
from safeopt.imitation.empirical import empirical_occupancy
from safeopt.imitation.features import random_features, state_features
from safeopt.imitation.gail import gail_tabular
from safeopt.imitation.l1 import distribution_matching, imitate_l1
from safeopt.imitation.lpal import lpal
from safeopt.imitation.max_margin import max_margin
from safeopt.imitation.maxent import maxent_irl
from safeopt.imitation.mce_convex import mce_irl_convex
from safeopt.imitation.trajectories import sample_trajectories
from safeopt.mdp.occupancy import occupancy
from safeopt.mdp.planning import policy_evaluation, policy_iteration

__all__ = ["METHODS", "COLUMNS", "imitation_table", "imitation_on_data", "method_runners"]

#: Method names in table order.
METHODS = (
    "distribution_matching",
    "imitate_l1[state]",
    "imitate_l1[random16]",
    "lpal[state costs]",
    "max_margin[state]",
    "maxent_irl[state]",
    "mce_irl_convex[state]",
    "gail_tabular[lam=0.01]",
    "behavioral_cloning",
)

COLUMNS = ("n_demos", "method", "value_error", "rel_value_error", "occupancy_l1", "episode_length", "seconds",
           "certificate", "note")


def _certificate_gap(res) -> float:
    """The gap of a result's certificates (the largest, over its programs), or MaxEnt's ``||grad||_inf``."""
    certs = getattr(res, "certificates", None)
    if certs:
        return float(max(c.gap for c in certs))
    if res.certificate is None:
        return float("nan")
    if hasattr(res, "gradient_norm"):  # MaxEnt: a gradient method, certified by its gradient
        return float(res.gradient_norm)
    return float(res.certificate.gap)


def method_runners(mdp, *, backend: str = "auto", seed: int = 0) -> dict:
    """``{name: run(demos, mu_hat) -> result}`` for every method of :data:`METHODS` on ``mdp``.

    The features are one-hot state features and (``imitate_l1[random16]``) 16 random features drawn
    with ``seed + 1``; LPAL uses state cost features (``sign=-1``).
    """
    phi_state = state_features(mdp)
    phi_rand = random_features(np.random.default_rng(seed + 1), mdp, 16)
    return {
        "distribution_matching": lambda d, mh: distribution_matching(mdp, mh, backend=backend),
        "imitate_l1[state]": lambda d, mh: imitate_l1(mdp, mh, phi_state, backend=backend),
        "imitate_l1[random16]": lambda d, mh: imitate_l1(mdp, mh, phi_rand, backend=backend),
        "lpal[state costs]": lambda d, mh: lpal(mdp, mh, state_features(mdp, sign=-1), backend=backend),
        "max_margin[state]": lambda d, mh: max_margin(mdp, mh, phi_state, eps=1e-2, rng=np.random.default_rng(seed),
                                                      max_iter=40),
        "maxent_irl[state]": lambda d, mh: maxent_irl(mdp, d, phi_state, l2=1e-2),
        "mce_irl_convex[state]": lambda d, mh: mce_irl_convex(mdp, d, phi_state),
        "gail_tabular[lam=0.01]": lambda d, mh: gail_tabular(mdp, d, lam=0.01),
        "behavioral_cloning": lambda d, mh: behavioral_cloning_tabular(mdp, d),
    }


def _measure(mdp, runner, name: str, demos, mu_hat, J_ref: float, mu_ref) -> dict:
    """Run one method and evaluate its policy exactly against the reference value and occupancy."""
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = runner(demos, mu_hat)
    seconds = time.perf_counter() - t0
    J = float(mdp.d0 @ policy_evaluation(mdp, res.policy))
    mu = occupancy(mdp, res.policy)
    note = "; ".join(sorted({str(w.message).split(";")[0] for w in caught}))
    return {
        "method": name,
        "value_error": abs(J - J_ref),
        "rel_value_error": abs(J - J_ref) / abs(J_ref) if J_ref != 0 else float("nan"),
        "occupancy_l1": float(np.abs(mu - mu_ref).sum()),
        "episode_length": float(mu.sum()) if mdp.is_episodic else 1.0 / (1.0 - mdp.gamma),
        "seconds": seconds,
        "certificate": _certificate_gap(res),
        "note": note or "-",
    }


def _check_methods(methods) -> None:
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        from safeopt.errors import ModelError

        raise ModelError(f"unknown method(s) {unknown}; choose from {', '.join(METHODS)}.")


def imitation_on_data(mdp, demos, *, backend: str = "auto", seed: int = 0,
                      methods: Sequence[str] = METHODS) -> tuple[list[dict], dict]:
    """Every method on a user's own ``mdp`` and demonstrations ``demos``; returns ``(rows, context)``.

    With no expert policy to compare with, the reference is the demonstrations themselves: their
    empirical occupancy ``mu_hat`` (eq. 3.15) and empirical value ``J_hat = sum mu_hat * R`` (SSP: the
    mean return of the demonstrations; discounted: ``(1 - gamma)`` times the mean discounted return, the
    scaling of :mod:`safeopt.mdp.occupancy`, compared with ``(1 - gamma) d0 . V^pi``). ``value_error`` is
    ``|J(pi) - J_hat|``, ``occupancy_l1`` is ``||mu_pi - mu_hat||_1``; ``n_demos`` is the number of
    demonstrations. ``context`` holds the MDP, ``mu_hat`` and ``J_expert`` (= ``J_hat``).
    """
    from safeopt.imitation.trajectories import check_trajectories

    _check_methods(methods)
    demos = check_trajectories(mdp, demos)
    mu_hat = empirical_occupancy(mdp, demos)
    J_hat = float((mu_hat * mdp.R).sum())
    scale = 1.0 if mdp.is_episodic else 1.0 - mdp.gamma
    runners = method_runners(mdp, backend=backend, seed=seed)
    rows = []
    for name in methods:
        row = _measure(mdp, runners[name], name, demos, mu_hat, J_hat / scale, mu_hat)
        rows.append({"n_demos": len(demos), **row})
    return rows, {"mdp": mdp, "mu_hat": mu_hat, "J_expert": J_hat / scale, "grid": None}


def imitation_table(
    n_demos: Sequence[int] = (10, 100, 1000),
    *,
    size: int = 5,
    seed: int = 0,
    backend: str = "auto",
    methods: Sequence[str] = METHODS,
    progress: Callable[[str], None] | None = None,
) -> tuple[list[dict], dict]:
    """Run every method for each number of demonstrations; returns ``(rows, context)``.

    ``context`` holds the grid, the MDP, the expert policy and its value ``J_expert``. ``progress``, if
    given, is called with one line before each method runs (for example ``print``).
    """
    _check_methods(methods)
    rng = np.random.default_rng(seed)
    grid = GridWorld(size, size)
    mdp = grid.to_mdp(grid.random_reward(rng))
    expert = policy_iteration(mdp).policy
    J_exp = float(mdp.d0 @ policy_evaluation(mdp, expert))
    mu_exp = occupancy(mdp, expert)
    runners = method_runners(mdp, backend=backend, seed=seed)
    rows = []
    for n in n_demos:
        demos = sample_trajectories(mdp, expert, int(n), rng=rng)
        mu_hat = empirical_occupancy(mdp, demos)
        for name in methods:
            if progress is not None:
                progress(f"{n} demonstrations: {name} ...")
            rows.append({"n_demos": int(n), **_measure(mdp, runners[name], name, demos, mu_hat, J_exp, mu_exp)})
    return rows, {"grid": grid, "mdp": mdp, "expert": expert, "J_expert": J_exp}
