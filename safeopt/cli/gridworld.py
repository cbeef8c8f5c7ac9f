"""``safeopt gridworld``: the safety experiment of thesis section 4.3, reproduced and extended.

On N x N slippery gridworlds (slip 0.3, forbidden top-right cell plus interior cells from 10 x 10 on,
terminal bottom-right) with a seeded random ground-truth reward: the expert (value iteration),
demonstrations from random safe start states, the l1 imitation policy, the unsafe sets of eq. 4.11 in
both readings, pi_safe for the artificial reward of eq. 4.13, the switching policy of eq. 4.12 (and the
certified variant that switches only where the one-step improvement condition holds), and the
safety-constrained imitation LP. Every policy gets its exact failure probability, value and episode
length. Writes gridworld_safety.csv, gridworld_safety.md and, per grid, the figures
gridworld_NxN_rewards.png (thesis fig. 6), _policies.png (fig. 7), _values.png (fig. 8) and
_failure.png, and the run manifest run.json, into --out (a folder that holds files is replaced only
with --force).
"""

from __future__ import annotations

import argparse

from safeopt.cli.args import (
    add_output_options,
    finite_float,
    nonnegative_int,
    open_probability,
    positive_float,
    positive_int,
    probability,
)
from safeopt.cli.text import plain


def register(sub) -> None:
    p = sub.add_parser("gridworld", help="the gridworld safety experiment (thesis 4.3): unsafe sets, "
                       "switching policy, safe imitation LP, exact failure probabilities",
                       description=plain(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=positive_int, nargs="+", default=[5, 10, 20], metavar="N",
                   help="grid sizes N, each an N x N grid (default: 5 10 20)")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the reward and the demonstrations (default: 0)")
    p.add_argument("--slip", type=probability, default=0.3, help="slip probability (default: 0.3)")
    p.add_argument("--delta", type=open_probability, default=0.05, help="delta_safety, in (0, 1) (default: 0.05)")
    p.add_argument("--alpha", type=finite_float, default=None, help="alpha of eq. 4.13 (default: safeopt's, 100)")
    p.add_argument("--z", type=positive_float, default=1.0, help="z of eq. 4.13, > 0 (default: 1)")
    p.add_argument("--features", choices=["identity", "coordinates"], default="identity",
                   help="features of the l1 imitation LP (default: identity, i.e. distribution matching)")
    p.add_argument("--n-demos", type=positive_int, default=None, help="demonstrations per grid (default: 2 N^2)")
    add_output_options(p, "results/gridworld")
    p.set_defaults(func=run)


def config(args):
    """The :class:`~safeopt.experiments.gridworld_safety.GridworldConfig` of the parsed arguments."""
    from safeopt.experiments.gridworld_safety import GridworldConfig

    return GridworldConfig(sizes=tuple(args.sizes), seed=args.seed, slip=args.slip, delta=args.delta,
                           alpha=args.alpha, z=args.z, features=args.features, n_demos=args.n_demos)


def run(args) -> int:
    from safeopt.cli.output import run_command, say
    from safeopt.experiments import gridworld_safety

    cfg = config(args)
    return run_command(args, "gridworld", lambda folder: gridworld_safety.run(cfg, log=say))
