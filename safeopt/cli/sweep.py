"""``safeopt sweep CONFIG``: choose a safety filter's parameters on the training merges, report them once
on the held-out test merges.

CONFIG is a TOML file (see examples/sweep_qp_assist.toml and docs/qp_filter.md): the filter, the traffic
modes, the merge split (with k-fold by merge as an option), the search space over any config field by
dotted keys (qp.gamma, world.extra_frames; grids, lists and seeded random samples) and the lexicographic
selection objective. BC is trained once (seed and epochs of the config) and shared by every trial, and so
are the tracks and the world of each traffic mode (built once); a trial runs one whole configuration over
the selection merges (the split's training and validation merges), filtered runs only.

``--out`` is the results store: ``store.json`` (config and its hash), ``trials.csv`` (one row per trial),
``episodes/`` (per-merge episodes of each trial), the network; a sweep interrupted and run again skips the
finished trials, and a store made from another config is refused. When every trial is done, the selected
trial, the defaults (trial 0) and BC alone are run once on the test merges with BC retrained on each of
--bc-seeds (cached in the store): ``report.md`` (mean [min, max] over the seeds), ``test.csv`` (a row per
seed), ``selected.json``, ``front.csv``, ``front.png`` and the manifest ``run.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from safeopt.cli.args import nonnegative_int, positive_int
from safeopt.cli.text import plain


def register(sub) -> None:
    p = sub.add_parser("sweep", help="choose filter parameters on training merges, report on held-out ones",
                       description=plain(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config", type=Path, help="the sweep's TOML file")
    p.add_argument("--out", type=Path, default=None, help="results store (default: results/sweep/<config name>)")
    p.add_argument("--data", type=Path, default=None,
                   help="folder with df1.csv, df2.csv, df3.csv (default: the lookup of safeopt data where)")
    p.add_argument("--executor", choices=("serial", "process", "ray"), default="serial",
                   help="serial, a local process pool, or Ray tasks (default: serial)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="workers of process / local Ray (default: the CPUs)")
    p.add_argument("--address", default=None,
                   help="with --executor ray: an existing cluster's address (default: a local Ray)")
    p.add_argument("--bc-seeds", type=nonnegative_int, nargs="+", default=None, metavar="SEED",
                   help="BC training seeds of the held-out report, at least 3 for a spread "
                        "(default: the config's seed and the next two)")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def run(args) -> int:
    import time

    from safeopt.progress import heartbeat
    from safeopt.sweep.config import load_config
    from safeopt.sweep.executors import make_executor
    from safeopt.sweep.store import Store

    started, t_start = time.time(), time.perf_counter()
    config = load_config(args.config)
    show = not args.no_progress
    out = args.out or Path("results/sweep") / args.config.stem
    store = Store(out, config)
    print(f"sweep: starting the {args.executor} executor", flush=True)
    with heartbeat(f"sweep: starting the {args.executor} executor", enabled=show):
        # started first: Ray's actors start (interpreter, imports) while the data are read and BC trains
        executor = make_executor(args.executor, workers=args.workers, address=args.address).start()
    try:
        return _sweep(args, config, store, executor, show, started, t_start)
    finally:
        executor.close()


def _sweep(args, config, store, executor, show: bool, started: float, t_start: float) -> int:
    import json
    import time

    import matplotlib

    matplotlib.use("Agg")

    from safeopt.cli.output import MANIFEST, RunFolder, _manifest
    from safeopt.experiments.report import Figure, Report, write_report
    from safeopt.files import write_text_atomic
    from safeopt.merge.bc import split_by_merge
    from safeopt.merge.data import data_checksums, load_merges, locate_data
    from safeopt.progress import heartbeat
    from safeopt.sweep import heldout, report, select
    from safeopt.sweep.pipeline import start_up
    from safeopt.sweep.trial import run_sweep

    out = store.path
    folder = locate_data(args.data)
    print(f"data: reading and checking {folder}", flush=True)
    with heartbeat("data", enabled=show):
        merges = load_merges(folder)
        checksums = data_checksums(folder)
    seeds = args.bc_seeds or [config.seed, config.seed + 1, config.seed + 2]
    if len(set(seeds)) < 3:
        import warnings

        warnings.warn(f"--bc-seeds {' '.join(map(str, seeds))}: fewer than 3 BC seeds give no meaningful spread "
                      "in the held-out report", stacklevel=1)
    split = split_by_merge([m.merge_id for m in merges], fractions=config.fractions, seed=config.split_seed)
    print(f"BC networks: seed {config.seed} for the selection, {seeds} for the held-out report (each trained once, "
          "then cached in the store); the shared worlds (tracks; each traffic mode over the selection and test "
          "merges)", flush=True)
    with heartbeat("BC networks and the shared worlds", enabled=show):
        context, policies = start_up(config, merges, split, out, seeds, executor, checksums=checksums,
                                     log=lambda line: print(line, flush=True))
    print(f"sweep {config.hash}: {len(context.train_ids)} selection merges, {len(context.test_ids)} test merges")
    # the trials line comes once per finished trial; off a terminal a plain line fills the seconds between
    t_trials = time.perf_counter()
    with heartbeat("sweep: trials", every_s=1.9, enabled=show and not sys.stderr.isatty()):
        frame = run_sweep(config, context, store, executor, progress=show)
    t_trials = time.perf_counter() - t_trials
    chosen = select.select(frame, config.objective, config.traffic)
    folds = select.kfold(frame, config.objective, config.traffic, config.folds) if config.folds > 1 else None
    front = select.front(frame, config.traffic)
    overrides = json.loads(frame.set_index("trial").loc[chosen, "config"])
    print(f"held-out report: BC seeds {seeds}", flush=True)
    with heartbeat("held-out report", enabled=show):
        test = heldout.held_out(context, chosen, overrides, {s: policies[s] for s in dict.fromkeys(seeds)},
                                executor=executor, log=lambda line: print(line, flush=True))
    results = Report(
        tables={"test.csv": test, "front.csv": front},
        texts={"selected.json": json.dumps({"trial": chosen, "config": overrides}, indent=2) + "\n",
               "report.md": report.report_markdown(config, frame, chosen, test, context, kfold=folds, front=front)},
        figures={"front.png": Figure(lambda: report.front_figure(front, chosen), dpi=110, tight=False)})
    with heartbeat("writing the report", enabled=show):
        write_report(results, out)
    record = RunFolder(path=out, final=out, previous=None, record={"data": {"folder": str(folder),
                                                                            "checksums": checksums}})
    manifest = _manifest(record, command="sweep", args=args, argv=getattr(args, "argv", None), started=started)
    write_text_atomic(out / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    print(f"selected trial {chosen} on the selection merges: {json.dumps(overrides, sort_keys=True)}")
    print(f"results in {out}/ (report.md, trials.csv, front.png, test.csv)")
    total = time.perf_counter() - t_start
    print(f"sweep: {total:.0f} s wall in all = {total / 60:.1f} min ({len(frame)} trials in the store; "
          f"{t_trials:.0f} s in the trials, {total - t_trials:.0f} s before and after them: the executor's start, "
          "data, BC, the shared worlds, the held-out report)")
    return 0
