"""``safeopt imitate``: every imitation method on the gridworld with 10, 100 and 1000 demonstrations.

On the N x N gridworld (thesis section 4.3, episodic) with a seeded random ground-truth reward, the
optimal expert's demonstrations are imitated by distribution matching, the l1 minimax LP (one-hot state
and 16 random features), LPAL, max-margin, MaxEnt IRL (L-BFGS), exact max-causal-entropy IRL and tabular
GAIL (certified exponential-cone programs) and tabular behavioural cloning. Each returned policy is
evaluated exactly. Prints a table (value error vs the expert, occupancy l1 error, episode length, solve
time, certificate gap) and writes imitation.csv, imitation.md, imitation_value_error.png (value error
against the number of demonstrations, one line per method), imitation_comparison.png (value error,
occupancy error, time and certificate gap, one panel each) and the run manifest run.json into --out (a
folder that holds files is replaced only with --force).

With --mdp FILE --demos FILE the same comparison runs on your own MDP and demonstrations instead
(files written by safeopt.persistence.save; the demonstrations must fit the MDP). There is no expert
policy then: each method is compared with the demonstrations themselves (value error against their
empirical value sum mu_hat * R, occupancy error against their empirical occupancy mu_hat), and
--n-demos and --size do not apply.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from safeopt.cli.args import add_output_options, nonnegative_int, positive_int
from safeopt.cli.text import plain


def register(sub) -> None:
    p = sub.add_parser("imitate", help="compare the imitation methods on the gridworld (10/100/1000 demos)",
                       description=plain(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n-demos", type=positive_int, nargs="+", default=[10, 100, 1000], metavar="N",
                   help="numbers of demonstrations (default: 10 100 1000)")
    p.add_argument("--size", type=positive_int, default=5, help="grid size N, an N x N grid (default: 5)")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the reward, features and demonstrations (default: 0)")
    p.add_argument("--backend", default="auto",
                   help="LP backend: auto (safeopt's IPM, Clarabel fallback), ipm, clarabel, highs, ... "
                   "(default: auto)")
    p.add_argument("--methods", nargs="+", default=None, metavar="METHOD",
                   help="subset of methods (default: all; see the table's method column)")
    p.add_argument("--mdp", type=Path, default=None, metavar="FILE",
                   help="your own MDP (.npz from safeopt.persistence.save); needs --demos (default: the gridworld)")
    p.add_argument("--demos", type=Path, default=None, metavar="FILE",
                   help="your own demonstrations (.npz from safeopt.persistence.save); needs --mdp "
                   "(default: the expert's)")
    add_output_options(p, "results/imitate")
    p.set_defaults(func=run)


def config(args):
    """The :class:`~safeopt.experiments.imitation.ImitationConfig` of the parsed arguments."""
    from safeopt.experiments.imitation import ImitationConfig

    return ImitationConfig(n_demos=tuple(args.n_demos), size=args.size, seed=args.seed, backend=args.backend,
                           methods=tuple(args.methods) if args.methods else None,
                           mdp=getattr(args, "mdp", None), demos=getattr(args, "demos", None))


def run(args) -> int:
    from safeopt.cli.output import run_command, say
    from safeopt.experiments import imitation

    cfg = config(args)
    data = imitation.load_user_data(cfg)  # read and checked before the output folder is touched
    return run_command(args, "imitate", lambda folder: imitation.run(cfg, data=data, log=say))
