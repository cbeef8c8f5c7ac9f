"""The planning experiment (``safeopt plan``): every planning method on seeded gridworlds.

Value iteration, policy iteration, and the primal and dual LPs on every installed backend (plus the
structured policy-iteration backend) on ``N x N`` gridworlds (thesis section 4.3 layout, episodic)
with a seeded random ground-truth reward. Each method's value is compared with policy iteration's
(``max_abs_dV``), its returned policy is evaluated exactly (``policy_regret``) and its LP certificate is
recomputed by safeopt (``primal_res``, ``dual_res``, ``gap``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from safeopt.errors import ModelError
from safeopt.experiments.report import Figure, Report
from safeopt.tables import markdown_table

__all__ = ["METHOD_COLUMNS", "PlanningConfig", "planning_table", "run"]

#: Columns of ``planning.csv`` and ``planning.md``.
METHOD_COLUMNS = ("grid", "method", "backend", "objective", "max_abs_dV", "policy_regret", "bound",
                  "primal_res", "dual_res", "gap", "seconds")

_LEGEND = ("objective = d0 . V (expected total reward from d0); max_abs_dV against policy iteration; "
           "policy_regret = d0 . (V* - V^pi) of the returned policy (exact evaluation); bound = the "
           "method's certified bound on ||V - V*|| (VI, PI); primal_res / dual_res / gap: the LP certificate "
           "recomputed by safeopt.")


@dataclass(frozen=True)
class PlanningConfig:
    """``sizes``: grid sizes ``N`` (``N x N``); ``seed``: seed of the random ground-truth reward;
    ``slip``: slip probability in [0, 1]; ``backends``: LP backends (None: structured + every installed
    one); ``quick``: the 5 x 5 grid alone."""

    sizes: Sequence[int] = (5, 10)
    seed: int = 0
    slip: float = 0.3
    backends: Sequence[str] | None = None
    quick: bool = False

    def __post_init__(self):
        if not self.sizes or any(int(n) != n or n < 1 for n in self.sizes):
            raise ModelError(f"sizes must be whole numbers >= 1, got {list(self.sizes)}")
        if not 0.0 <= self.slip <= 1.0:
            raise ModelError(f"slip must be a probability in [0, 1], got {self.slip}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ModelError(f"seed must be a whole number >= 0, got {self.seed}")

    @property
    def grid_sizes(self) -> tuple[int, ...]:
        """The sizes that run: ``(5,)`` when ``quick``, else ``sizes``."""
        return (5,) if self.quick else tuple(int(n) for n in self.sizes)


def planning_table(sizes, *, seed: int, slip: float, backends=None,
                   log: Callable[[str], None] | None = None) -> list[dict]:
    """Rows of the planning comparison, one per (grid, method, backend), with :data:`METHOD_COLUMNS`;
    ``log``, if given, gets a line before each grid is solved."""
    from safeopt.envs import GridWorld
    from safeopt.mdp import policy_iteration, solve_dual_lp, solve_primal_lp, value_iteration
    from safeopt.solvers import available_backends

    backends = backends or ["structured", *available_backends()]
    rows = []
    for N in sizes:
        if log is not None:
            log(f"{N}x{N}: policy iteration, value iteration, both LPs on {len(backends)} backends")
        grid = GridWorld(N, N, slip=slip)
        mdp = grid.to_mdp(grid.random_reward(np.random.default_rng(seed)))
        t0 = time.perf_counter()
        pi = policy_iteration(mdp)
        t_pi = time.perf_counter() - t0
        V_star = pi.V
        ctx = (N, mdp, V_star)
        rows.append(_row(ctx, "policy_iteration", "-", V_star, pi.policy, t_pi, pi.bound))
        t0 = time.perf_counter()
        vi = value_iteration(mdp, tol=1e-8)
        rows.append(_row(ctx, "value_iteration", "-", vi.V, vi.policy, time.perf_counter() - t0, vi.bound))
        for backend in backends:
            for name, solve in (("dual_lp", solve_dual_lp), ("primal_lp", solve_primal_lp)):
                t0 = time.perf_counter()
                res = solve(mdp, backend=backend)
                rows.append(_row(ctx, name, backend, res.V, res.policy, time.perf_counter() - t0, sol=res.solution))
    return rows


def _row(ctx, method, backend, V, policy, seconds, bound=float("nan"), sol=None) -> dict:
    from safeopt.mdp import policy_evaluation

    N, mdp, V_star = ctx
    regret = float(mdp.d0 @ V_star) - float(mdp.d0 @ policy_evaluation(mdp, policy))
    return {
        "grid": f"{N}x{N}", "method": method, "backend": backend, "objective": float(mdp.d0 @ V),
        "max_abs_dV": float(np.max(np.abs(V - V_star))), "policy_regret": regret, "bound": bound,
        "primal_res": sol.primal_residual if sol else float("nan"),
        "dual_res": sol.dual_residual if sol else float("nan"),
        "gap": sol.duality_gap if sol else float("nan"), "seconds": seconds,
    }


def _gridworld_figure(seed: int, slip: float):
    """The 5 x 5 grid's reward, optimal value and optimal policy, one panel each."""
    from safeopt.envs import GridWorld
    from safeopt.mdp import policy_iteration
    from safeopt.plots.grid import draw_policy, draw_values, new_figure

    grid = GridWorld(5, 5, slip=slip)
    reward = grid.random_reward(np.random.default_rng(seed))
    pi = policy_iteration(grid.to_mdp(reward))
    fig, axes = new_figure(3)
    draw_values(axes[0], grid, reward, title="ground-truth reward", cmap="magma")
    draw_values(axes[1], grid, pi.V, title="optimal value V*")
    draw_policy(axes[2], grid, pi.policy, title="optimal policy")
    return fig


def run(config: PlanningConfig, *, log: Callable[[str], None] | None = None) -> Report:
    """Solve every grid by every method; the report holds ``planning.csv``, ``planning.md`` and
    ``planning_gridworld.png`` (the 5 x 5 grid's reward, value and policy). ``log``: progress lines."""
    rows = planning_table(config.grid_sizes, seed=config.seed, slip=config.slip, backends=config.backends, log=log)
    table = markdown_table(rows, METHOD_COLUMNS)
    md = f"# Planning on the gridworld: every method, every backend\n\n{_LEGEND}\n\n{table}\n"
    return Report(tables={"planning.csv": pd.DataFrame(rows, columns=list(METHOD_COLUMNS))},
                  texts={"planning.md": md},
                  figures={"planning_gridworld.png": Figure(lambda: _gridworld_figure(config.seed, config.slip))},
                  printed=table, na_rep="nan")
