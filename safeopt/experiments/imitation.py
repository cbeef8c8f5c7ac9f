"""The imitation experiment (``safeopt imitate``): every imitation method on the gridworld, or on a user's
own MDP and demonstrations (pure: builds, solves, measures; no files written).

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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from safeopt.envs import GridWorld
from safeopt.errors import DataError, ModelError
from safeopt.experiments.report import Figure, Report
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
from safeopt.tables import markdown_table

__all__ = ["METHODS", "COLUMNS", "ImitationConfig", "imitation_table", "imitation_on_data", "method_runners",
           "load_user_data", "run"]

#: Value errors below this are drawn at it on the log axis (an exact copy of the expert has error 0).
_FLOOR = 1e-4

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


@dataclass(frozen=True)
class ImitationConfig:
    """``n_demos``: numbers of demonstrations; ``size``: grid size ``N`` (``N x N``); ``seed``: seed of the
    reward, the features and the demonstrations; ``backend``: LP backend; ``methods``: a subset of
    :data:`METHODS` (None: all); ``mdp`` and ``demos``: the user's own MDP and demonstrations (files of
    :func:`safeopt.persistence.save`, both or neither; ``n_demos`` and ``size`` do not apply then);
    ``quick``: at most 100 demonstrations."""

    n_demos: Sequence[int] = (10, 100, 1000)
    size: int = 5
    seed: int = 0
    backend: str = "auto"
    methods: Sequence[str] | None = None
    mdp: Path | None = None
    demos: Path | None = None
    quick: bool = False

    def __post_init__(self):
        if not self.n_demos or any(int(n) != n or n < 1 for n in self.n_demos):
            raise ModelError(f"n_demos must be whole numbers >= 1, got {list(self.n_demos)}")
        if int(self.size) != self.size or self.size < 1:
            raise ModelError(f"size must be a whole number >= 1, got {self.size}")
        if (self.mdp is None) != (self.demos is None):
            raise DataError("--mdp and --demos go together: pass both files (saved with safeopt.persistence.save).")
        _check_methods(self.methods or METHODS)

    @property
    def demo_counts(self) -> tuple[int, ...]:
        """The numbers of demonstrations that run: those up to 100 when ``quick``."""
        counts = tuple(int(n) for n in self.n_demos)
        if not self.quick:
            return counts
        return tuple(n for n in counts if n <= 100) or counts[:1]


def load_user_data(config: ImitationConfig):
    """``(mdp, demonstrations, label)`` read from ``config.mdp`` and ``config.demos``, or None."""
    if config.mdp is None:
        return None
    from safeopt.persistence import load_demonstrations, load_mdp

    mdp = load_mdp(config.mdp)
    demos = load_demonstrations(config.demos, mdp)
    return mdp, demos, f"MDP {Path(config.mdp).name} ({mdp.n_states} states, {len(demos)} demonstrations)"


def run(config: ImitationConfig, *, data=None, log: Callable[[str], None] | None = None) -> Report:
    """Run every method; the report holds ``imitation.csv``, ``imitation.md``, ``imitation_value_error.png``
    and ``imitation_comparison.png``. ``data``: :func:`load_user_data`'s result if already read (read
    here from the config's files otherwise); ``log``: if given, gets a line before each method runs on
    the gridworld."""
    methods = config.methods or METHODS
    data = data if data is not None else load_user_data(config)
    if data is None:
        rows, context = imitation_table(config.demo_counts, size=config.size, seed=config.seed,
                                        backend=config.backend, methods=methods, progress=log)
        label = f"{config.size}x{config.size} gridworld"
        who = "expert value"
    else:
        mdp, demos, label = data
        rows, context = imitation_on_data(mdp, demos, seed=config.seed, backend=config.backend, methods=methods)
        who = "demonstrations' empirical value"
    table = markdown_table(rows, COLUMNS)
    md = (f"# Imitation on the {label}\n\n"
          f"Expert value J = d0 . V = {context['J_expert']:.6f}. value_error = |J(pi) - J(expert)| by exact "
          "policy evaluation; occupancy_l1 = ||mu_pi - mu_expert||_1; episode_length from d0; certificate = "
          "largest scaled duality gap of the method's LPs/QP/conic programs, recomputed by safeopt (MaxEnt: final "
          "||grad||_inf).\n\n" + table + "\n")
    return Report(tables={"imitation.csv": pd.DataFrame(rows, columns=list(COLUMNS))},
                  texts={"imitation.md": md},
                  figures={"imitation_value_error.png": Figure(lambda: value_error_figure(rows, label)),
                           "imitation_comparison.png": Figure(lambda: comparison_figure(rows, label))},
                  printed=f"{who} J = {context['J_expert']:.6f}\n{table}", na_rep="nan")


def value_error_figure(rows: Sequence[dict], label: str):
    """Value error against the number of demonstrations, one line per method (log-log)."""
    from safeopt.plots.grid import new_figure

    fig, axes = new_figure(1, size=6.0)
    ax = axes[0]
    for m in dict.fromkeys(r["method"] for r in rows):
        pts = sorted((r["n_demos"], r["value_error"]) for r in rows if r["method"] == m)
        ax.plot([p[0] for p in pts], [max(p[1], _FLOOR) for p in pts], marker="o", label=m)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("number of demonstrations")
    ax.set_ylabel(f"|J(pi) - J(expert)|  (values below {_FLOOR:g} drawn at {_FLOOR:g})")
    ax.set_title(f"value error vs demonstrations ({label})")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    return fig


def comparison_figure(rows: Sequence[dict], label: str):
    """Four panels against the number of demonstrations: value error, occupancy l1, seconds, certificate."""
    from safeopt.plots.grid import new_figure

    panels = (("value_error", "|J(pi) - J(expert)|"), ("occupancy_l1", "||mu_pi - mu_expert||_1"),
              ("seconds", "wall time (s)"), ("certificate", "certificate (gap / ||grad||_inf)"))
    fig, axes = new_figure(len(panels), size=4.5)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    for ax, (col, ylabel) in zip(axes, panels):
        for m in methods:
            pts = sorted((r["n_demos"], r[col]) for r in rows if r["method"] == m and r[col] == r[col])
            if pts:
                ax.plot([p[0] for p in pts], [max(p[1], 1e-16) for p in pts], marker="o", label=m)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("number of demonstrations")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.subplots_adjust(wspace=0.35)
    fig.suptitle(f"imitation methods on the {label} (values below 1e-16 drawn at 1e-16)")
    return fig
