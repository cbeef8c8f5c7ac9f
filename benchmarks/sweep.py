"""Sweep throughput: the same trials with 1 worker and with 2, measured in the same run, as ``safeopt sweep``
runs them; the speed-up of 2 over 1, and the projection of the scale goal from what it measures.

Each side runs the same trials (qp-assist, ``--trials`` settings of ``qp.seek_hold``) over the same
``--merges`` selection merges of the real NGSIM data (0: all of them, i.e. the split's training and
validation merges, as a sweep), in a fresh results store, on the same executor (``--executor process``,
the default, or ``ray``; ``--pin-cpus`` binds Ray's actor i to CPU i). Each trial is one task per
traffic mode, as in a sweep. The policy is the constant merge policy of ``safeopt.testing``
(``--policy constant``, the default) or BC (``--policy bc``), trained as a sweep trains it.

Phases, each timed (wall s) as ``safeopt sweep`` runs it:

* once: local Ray's start (``--executor ray``); the data; the start-up: with BC, the 3 networks a
  sweep needs (the selection's seed and the report's 2 others) as tasks on 2 workers while a driver
  thread builds the shared worlds (tracks, the worlds of each traffic mode over the selection and test
  merges); the workers' start is in it, as in a sweep (which starts them before the data);
* a side = one sweep's trials phase on workers already started (a sweep starts them before its data
  and BC, so their start is not in a side; it is printed beside it): run_sweep into a new store,
  including sending the context to the workers;
* the held-out report's runs (selected, defaults, BC alone for 3 BC seeds; one task per role, seed and
  traffic mode) on the 2 workers.

Printed per side: wall s, trials/s, CPU s per trial (``cpu_s`` of the store: the trial's own process
time), the utilisation = the trials' CPU s / (wall s x workers). The speed-up is side 1's wall / side
2's wall (the trials phase, in the same run). The projection of the scale goal (100 configurations x
the traffic modes over the selection merges, 2 workers) is computed from measured walls only:
Ray's start + data + start-up + the trials + the held-out runs, where the trials' term is the 2-worker
side's wall outside its tasks (sending the context, the queue's end) once + 100 x the trials' task
walls / 2 (each task's wall measured in its worker while the other worked too); the same with 100
trials / the side's trials per second (its outside time counted 100 / n times: an over-estimate) is
printed beside it. The report's writing (about 2 s) is left out. It holds for
the machine as it was during the run: on an idle machine only (the load averages are printed).
``--goal`` is the goals' setting: BC, every selection merge, Ray.

    python benchmarks/sweep.py [--data DIR] [--trials 8] [--merges 40] [--traffic replay closed]
                               [--executor process] [--policy constant] [--pin-cpus] [--goal]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SEEDS = (0, 1, 2)  # the selection's BC seed (the config's) and the held-out report's other two


def _noop(context, task):
    return task


def _executor(args, workers: int):
    """A started executor of ``workers`` whose workers are up (a task each), and the wall s that took."""
    from safeopt.sweep.executors import ProcessExecutor, RayExecutor

    t0 = time.perf_counter()
    ex = ProcessExecutor(workers) if args.executor == "process" else RayExecutor(workers, pin_cpus=args.pin_cpus)
    ex.start()
    list(ex.map(_noop, None, list(range(workers))))
    return ex, time.perf_counter() - t0


def _side(args, workers: int, config, context, policies) -> dict:
    from safeopt.sweep.heldout import held_out
    from safeopt.sweep.store import Store
    from safeopt.sweep.trial import run_sweep

    ex, start = _executor(args, workers)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            frame = run_sweep(config, context, Store(Path(tmp) / "s", config), ex, progress=False)
            wall = time.perf_counter() - t0
        out = {"frame": frame, "wall": wall, "start": start, "cpu": float(frame.cpu_s.sum())}
        if workers == 2:  # the held-out report's runs, on these 2 workers (as safeopt sweep runs them)
            t0 = time.perf_counter()
            held_out(context, 1, {"qp.seek_hold": int(config.space[0].spec[0])}, policies, executor=ex,
                     log=lambda line: None)
            out["held_out"] = time.perf_counter() - t0
        return out
    finally:
        ex.close()


def _start_up(args, config, merges, split):
    """``(context, policies, wall s, what)``: the sweep's start-up (BC networks on 2 workers, the worlds in a
    driver thread) or, for the constant policy, the shared worlds alone."""
    from dataclasses import replace

    from safeopt.sweep.pipeline import start_up
    from safeopt.sweep.trial import make_context

    t0 = time.perf_counter()
    if args.policy == "constant":
        from safeopt.testing import ConstantMergePolicy

        policy = ConstantMergePolicy(-0.3, 4.0)
        context = replace(make_context(config, merges, None, split), policy=policy)
        return context, dict.fromkeys(SEEDS, policy), time.perf_counter() - t0, "the shared worlds (constant policy)"
    from safeopt.sweep.executors import ProcessExecutor, RayExecutor

    ex = ProcessExecutor(2) if args.executor == "process" else RayExecutor(2, pin_cpus=args.pin_cpus)
    with ex, tempfile.TemporaryDirectory() as tmp:
        context, policies = start_up(config, merges, split, Path(tmp), SEEDS[1:], ex, log=lambda line: None)
    return (context, policies, time.perf_counter() - t0,
            f"2 workers' start, BC x {len(SEEDS)} seeds ({config.epochs} epochs) on them, the shared worlds meanwhile")


def _report(args, sides, once: dict, context) -> None:
    from safeopt.sweep.store import TIMING

    one, two = sides[1], sides[2]
    n = len(one["frame"])
    same = one["frame"].drop(columns=list(TIMING)).equals(two["frame"].drop(columns=list(TIMING)))
    print(f"speed-up of 2 workers over 1 (the trials phase, workers started): {one['wall'] / two['wall']:.2f} "
          f"(goal >= 1.7 on an idle machine; results identical: {same}); with each side's workers' start: "
          f"{(one['wall'] + one['start']) / (two['wall'] + two['start']):.2f}")
    rate = n / two["wall"]
    per = float(two["frame"].wall_s.sum()) / (2 * n)  # a trial's task walls, run 2 at a time
    outside = max(two["wall"] - per * n, 0.0)  # the side's wall outside its tasks: context, queue's end
    trials = outside + 100 * per
    fixed = sum(once.values()) + two["held_out"]
    total = fixed + trials
    print(f"projection, 100 configurations x {len(context.traffic)} traffic modes over the "
          f"{len(context.train_ids)} selection merges (the split's training + validation merges), 2 workers, "
          "from this run's walls: " + " + ".join(f"{k} {v:.1f} s" for k, v in once.items())
          + f" + the trials {trials:.0f} s ({outside:.1f} s of the 2-worker side outside its tasks + 100 x "
          f"{per:.2f} s: the task walls per trial / 2) + the held-out runs {two['held_out']:.1f} s = {total:.0f} s"
          f" = {total / 60:.1f} min (goal: <= 10 min on an idle machine"
          f"{'' if args.policy == 'bc' and args.merges == 0 else '; this run is not the goal setting: use --goal'}); "
          f"with 100 trials / the side's {rate:.4f} trials/s instead (its context and queue's end counted "
          f"{100 / n:.1f} times): {(fixed + 100 / rate) / 60:.1f} min")


def _parse():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=None)
    p.add_argument("--trials", type=int, default=8)
    p.add_argument("--merges", type=int, default=40, help="selection merges (0: all of the split's, as a sweep)")
    p.add_argument("--traffic", nargs="+", default=["replay", "closed"])
    p.add_argument("--executor", choices=("process", "ray"), default="process")
    p.add_argument("--policy", choices=("constant", "bc"), default="constant",
                   help="the constant merge policy (default) or BC trained as safeopt sweep trains it")
    p.add_argument("--pin-cpus", action="store_true", help="with Ray: bind actor i to CPU i")
    p.add_argument("--goal", action="store_true",
                   help="the goals' setting: --policy bc --merges 0 --executor ray, and the projection of 100 trials")
    args = p.parse_args()
    if args.goal:
        args.policy, args.merges, args.executor = "bc", 0, "ray"
    return args


def main() -> int:
    args = _parse()
    from safeopt.merge.bc import split_by_merge
    from safeopt.merge.data import load_merges, locate_data
    from safeopt.sweep.config import parse_config

    once, load = {}, [os.getloadavg()[0]]
    if args.executor == "ray":
        from safeopt.sweep.executors import start_local_ray

        t0 = time.perf_counter()
        start_local_ray(2)
        once["local Ray's start"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    merges = load_merges(locate_data(args.data))
    once["data"] = time.perf_counter() - t0
    holds = list(range(5, 5 * args.trials, 5))[: args.trials - 1]  # plus trial 0, the defaults
    sweep = {"filter": "qp-assist", "traffic": args.traffic, "epochs": 85}
    if args.merges:
        sweep["max_merges"] = args.merges
    config = parse_config({"sweep": sweep, "space": {"qp.seek_hold": {"values": holds}}})
    split = split_by_merge([m.merge_id for m in merges], fractions=config.fractions, seed=config.split_seed)
    context, policies, once["start-up"], what = _start_up(args, config, merges, split)
    print(f"{args.executor}; start-up: {what}: {once['start-up']:.1f} s wall; "
          f"{len(context.train_ids)} selection merges, {len(context.test_ids)} test merges, "
          f"{len(args.traffic)} traffic modes")
    sides = {}
    for workers in (1, 2):
        s = sides[workers] = _side(args, workers, config, context, policies)
        n = len(s["frame"])
        load.append(os.getloadavg()[0])
        print(f"{workers} worker(s): {n} trials ({n * len(args.traffic)} tasks) in {s['wall']:.1f} s wall "
              f"(workers' start before it: {s['start']:.1f} s) = {n / s['wall']:.4f} trials/s; "
              f"{s['cpu'] / n:.2f} CPU s per trial; utilisation {s['cpu'] / (s['wall'] * workers):.2f}")
    if args.executor == "ray":
        import ray

        ray.shutdown()
    _report(args, sides, once, context)
    print(f"{os.cpu_count()} CPUs; 1-min load average {', '.join(f'{x:.1f}' for x in load)} before / after each side")
    return 0


if __name__ == "__main__":
    sys.exit(main())
