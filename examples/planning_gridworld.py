"""Plan on the thesis's 5x5 gridworld by every method and compare their certificates.

    python examples/planning_gridworld.py [--size N] [--out DIR]

Writes ``planning.md`` (the table below) and ``planning.png`` (reward, optimal value, optimal policy)
into ``--out`` (default: ``safeopt-examples/planning`` in the system's temporary folder, never the
checkout).
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from safeopt.envs import GridWorld
from safeopt.files import write_text_atomic
from safeopt.mdp import policy_iteration, solve_dual_lp, solve_primal_lp, value_iteration
from safeopt.plots.grid import draw_policy, draw_values, new_figure, save_figure

DEFAULT_OUT = Path(tempfile.gettempdir()) / "safeopt-examples" / "planning"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=5, help="grid size N (N x N, default 5)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    args = parser.parse_args(argv)

    grid = GridWorld(args.size, args.size)  # slip 0.3, forbidden top-right, terminal bottom-right
    reward = grid.random_reward(np.random.default_rng(0))  # strictly negative: a well-posed SSP
    mdp = grid.to_mdp(reward)  # gamma = 1, d0 uniform over non-terminal cells

    pi = policy_iteration(mdp)
    vi = value_iteration(mdp, tol=1e-9)
    print(f"policy iteration: {pi.iterations} improvements, certified ||V - V*|| <= {pi.bound:.1e}")
    print(f"value iteration:  {vi.iterations} backups,      certified ||V - V*|| <= {vi.bound:.1e}")
    lines = ["| LP | backend | objective | max abs(V - V_PI) | duality gap | seconds |", "|---|---|---|---|---|---|"]
    for backend in ("structured", "clarabel", "highs"):
        for solve in (solve_dual_lp, solve_primal_lp):
            print(f"{solve.__name__} on {backend} ...", flush=True)  # a progress line before each solve
            t0 = time.perf_counter()
            res = solve(mdp, backend=backend)
            seconds = time.perf_counter() - t0
            cert = res.to_dict()
            err = np.max(np.abs(res.V - pi.V))
            print(f"  objective {res.objective:+.6f}  |V - V_PI| {err:.1e}  gap {cert['gap']:.1e}  "
                  f"{seconds:.2f} s")
            lines.append(f"| {solve.__name__} | {backend} | {res.objective:+.6f} | {err:.1e} | "
                         f"{cert['gap']:.1e} | {seconds:.2f} |")
    print("wrote", write_text_atomic(args.out / "planning.md", "\n".join(lines) + "\n"))
    fig, axes = new_figure(3)
    draw_values(axes[0], grid, reward, title="ground-truth reward", cmap="magma")
    draw_values(axes[1], grid, pi.V, title="optimal value V*")
    draw_policy(axes[2], grid, pi.policy, title="optimal policy")
    print("wrote", save_figure(fig, args.out / "planning.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
