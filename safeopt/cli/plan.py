"""``safeopt plan``: solve gridworld planning problems by every method and print their certificates.

Value iteration, policy iteration, and the primal and dual LPs on every installed backend (plus the
structured policy-iteration backend) on seeded N x N gridworlds (thesis section 4.3 layout, episodic).
Writes planning.csv, planning.md, planning_gridworld.png (values and the optimal policy) and the run
manifest run.json into --out (a folder that holds files is replaced only with --force).
"""

from __future__ import annotations

import argparse

from safeopt.cli.args import add_output_options, nonnegative_int, positive_int, probability
from safeopt.cli.text import plain


def register(sub) -> None:
    p = sub.add_parser("plan", help="solve gridworld planning problems by VI, PI and both LPs on every backend",
                       description=plain(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=positive_int, nargs="+", default=[5, 10], metavar="N",
                   help="grid sizes N, each an N x N grid (default: 5 10)")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the random ground-truth reward (default: 0)")
    p.add_argument("--slip", type=probability, default=0.3, help="slip probability (default: 0.3)")
    p.add_argument("--backends", nargs="+", default=None,
                   help="LP backends (default: structured and every installed one)")
    add_output_options(p, "results/plan")
    p.set_defaults(func=run)


def config(args):
    """The :class:`~safeopt.experiments.planning.PlanningConfig` of the parsed arguments."""
    from safeopt.experiments.planning import PlanningConfig

    return PlanningConfig(sizes=tuple(args.sizes), seed=args.seed, slip=args.slip,
                          backends=tuple(args.backends) if args.backends else None)


def run(args) -> int:
    from safeopt.cli.output import run_command, say
    from safeopt.experiments import planning

    cfg = config(args)
    return run_command(args, "plan", lambda folder: planning.run(cfg, log=say))
