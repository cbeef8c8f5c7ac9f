"""``safeopt reproduce``: every experiment of the toolkit, one after another.

Each stage is a function ``stage(out_dir: Path, *, quick: bool) -> None`` named as
``"module:function"`` in :data:`STAGES`. A stage that needs data it cannot find says so plainly (and how
to get it) and returns; the other stages still run. The exit code is non-zero if any stage raised.
"""

from __future__ import annotations

import importlib
import sys
import time
import traceback
from pathlib import Path

#: (title, "module:function") in the order they run.
STAGES: tuple[tuple[str, str], ...] = (
    ("Planning on the gridworld (VI, PI, primal and dual LPs, every backend)", "safeopt.cli.plan:reproduce_stage"),
    ("Imitation on the gridworld (every method, 10/100/1000 demonstrations)", "safeopt.cli.imitate:reproduce_stage"),
    ("Safety on the gridworld (unsafe sets, switching, safe imitation LP; thesis 4.3)",
     "safeopt.cli.gridworld:reproduce_stage"),
    ("Merging on the NGSIM US-101 on-ramp: BC, rule-based and QP filters (chapter 5)",
     "safeopt.cli.merge:reproduce_stage"),
)


def register(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="run every experiment (gridworld planning, imitation, safety, merging) and write results",
        description=__doc__,
    )
    p.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: ./results)")
    p.add_argument("--quick", action="store_true", help="smaller instances, for a fast smoke run")
    p.add_argument(
        "--only", action="append", default=None, metavar="N",
        help="run only stage N (1-based; repeatable); `--list` shows the stages",
    )
    p.add_argument("--list", action="store_true", help="list the stages and exit")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.list:
        for i, (title, _) in enumerate(STAGES, 1):
            print(f"{i}. {title}")
        return 0
    wanted = set(range(1, len(STAGES) + 1)) if not args.only else {int(k) for k in args.only}
    args.out.mkdir(parents=True, exist_ok=True)
    failures = []
    for i, (title, target) in enumerate(STAGES, 1):
        if i not in wanted:
            continue
        print(f"\n=== [{i}/{len(STAGES)}] {title}", flush=True)
        module, func = target.split(":")
        t0 = time.perf_counter()
        try:
            getattr(importlib.import_module(module), func)(args.out, quick=args.quick)
        except Exception as exc:  # a failed stage must not hide the others
            failures.append((title, exc))
            traceback.print_exc()
        print(f"--- stage {i} took {time.perf_counter() - t0:.1f} s", flush=True)
    if failures:
        print(f"\n{len(failures)} stage(s) failed: " + "; ".join(t for t, _ in failures), file=sys.stderr)
        return 1
    print(f"\nAll {len(wanted)} stage(s) done; results in {args.out}/")
    return 0
