"""Sweep throughput: the same trials with 1 worker and with 2, measured in the same run; the speed-up of
2 over 1, the CPU time per trial and the CPU utilisation.

Each side runs the same trials (qp-assist, ``--trials`` settings of ``qp.seek_hold``) over the same
``--merges`` selection merges of the real NGSIM data, in a fresh results store, on the same executor
(``--executor process``, the default, or ``ray``); the policy is the constant merge policy of
``safeopt.testing`` (no network is trained or timed). The shared context (tracks, worlds) is built
once, before either side, as ``safeopt sweep`` builds it once; the wall time of a side includes
starting its workers and sending them the context. With ``--executor ray`` the local Ray itself is
started once, before both sides (its start-up is printed; a sweep pays it once, not per worker).

Printed per side: wall s, trials/s, the CPU s per trial (``cpu_s`` of the store: the trial's own
process time) and the utilisation = CPU s of the workers / (wall s x workers); for the process
executor the workers' CPU is measured whole (start-up included, ``RUSAGE_CHILDREN``), for Ray it is
the trials' own CPU. On a machine shared with other jobs the workers get less than a core each: the
wall speed-up is then bounded by the free cores, and the utilisation says how much they got. The
last line estimates the speed-up on an idle machine from the measured CPU per trial and start-up,
assuming each worker gets one core: (s1 + n c) / (s2 + ceil(n / 2) c), with c the CPU s per trial
and s1, s2 the wall s of each side not spent in trials (start-up, the store).

    python benchmarks/sweep.py [--data DIR] [--trials 8] [--merges 40] [--traffic replay closed]
                               [--executor process]
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _side(workers: int, args, config, context) -> dict:
    from safeopt.sweep.executors import ProcessExecutor, RayExecutor
    from safeopt.sweep.store import Store
    from safeopt.sweep.trial import run_sweep

    executor = ProcessExecutor(workers) if args.executor == "process" else RayExecutor(workers=workers)
    with tempfile.TemporaryDirectory() as tmp:
        cpu0, t0 = _children_cpu(), time.perf_counter()
        frame = run_sweep(config, context, Store(Path(tmp) / "s", config), executor, progress=False)
        wall, children = time.perf_counter() - t0, _children_cpu() - cpu0
    trial_cpu = float(frame.cpu_s.sum())
    worker_cpu = children if args.executor == "process" else trial_cpu
    return {"frame": frame, "wall": wall, "trial_cpu": trial_cpu, "worker_cpu": worker_cpu,
            "in_trials": float(frame.wall_s.sum()) / workers}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=None)
    p.add_argument("--trials", type=int, default=8)
    p.add_argument("--merges", type=int, default=40)
    p.add_argument("--traffic", nargs="+", default=["replay", "closed"])
    p.add_argument("--executor", choices=("process", "ray"), default="process")
    args = p.parse_args()

    from safeopt.merge.bc import split_by_merge
    from safeopt.merge.data import load_merges, locate_data
    from safeopt.sweep.config import parse_config
    from safeopt.sweep.store import TIMING
    from safeopt.sweep.trial import make_context
    from safeopt.testing import ConstantMergePolicy

    merges = load_merges(locate_data(args.data))
    holds = list(range(5, 5 * args.trials, 5))[: args.trials - 1]  # plus trial 0, the defaults
    config = parse_config({"sweep": {"filter": "qp-assist", "traffic": args.traffic, "max_merges": args.merges},
                           "space": {"qp.seek_hold": {"values": holds}}})
    split = split_by_merge([m.merge_id for m in merges], fractions=config.fractions, seed=config.split_seed)
    t0 = time.process_time()
    context = make_context(config, merges, ConstantMergePolicy(-0.3, 4.0), split)
    print(f"shared context (tracks, worlds of {len(context.train_ids)} + {len(context.test_ids)} merges, "
          f"{len(args.traffic)} traffic): {time.process_time() - t0:.1f} CPU s, once")
    if args.executor == "ray":
        from safeopt.sweep.executors import start_local_ray

        t0 = time.perf_counter()
        start_local_ray(2)
        print(f"local Ray started in {time.perf_counter() - t0:.1f} s wall, once")
    load = [os.getloadavg()[0]]
    sides = {}
    for workers in (1, 2):
        s = sides[workers] = _side(workers, args, config, context)
        n = len(s["frame"])
        print(f"{workers} worker(s), {args.executor}: {n} trials x {len(context.train_ids)} merges x "
              f"{len(args.traffic)} traffic in {s['wall']:.1f} s wall = {n / s['wall']:.3f} trials/s; "
              f"{s['trial_cpu'] / n:.2f} CPU s per trial; utilisation {s['worker_cpu'] / (s['wall'] * workers):.2f}")
        load.append(os.getloadavg()[0])
    if args.executor == "ray":
        import ray

        ray.shutdown()
    one, two = sides[1], sides[2]
    same = one["frame"].drop(columns=list(TIMING)).equals(two["frame"].drop(columns=list(TIMING)))
    print(f"speed-up of 2 workers over 1: {one['wall'] / two['wall']:.2f} (results identical: {same}; "
          f"{os.cpu_count()} CPUs, 1-min load average {', '.join(f'{x:.1f}' for x in load)} before/between/after)")
    n = len(one["frame"])
    c = (one["trial_cpu"] + two["trial_cpu"]) / (2 * n)
    s1, s2 = (max(s["wall"] - s["in_trials"], 0.0) for s in (one, two))
    print(f"idle-machine estimate (one core per worker): ({s1:.1f} + {n} x {c:.2f}) / ({s2:.1f} + "
          f"{math.ceil(n / 2)} x {c:.2f}) = {(s1 + n * c) / (s2 + math.ceil(n / 2) * c):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
