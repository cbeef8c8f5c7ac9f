"""``safeopt imitate``: every imitation method on the gridworld with 10, 100 and 1000 demonstrations.

On the N x N gridworld (thesis section 4.3, episodic) with a seeded random ground-truth reward, the
optimal expert's demonstrations are imitated by distribution matching, the l1 minimax LP (one-hot state
and 16 random features), LPAL, max-margin, MaxEnt IRL (L-BFGS), exact max-causal-entropy IRL and tabular
GAIL (certified exponential-cone programs) and tabular behavioural cloning. Each returned policy is
evaluated exactly. Prints a table (value error vs the expert, occupancy l1 error, episode length, solve
time, certificate gap) and writes ``imitation.csv``, ``imitation.md``, ``imitation_value_error.png``
(value error against the number of demonstrations, one line per method), ``imitation_comparison.png``
(value error, occupancy error, time and certificate gap, one panel each) and the run manifest
``run.json`` into ``--out`` (default ``results/imitate``; a folder that holds files is replaced only with
``--force``).

With ``--mdp FILE --demos FILE`` the same comparison runs on your own MDP and demonstrations instead
(files written by ``safeopt.persistence.save``; the demonstrations must fit the MDP). There is no
expert policy then: each method is compared with the demonstrations themselves (value error against
their empirical value ``sum mu_hat * R``, occupancy error against their empirical occupancy
``mu_hat``), and ``--n-demos`` and ``--size`` do not apply.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from safeopt.cli.args import nonnegative_int, positive_int

#: Value errors below this are drawn at it on the log axis (an exact copy of the expert has error 0).
_FLOOR = 1e-4


def register(sub) -> None:
    p = sub.add_parser("imitate", help="compare the imitation methods on the gridworld (10/100/1000 demos)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n-demos", type=positive_int, nargs="+", default=[10, 100, 1000], metavar="N",
                   help="numbers of demonstrations (default: 10 100 1000)")
    p.add_argument("--size", type=positive_int, default=5, help="grid size N (N x N, default 5)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the reward, features and demonstrations")
    p.add_argument("--backend", default="auto",
                   help="LP backend: auto (safeopt's IPM, Clarabel fallback), ipm, clarabel, highs, ...")
    p.add_argument("--methods", nargs="+", default=None, metavar="METHOD",
                   help="subset of methods (default: all; see the table's method column)")
    p.add_argument("--mdp", type=Path, default=None, metavar="FILE",
                   help="your own MDP (.npz from safeopt.persistence.save); needs --demos (default: the gridworld)")
    p.add_argument("--demos", type=Path, default=None, metavar="FILE",
                   help="your own demonstrations (.npz from safeopt.persistence.save); needs --mdp")
    p.add_argument("--out", type=Path, default=Path("results/imitate"), help="output folder (default results/imitate)")
    p.add_argument("--force", action="store_true", help="replace what --out holds with this run's results")
    p.set_defaults(func=run)


def format_table(rows, columns) -> str:
    """A Markdown table of ``rows`` (dicts)."""

    def fmt(v):
        if isinstance(v, float):
            if v != v:
                return "-"
            return f"{v:.3e}" if (v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5)) else f"{v:.4f}"
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r[c]) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


def write_outputs(rows, context, out: Path) -> list[Path]:
    """CSV, Markdown and the value-error figure, written atomically."""
    import csv
    import io

    from safeopt.files import write_text_atomic
    from safeopt.imitation.experiment import COLUMNS
    from safeopt.plots.grid import new_figure, save_figure

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS))
    w.writeheader()
    w.writerows(rows)
    paths = [write_text_atomic(out / "imitation.csv", buf.getvalue())]
    label = context.get("label") or f"{context['grid'].n_rows}x{context['grid'].n_cols} gridworld"
    md = (f"# Imitation on the {label}\n\n"
          f"Expert value J = d0 . V = {context['J_expert']:.6f}. value_error = |J(pi) - J(expert)| by exact "
          "policy evaluation; occupancy_l1 = ||mu_pi - mu_expert||_1; episode_length from d0; certificate = "
          "largest scaled duality gap of the method's LPs/QP/conic programs, recomputed by safeopt (MaxEnt: final "
          "||grad||_inf).\n\n"
          + format_table(rows, COLUMNS) + "\n")
    paths.append(write_text_atomic(out / "imitation.md", md))
    fig, axes = new_figure(1, size=6.0)
    ax = axes[0]
    methods = list(dict.fromkeys(r["method"] for r in rows))
    for m in methods:
        pts = sorted((r["n_demos"], r["value_error"]) for r in rows if r["method"] == m)
        ax.plot([p[0] for p in pts], [max(p[1], _FLOOR) for p in pts], marker="o", label=m)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("number of demonstrations")
    ax.set_ylabel(f"|J(pi) - J(expert)|  (values below {_FLOOR:g} drawn at {_FLOOR:g})")
    ax.set_title(f"value error vs demonstrations ({label})")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    paths.append(save_figure(fig, out / "imitation_value_error.png"))
    paths.append(_comparison_figure(rows, out / "imitation_comparison.png", label))
    return paths


def _comparison_figure(rows, path: Path, size: str) -> Path:
    """Four panels against the number of demonstrations: value error, occupancy l1, seconds, certificate."""
    from safeopt.plots.grid import new_figure, save_figure

    panels = (("value_error", "|J(pi) - J(expert)|"), ("occupancy_l1", "||mu_pi - mu_expert||_1"),
              ("seconds", "wall time (s)"), ("certificate", "certificate (gap / ||grad||_inf)"))
    fig, axes = new_figure(len(panels), size=4.5)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    for ax, (col, label) in zip(axes, panels):
        for m in methods:
            pts = sorted((r["n_demos"], r[col]) for r in rows if r["method"] == m and r[col] == r[col])
            if pts:
                ax.plot([p[0] for p in pts], [max(p[1], 1e-16) for p in pts], marker="o", label=m)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("number of demonstrations")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.subplots_adjust(wspace=0.35)
    fig.suptitle(f"imitation methods on the {size} (values below 1e-16 drawn at 1e-16)")
    return save_figure(fig, path)


def _user_data(args):
    """The MDP and demonstrations of ``--mdp`` and ``--demos``, or ``None`` for the gridworld."""
    from safeopt.errors import DataError

    mdp_file, demos_file = getattr(args, "mdp", None), getattr(args, "demos", None)
    if mdp_file is None and demos_file is None:
        return None
    if mdp_file is None or demos_file is None:
        raise DataError("--mdp and --demos go together: pass both files (saved with safeopt.persistence.save).")
    from safeopt.persistence import load_demonstrations, load_mdp

    mdp = load_mdp(mdp_file)
    return mdp, load_demonstrations(demos_file, mdp), mdp_file.name


def run(args) -> int:
    import sys

    from safeopt.cli.output import run_folder
    from safeopt.imitation.experiment import COLUMNS, METHODS, imitation_on_data, imitation_table
    from safeopt.progress import heartbeat

    data = _user_data(args)  # read and checked before the output folder is touched
    with run_folder(args.out, force=args.force, command="imitate", args=args,
                    argv=getattr(args, "argv", None)) as run:
        if data is None:
            with heartbeat("imitate", stream=sys.stdout):  # a method can take seconds
                rows, context = imitation_table(args.n_demos, size=args.size, seed=args.seed, backend=args.backend,
                                                methods=args.methods or METHODS,
                                                progress=lambda line: print(f"imitate: {line}", flush=True))
        else:
            mdp, demos, name = data
            print(f"imitate: {name}, every method", flush=True)
            with heartbeat("imitate", stream=sys.stdout):
                rows, context = imitation_on_data(mdp, demos, seed=args.seed, backend=args.backend,
                                                  methods=args.methods or METHODS)
            context["label"] = f"MDP {name} ({mdp.n_states} states, {len(demos)} demonstrations)"
        who = "expert value" if data is None else "demonstrations' empirical value"
        print(f"{who} J = {context['J_expert']:.6f}")
        print(format_table(rows, COLUMNS))
        print("imitate: writing the tables and the figure", flush=True)
        with heartbeat("imitate: writing", stream=sys.stdout):
            paths = write_outputs(rows, context, run.path)
    for p in paths:
        print(f"wrote {run.final / p.name}")
    return 0


def reproduce_stage(out_dir: Path, *, quick: bool, previous: Path | None = None, argv=None) -> None:
    """The imitation stage of ``safeopt reproduce``, into the new folder ``out_dir``."""
    n_demos = [10, 100] if quick else [10, 100, 1000]
    run(argparse.Namespace(n_demos=n_demos, size=5, seed=0, backend="auto", methods=None, mdp=None, demos=None,
                           out=out_dir, force=False, argv=argv))
