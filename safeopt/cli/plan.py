"""``safeopt plan``: solve gridworld planning problems by every method and print their certificates.

Value iteration, policy iteration, and the primal and dual LPs on every installed backend (plus the
structured policy-iteration backend) on seeded N x N gridworlds (thesis section 4.3 layout, episodic).
Writes ``planning.csv``, ``planning.md``, ``planning_gridworld.png`` (values and the optimal policy)
and the run manifest ``run.json`` into ``--out`` (default ``results/plan``; a folder that holds files
is replaced only with ``--force``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from safeopt.cli.args import nonnegative_int, positive_int, probability

METHOD_COLUMNS = ("grid", "method", "backend", "objective", "max_abs_dV", "policy_regret", "bound",
                  "primal_res", "dual_res", "gap", "seconds")


def register(sub) -> None:
    p = sub.add_parser("plan", help="solve gridworld planning problems by VI, PI and both LPs on every backend",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=positive_int, nargs="+", default=[5, 10], metavar="N",
                   help="grid sizes N (N x N)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the random ground-truth reward")
    p.add_argument("--slip", type=probability, default=0.3, help="slip probability (default 0.3)")
    p.add_argument("--backends", nargs="+", default=None,
                   help="LP backends (default: structured + every installed one)")
    p.add_argument("--out", type=Path, default=Path("results/plan"), help="output folder (default results/plan)")
    p.add_argument("--force", action="store_true", help="replace what --out holds with this run's results")
    p.set_defaults(func=run)


def planning_table(sizes, *, seed: int, slip: float, backends=None) -> list[dict]:
    """Rows of the planning comparison (pure: builds and solves, no I/O)."""
    import time

    import numpy as np

    from safeopt.envs import GridWorld
    from safeopt.mdp import policy_iteration, solve_dual_lp, solve_primal_lp, value_iteration
    from safeopt.solvers import available_backends

    backends = backends or ["structured", *available_backends()]
    rows = []
    for N in sizes:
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
    import numpy as np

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


def format_table(rows, columns=METHOD_COLUMNS) -> str:
    """A Markdown table of ``rows`` (dicts)."""

    def fmt(v):
        if isinstance(v, float):
            return "-" if v != v else (f"{v:.3e}" if (v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5)) else f"{v:.4f}")
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r[c]) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


def write_outputs(rows, out: Path, *, seed: int, slip: float) -> list[Path]:
    """CSV, Markdown and the 5x5 figure, written atomically."""
    import csv
    import io

    import numpy as np

    from safeopt.envs import GridWorld
    from safeopt.files import write_text_atomic
    from safeopt.mdp import policy_iteration
    from safeopt.plots.grid import draw_policy, draw_values, new_figure, save_figure

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(METHOD_COLUMNS))
    w.writeheader()
    w.writerows(rows)
    paths = [write_text_atomic(out / "planning.csv", buf.getvalue())]
    md = ("# Planning on the gridworld: every method, every backend\n\n"
          "objective = d0 . V (expected total reward from d0); max_abs_dV against policy iteration; "
          "policy_regret = d0 . (V* - V^pi) of the returned policy (exact evaluation); bound = the "
          "method's certified bound on ||V - V*|| (VI, PI); primal_res / dual_res / gap: the LP certificate "
          "recomputed by safeopt.\n\n" + format_table(rows) + "\n")
    paths.append(write_text_atomic(out / "planning.md", md))
    grid = GridWorld(5, 5, slip=slip)
    reward = grid.random_reward(np.random.default_rng(seed))
    pi = policy_iteration(grid.to_mdp(reward))
    fig, axes = new_figure(3)
    draw_values(axes[0], grid, reward, title="ground-truth reward", cmap="magma")
    draw_values(axes[1], grid, pi.V, title="optimal value V*")
    draw_policy(axes[2], grid, pi.policy, title="optimal policy")
    paths.append(save_figure(fig, out / "planning_gridworld.png"))
    return paths


def run(args) -> int:
    import sys

    from safeopt.cli.output import run_folder
    from safeopt.progress import heartbeat

    print(f"plan: {', '.join(f'{n}x{n}' for n in args.sizes)} by every method and backend", flush=True)
    with run_folder(args.out, force=args.force, command="plan", args=args, argv=getattr(args, "argv", None)) as run:
        with heartbeat("plan", stream=sys.stdout):
            rows = planning_table(args.sizes, seed=args.seed, slip=args.slip, backends=args.backends)
        print(format_table(rows))
        print("plan: writing the tables and the figure", flush=True)
        with heartbeat("plan: writing", stream=sys.stdout):
            paths = write_outputs(rows, run.path, seed=args.seed, slip=args.slip)
    for p in paths:
        print(f"wrote {run.final / p.name}")
    return 0


def reproduce_stage(out_dir: Path, *, quick: bool, previous: Path | None = None, argv=None) -> None:
    """The planning stage of ``safeopt reproduce``, into the new folder ``out_dir``."""
    sizes = [5] if quick else [5, 10, 20]
    run(argparse.Namespace(sizes=sizes, seed=0, slip=0.3, backends=None, out=out_dir, force=False, argv=argv))
