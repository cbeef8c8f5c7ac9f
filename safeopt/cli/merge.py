"""``safeopt merge``: the chapter-5 experiment on the real NGSIM US-101 merges.

Trains the thesis's BC network (or, re-run with --force into the same --out, reuses the network saved
there when its config, its checksum and the data match), then runs all merges for the recorded human
drivers, BC alone, BC + the rule-based safety filter (thesis eqs. 5.3-5.5), BC + the QP safety filter
(qp: never changes a safe BC action) and BC + the QP filter that plans the lane change before the gore
(qp-merge), by default; --filters chooses, and adds the merge assist (qp-assist: after a stall, 4 s of
lateral reference) or the predictive filter; in replayed traffic (every vehicle where it was recorded)
and in closed traffic (vehicles enter at the upstream edge and drive by IDM past their recording and
where they react; an episode runs until the ego merges, collides or reaches the gore). Every vehicle of
the files is in the world as one track (docs/merging.md).

Writes into --out: episodes.csv, summary.csv, summary.md (every aggregate over all merges and over the
held-out test merges alone, beside the thesis's figures), bc_state.pt + bc_config.json (the network),
figures (activation_bars.png, comparison_bars_all.png, comparison_bars_test.png, scene_<merge>.png,
scene_<merge>.gif); with --filters including qp, qp-assist or qp-merge: goals.csv and goal_misses.csv (the QP
filters' goals against the rule-based filter and every merge that misses one, per QP filter, also in
summary.md), missed_<merge>.png (one merge that misses a goal) and, with rule too,
paired_rule_qp_<traffic>.png, paired_rule_qp_assist_<traffic>.png and paired_rule_qp_merge_<traffic>.png;
with --traffic-fill measured:
traffic_fill.csv, lane5_density.csv and lane5_density.png; with --save-trajectories, trajectories.csv;
and the run manifest run.json (version, commit, command line, seeds, data checksums, time). A folder
that holds files is replaced only with --force, and only when the run ends.

The data is found via --data, SAFEOPT_DATA, the user cache (safeopt data fetch), or
../shared/ngsim/us101-merges beside the repository or the working folder (safeopt data where shows
which).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from safeopt.cli.args import nonnegative_int, positive_int
from safeopt.cli.text import plain
from safeopt.merge.filters.registry import DEFAULT_FILTERS, FILTERS

#: Kept in step with :mod:`safeopt.experiments.merge` (a test checks), so that --help imports no torch.
FULL_EPOCHS = 85
QUICK_EPOCHS = 10


def register(sub) -> None:
    p = sub.add_parser("merge", help="BC + safety filters on the 280 real NGSIM merges (thesis chapter 5)",
                       description=plain(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("results/merge"), help="output folder (default: results/merge)")
    p.add_argument("--data", type=Path, default=None,
                   help="folder with df1.csv, df2.csv, df3.csv (default: the lookup below)")
    p.add_argument("--epochs", type=positive_int, default=None,
                   help=f"BC training epochs (default: {FULL_EPOCHS}, {QUICK_EPOCHS} with --quick)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the split and the training (default: 0)")
    p.add_argument("--retrain", action="store_true", help="train even if --out holds a matching network")
    p.add_argument("--force", action="store_true", help="replace what --out holds with this run's results")
    p.add_argument("--traffic", nargs="+", choices=("replay", "closed"), default=["replay", "closed"],
                   help="traffic modes: replay moves every vehicle as recorded; closed lets vehicles enter at the "
                   "upstream edge and drive by IDM past their recording and where they react to the ego, until "
                   "the ego merges, collides or reaches the gore (default: replay closed)")
    p.add_argument("--filters", nargs="+", choices=tuple(FILTERS), default=list(DEFAULT_FILTERS),
                   help="safety filters to compare: qp never changes a safe BC action, qp-assist keeps a lateral "
                   "reference for 4 s after a stall, qp-merge plans the lane change before the gore (moves across "
                   "where BC would not make it in time, towards a gap); predictive, the casadi/IPOPT filter, takes "
                   "minutes per traffic mode (default: rule qp qp-merge)")
    p.add_argument("--filter", action="append", default=[], metavar="SPEC", dest="user_filters",
                   help="one more safety filter, a registered name or your own as 'package.module:Factory' (a "
                   "class or function of no argument returning a filter: name, reset(n), __call__(scene, a_bc)); "
                   "repeatable (default: none)")
    p.add_argument("--policy", default=None, metavar="SPEC",
                   help="your own policy instead of the BC network, as 'package.module:name': a callable "
                   "features (n, 10) -> displacements (n, 2) in ft/frame, or a class of no argument returning one "
                   "(default: train or reuse the BC network)")
    p.add_argument("--extra-frames", type=positive_int, default=20, metavar="K",
                   help="replay: frames an episode may run past the human's recording before it is unresolved "
                   "(default: 20, i.e. 2 s)")
    p.add_argument("--closed-frames", type=positive_int, default=400, metavar="K",
                   help="closed: frames an episode may run past the human's recording before it is unresolved; "
                   "the gore ends nearly every episode before (default: 400, i.e. 40 s)")
    p.add_argument("--traffic-fill", choices=("none", "measured"), default="measured",
                   help="closed: synthetic lane-5 vehicles for the traffic the files never recorded, entering "
                   "upstream with speeds and time gaps measured in the same file where the recorded tracks (their "
                   "lead-ins included) leave room at IDM spacing; summary.md reports closed traffic with the fill "
                   "off beside it, and a density audit (default: measured; none: the recorded tracks alone)")
    p.add_argument("--fill-seeds", nargs="+", type=nonnegative_int, default=[0], metavar="S",
                   help="seeds of the synthetic traffic: the first gives the main tables; with closed traffic and "
                   "the fill on, summary.md also reports closed traffic with the fill off and with every seed given "
                   "(e.g. 0 1 2: one closed run and about 20 s of CPU per extra seed) (default: 0)")
    p.add_argument("--quick", action="store_true", help=f"{QUICK_EPOCHS} epochs and every 2nd merge (a smoke run)")
    p.add_argument("--max-merges", type=positive_int, default=None, metavar="N",
                   help="simulate only N merges spread over the three files; training uses all (default: all)")
    p.add_argument("--save-trajectories", action="store_true", help="also write trajectories.csv (one row per step)")
    p.add_argument("--merge-id", default=None,
                   help="merge drawn in the scene figures (default: a test merge on which the filter acted most)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress reports (without it: a bar on a terminal, plain lines every 1.5 s otherwise)")
    p.set_defaults(func=run)


def config(args):
    """The :class:`~safeopt.experiments.merge.MergeConfig` of the parsed arguments."""
    from safeopt.experiments.merge import MergeConfig

    return MergeConfig(
        data=args.data, epochs=args.epochs, seed=args.seed, retrain=args.retrain, traffic=tuple(args.traffic),
        filters=tuple(args.filters), user_filters=tuple(getattr(args, "user_filters", None) or ()),
        policy=getattr(args, "policy", None), extra_frames=args.extra_frames, closed_frames=args.closed_frames,
        traffic_fill=args.traffic_fill, fill_seeds=tuple(args.fill_seeds), quick=args.quick,
        max_merges=args.max_merges, save_trajectories=args.save_trajectories, merge_id=args.merge_id,
        figures=not args.no_figures, progress=not args.no_progress)


def run(args) -> int:
    from safeopt.cli.output import run_command, say
    from safeopt.experiments import merge

    cfg = config(args)
    return run_command(args, "merge", lambda folder: merge.run(cfg, previous=folder.previous, log=say))
