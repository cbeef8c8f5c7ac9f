"""``safeopt gridworld``: the safety experiment of thesis section 4.3, reproduced and extended.

On N x N slippery gridworlds (slip 0.3, forbidden top-right cell plus interior cells from 10 x 10 on,
terminal bottom-right) with a seeded random ground-truth reward: the expert (value iteration),
demonstrations from random safe start states, the l1 imitation policy, the unsafe sets of eq. 4.11 in
both readings, pi_safe for the artificial reward of eq. 4.13, the switching policy of eq. 4.12 (and the
certified variant that switches only where the one-step improvement condition holds), and the
safety-constrained imitation LP. Every policy gets its exact failure probability, value and episode
length. Writes ``gridworld_safety.csv``, ``gridworld_safety.md`` and, per grid, the figures
``gridworld_NxN_rewards.png`` (thesis fig. 6), ``_policies.png`` (fig. 7), ``_values.png`` (fig. 8)
and ``_failure.png``, and the run manifest ``run.json``, into ``--out`` (default ``results/gridworld``;
a folder that holds files is replaced only with ``--force``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from safeopt.cli.args import finite_float, nonnegative_int, open_probability, positive_float, positive_int, probability


def register(sub) -> None:
    p = sub.add_parser("gridworld", help="the gridworld safety experiment (thesis 4.3): unsafe sets, "
                       "switching policy, safe imitation LP, exact failure probabilities",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=positive_int, nargs="+", default=[5, 10, 20], metavar="N",
                   help="grid sizes N (N x N)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the reward and the demonstrations")
    p.add_argument("--slip", type=probability, default=0.3, help="slip probability (default 0.3)")
    p.add_argument("--delta", type=open_probability, default=0.05, help="delta_safety, in (0, 1) (default 0.05)")
    p.add_argument("--alpha", type=finite_float, default=None, help="alpha of eq. 4.13 (default: safeopt's, 100)")
    p.add_argument("--z", type=positive_float, default=1.0, help="z of eq. 4.13, > 0 (default 1)")
    p.add_argument("--features", choices=["identity", "coordinates"], default="identity",
                   help="features of the l1 imitation LP (default identity = distribution matching)")
    p.add_argument("--n-demos", type=positive_int, default=None, help="demonstrations per grid (default 2 N^2)")
    p.add_argument("--out", type=Path, default=Path("results/gridworld"),
                   help="output folder (default results/gridworld)")
    p.add_argument("--force", action="store_true", help="replace what --out holds with this run's results")
    p.set_defaults(func=run)


def format_table(rows) -> str:
    """A Markdown table of the experiment rows (dicts with the experiment's TABLE_COLUMNS)."""
    from safeopt.safety.experiment import TABLE_COLUMNS

    def fmt(v):
        if isinstance(v, bool):
            return "yes" if v else "no"
        if isinstance(v, float):
            return f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"
        return str(v)

    lines = ["| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
    lines += ["| " + " | ".join(fmt(r[c]) for c in TABLE_COLUMNS) + " |" for r in rows]
    return "\n".join(lines)


_LEGEND = (
    "value_d0 = d0 . V^pi under the true reward (d0 uniform over the safe start states); rel_value_error = "
    "|value - value(expert)| / |value(expert)|; fail_d0 = exact P(ever enter a forbidden cell) from d0; "
    "fail_worst = its maximum over the non-forbidden start cells; episode_length = expected steps from d0; "
    "n_switched = unsafe cells where the policy uses pi_safe. 'certified switching' switches only where "
    "the one-step improvement condition holds, which guarantees fail <= imitation's from every cell."
)


def run(args) -> int:
    from safeopt.cli.output import run_folder

    with run_folder(args.out, force=args.force, command="gridworld", args=args,
                    argv=getattr(args, "argv", None)) as run:
        paths = _experiment(args, run.path)
    for p in paths:
        print(f"wrote {run.final / p.name}")
    return 0


def _experiment(args, out: Path) -> list[Path]:
    """Run every grid of ``args.sizes`` and write the table and figures into ``out``."""
    import csv
    import io
    import sys

    import numpy as np

    from safeopt.files import write_text_atomic
    from safeopt.plots.grid import save_figure
    from safeopt.progress import heartbeat
    from safeopt.safety.artificial import DEFAULT_ALPHA
    from safeopt.safety.experiment import TABLE_COLUMNS, run_gridworld_experiment
    from safeopt.safety.plots import failure_figure, policy_figure, reward_figure, value_figure

    rows, paths = [], []
    for n in args.sizes:
        print(f"{n}x{n}: imitation, unsafe sets and safe policies", flush=True)
        with heartbeat(f"{n}x{n}", stream=sys.stdout):
            exp = run_gridworld_experiment(
                n, slip=args.slip, delta=args.delta, n_demos=args.n_demos, features=args.features,
                alpha=DEFAULT_ALPHA if args.alpha is None else args.alpha, z=args.z,
                rng=np.random.default_rng(args.seed),
            )
        rows += [r.as_dict() for r in exp.rows]
        sets = ", ".join(f"{k}: {int(u.mask.sum())}" for k, u in exp.unsafe.items())
        print(f"{n}x{n}: forbidden {exp.grid.forbidden_mask.sum()} cell(s); unsafe cells ({sets})")
        with heartbeat(f"{n}x{n}: figures", stream=sys.stdout):
            for name, fig in (("rewards", reward_figure(exp)), ("policies", policy_figure(exp)),
                              ("values", value_figure(exp)), ("failure", failure_figure(exp))):
                paths.append(save_figure(fig, out / f"gridworld_{n}x{n}_{name}.png"))
    table = format_table(rows)
    print(table)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(TABLE_COLUMNS))
    w.writeheader()
    w.writerows(rows)
    paths.append(write_text_atomic(out / "gridworld_safety.csv", buf.getvalue()))
    md = (f"# Safety on the gridworld (thesis 4.3), seed {args.seed}, slip {args.slip}, delta {args.delta}\n\n"
          f"{_LEGEND}\n\n{table}\n")
    paths.append(write_text_atomic(out / "gridworld_safety.md", md))
    return paths


def reproduce_stage(out_dir: Path, *, quick: bool, previous: Path | None = None, argv=None) -> None:
    """The gridworld-safety stage of ``safeopt reproduce`` (5x5 only when ``quick``), into the new ``out_dir``."""
    run(argparse.Namespace(sizes=[5] if quick else [5, 10, 20], seed=0, slip=0.3, delta=0.05, alpha=None,
                           z=1.0, features="identity", n_demos=None, out=out_dir, force=False, argv=argv))
