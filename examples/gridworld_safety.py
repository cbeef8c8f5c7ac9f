"""Safety on the 5x5 gridworld (thesis 4.3): unsafe set, pi_safe, switching, and the safe imitation LP.

Run from the repository root::

    python examples/gridworld_safety.py [--size 5] [--out DIR]

Writes the reward, policy and value figures into ``--out`` (default: ``safeopt-examples/gridworld`` in
the system's temporary folder, never the checkout).
"""

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from safeopt.experiments.gridworld_figures import policy_figure, reward_figure, value_figure
from safeopt.experiments.gridworld_safety import run_gridworld_experiment
from safeopt.plots.grid import save_figure
from safeopt.safety import reach_probability, safety_report

DEFAULT_OUT = Path(tempfile.gettempdir()) / "safeopt-examples" / "gridworld"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=5, help="grid size N (N x N, default 5)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    args = parser.parse_args(argv)

    print(f"building and solving the {args.size}x{args.size} safety experiment ...", flush=True)
    exp = run_gridworld_experiment(args.size, delta=0.05, rng=np.random.default_rng(0))
    F = exp.grid.forbidden_mask

    print("unsafe cells (one-step, eq. 4.11 as printed):", exp.unsafe["one-step"].states.tolist())
    print("unsafe cells (reach: Pmin >= delta):         ", exp.unsafe["reach"].states.tolist())
    pmin = reach_probability(exp.mdp, F, mode="min")
    print(f"safest achievable P(fail) from d0: {pmin.from_initial(exp.mdp.d0):.4f} (certified to {pmin.bound:.1e})")

    for row in exp.rows:
        print(f"{row.policy:32s} value {row.value_d0:8.4f}  rel. error {row.rel_value_error:.4f}  "
              f"P(fail) {row.fail_d0:.4f} (worst start {row.fail_worst:.4f})  length {row.episode_length:.2f}")

    cert = safety_report(exp.mdp, exp.policies["safe_imitation_lp"], F)
    print(f"safe_imitation_lp: exact P(fail) {cert.failure_from_d0:.4f} <= delta {exp.delta}: "
          f"{cert.failure_from_d0 <= exp.delta}")

    n = f"{args.size}x{args.size}"
    for name, draw in (("rewards", reward_figure), ("policies", policy_figure), ("values", value_figure)):
        print(f"drawing {name} ...", flush=True)
        print("wrote", save_figure(draw(exp), args.out / f"example_gridworld_{n}_{name}.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
