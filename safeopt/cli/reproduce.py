"""``safeopt reproduce``: every experiment of the toolkit, one after another.

Each stage writes into its own folder of --out: plan/, imitate/, gridworld/ and merge/, each with its
run manifest run.json; --out gets one too, listing the stages and how each ended. A stage that needs
data it cannot find says so (and how to get it); the other stages still run, a failed stage leaves no
folder, and the exit code is 1 if any stage failed. --out is checked before anything runs; a folder
that holds an earlier run is replaced only with --force, and only when the run ends (the merge stage
then reuses the earlier network when its config and data match): an interrupted run leaves it as it
was.
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from safeopt.cli.args import int_in_range
from safeopt.cli.text import plain


def _plan(quick: bool):
    from safeopt.cli.output import say
    from safeopt.experiments import planning

    config = planning.PlanningConfig(sizes=(5, 10, 20), quick=quick)
    return config, lambda folder: planning.run(config, log=say)


def _imitate(quick: bool):
    from safeopt.cli.output import say
    from safeopt.experiments import imitation

    config = imitation.ImitationConfig(n_demos=(10, 100, 1000), quick=quick)
    return config, lambda folder: imitation.run(config, log=say)


def _gridworld(quick: bool):
    from safeopt.cli.output import say
    from safeopt.experiments import gridworld_safety

    config = gridworld_safety.GridworldConfig(sizes=(5, 10, 20), quick=quick)
    return config, lambda folder: gridworld_safety.run(config, log=say)


def _merge(quick: bool):
    """The merge stage, or None (after saying why and how to get the data) if the data is missing."""
    from safeopt.cli.output import say
    from safeopt.errors import DataError
    from safeopt.experiments import merge
    from safeopt.merge.data import locate_data

    try:
        data = locate_data(None)
    except DataError as exc:
        print(f"merging stage skipped: the NGSIM data is missing. {exc}")
        print("Run `safeopt data fetch` (or set SAFEOPT_DATA to a folder holding df1.csv, df2.csv, df3.csv).")
        return None
    config = merge.MergeConfig(data=data, quick=quick)
    return config, lambda folder: merge.run(config, previous=folder.previous, log=say)


#: (title, subfolder of --out, stage) in the order they run. ``stage(quick)`` returns the experiment's
#: config and ``experiment(folder) -> Report`` (``folder.previous``: that subfolder of the earlier run
#: being replaced, or None), or None when the stage cannot run here (it has said why).
STAGES: tuple[tuple[str, str, Callable], ...] = (
    ("Planning on the gridworld (VI, PI, primal and dual LPs, every backend)", "plan", _plan),
    ("Imitation on the gridworld (every method, 10/100/1000 demonstrations)", "imitate", _imitate),
    ("Safety on the gridworld (unsafe sets, switching, safe imitation LP; thesis 4.3)", "gridworld", _gridworld),
    ("Merging on the NGSIM US-101 on-ramp: BC, rule-based and QP filters (chapter 5)", "merge", _merge),
)


def register(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="run every experiment (gridworld planning, imitation, safety, merging) and write results",
        description=plain(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: results)")
    p.add_argument("--force", action="store_true",
                   help="replace what --out holds (every stage's folder) with this run's results")
    p.add_argument("--quick", action="store_true", help="smaller instances, for a fast smoke run")
    p.add_argument(
        "--only", action="append", default=None, metavar="N",
        type=int_in_range(1, len(STAGES), hint=" (`safeopt reproduce --list` shows the stages)"),
        help="run only stage N, 1-based; repeatable; --list shows the stages (default: every stage)",
    )
    p.add_argument("--list", action="store_true", help="list the stages and exit")
    p.set_defaults(func=run)


def run(args) -> int:
    from safeopt.cli.output import run_folder

    if args.list:
        for i, (title, _, _) in enumerate(STAGES, 1):
            print(f"{i}. {title}")
        return 0
    wanted = set(range(1, len(STAGES) + 1)) if not args.only else set(args.only)
    argv = getattr(args, "argv", None)
    with run_folder(args.out, force=args.force, command="reproduce", args=args, argv=argv) as run:
        failures = [title for i, (title, folder, stage) in enumerate(STAGES, 1)
                    if i in wanted and not _run_stage(i, title, folder, stage, run, quick=args.quick, argv=argv)]
    if failures:
        print(f"\n{len(failures)} stage(s) failed: " + "; ".join(failures), file=sys.stderr)
        return 1
    print(f"\nAll {len(wanted)} stage(s) done; results in {run.final}/")
    return 0


def _run_stage(i: int, title: str, folder: str, stage: Callable, run, *, quick: bool, argv) -> bool:
    """Run stage ``i`` into ``run.path / folder``; record and return whether it succeeded."""
    from safeopt.cli.output import run_experiment
    from safeopt.errors import SafeoptError

    print(f"\n=== [{i}/{len(STAGES)}] {title}", flush=True)
    previous = run.previous / folder if run.previous is not None else None
    t0 = time.perf_counter()
    status = "done"
    try:
        built = stage(quick)
        if built is not None:
            config, experiment = built
            run_experiment(experiment, out=run.path / folder, force=False, command=folder, args=config, argv=argv,
                           previous=previous, shown=run.final / folder)
    except (SafeoptError, OSError) as exc:  # a failed stage must not hide the others
        status = f"failed: {exc}"
        print(f"stage {i} failed: {exc}", file=sys.stderr)
    except Exception as exc:  # an unexpected failure: its traceback is what a bug report needs
        status = f"failed: {type(exc).__name__}: {exc}"
        traceback.print_exc()
    seconds = time.perf_counter() - t0
    run.record.setdefault("stages", []).append({"stage": i, "title": title, "folder": folder, "status": status,
                                                "seconds": round(seconds, 3)})
    print(f"--- stage {i} took {seconds:.1f} s", flush=True)
    return status == "done"
