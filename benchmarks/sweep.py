"""Sweep throughput: the same trials with 1 worker and with 2, measured in the same run; the speed-up of
2 over 1, the CPU time per trial and the CPU utilisation.

Each side runs the same trials (qp-assist, ``--trials`` settings of ``qp.seek_hold``) over the same
``--merges`` selection merges of the real NGSIM data, in a fresh results store, on the same executor
(``--executor process``, the default, or ``ray``); the policy is the constant merge policy of
``safeopt.testing`` (``--policy constant``, the default: no network is trained) or BC trained as a
sweep trains it (``--policy bc``, timed as a one-time cost). The shared context (tracks, worlds) is built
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

The last lines project the scale goal (100 trials x the traffic modes over the selection merges,
``--executor ray --workers 2``, each worker on its own core): what a sweep runs once, measured here
(the data, BC, the shared context, Ray's and the workers' start, the held-out runs of 3 BC seeds: one
measured, times 3, and 2 more BC trainings) plus ceil(100 / 2) trials of the measured CPU s each.
``--goal`` is the goals' setting: BC as a sweep trains it, every selection merge, Ray (on an idle
machine: the one command that prints both goals' figures).

    python benchmarks/sweep.py [--data DIR] [--trials 8] [--merges 40] [--traffic replay closed]
                               [--executor process] [--policy constant] [--goal]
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


def _policy(args, merges, config):
    """``(policy, what, CPU s)``: the constant merge policy, or BC trained as ``safeopt sweep`` trains it
    (the config's epochs and seed, the split's fractions; timed, as a sweep pays it once)."""
    if args.policy == "constant":
        from safeopt.testing import ConstantMergePolicy

        return ConstantMergePolicy(-0.3, 4.0), "the constant merge policy", 0.0
    from safeopt.merge.bc import BCConfig, train_bc

    t0 = time.process_time()
    bc = train_bc(merges, BCConfig(epochs=config.epochs, seed=config.seed, fractions=config.fractions))
    return bc.policy, f"BC ({config.epochs} epochs, seed {config.seed})", time.process_time() - t0


def _projection(args, sides, once: dict, context, policy) -> None:
    """The goal's estimate: 100 trials x the traffic modes on the selection merges with 2 workers, each
    on its own core: what runs once (measured here) + ceil(100 / 2) trials of the measured CPU s each."""
    from safeopt.sweep.heldout import held_out

    t0 = time.process_time()
    held_out(context, 0, {}, {0: policy}, log=lambda line: None)
    once["held-out runs, 3 BC seeds (one measured x 3)"] = 3 * (time.process_time() - t0)
    if args.policy == "bc":
        once["BC training of the 2 further held-out seeds"] = 2 * once["BC training"]
    once["2 workers' start (the 2-worker side's wall s outside trials)"] = max(sides[2]["wall"] - sides[2]["in_trials"],
                                                                               0.0)
    n = len(sides[1]["frame"])
    c = (sides[1]["trial_cpu"] + sides[2]["trial_cpu"]) / (2 * n)
    fixed = sum(once.values())
    total = fixed + math.ceil(100 / 2) * c
    print("once: " + "; ".join(f"{k} {v:.1f} s" for k, v in once.items()))
    print(f"projected 100 trials x {len(args.traffic)} traffic x {len(context.train_ids)} merges, 2 workers on 2 idle "
          f"cores: {fixed:.1f} s once + 50 x {c:.2f} CPU s = {total:.0f} s = {total / 60:.1f} min (goal: <= 10 min"
          f"{'' if args.policy == 'bc' and args.merges == 0 else '; this run is not the goal setting: use --goal'})")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=None)
    p.add_argument("--trials", type=int, default=8)
    p.add_argument("--merges", type=int, default=40, help="selection merges (0: all of the split's, as a sweep)")
    p.add_argument("--traffic", nargs="+", default=["replay", "closed"])
    p.add_argument("--executor", choices=("process", "ray"), default="process")
    p.add_argument("--policy", choices=("constant", "bc"), default="constant",
                   help="the constant merge policy (default) or BC trained as safeopt sweep trains it")
    p.add_argument("--goal", action="store_true",
                   help="the goals' setting: --policy bc --merges 0 --executor ray, and the projection of 100 trials")
    args = p.parse_args()
    if args.goal:
        args.policy, args.merges, args.executor = "bc", 0, "ray"

    from safeopt.merge.bc import split_by_merge
    from safeopt.merge.data import load_merges, locate_data
    from safeopt.sweep.config import parse_config
    from safeopt.sweep.store import TIMING
    from safeopt.sweep.trial import make_context

    once = {}
    t0 = time.process_time()
    merges = load_merges(locate_data(args.data))
    once["data"] = time.process_time() - t0
    holds = list(range(5, 5 * args.trials, 5))[: args.trials - 1]  # plus trial 0, the defaults
    sweep = {"filter": "qp-assist", "traffic": args.traffic, "epochs": 85}
    if args.merges:
        sweep["max_merges"] = args.merges
    config = parse_config({"sweep": sweep, "space": {"qp.seek_hold": {"values": holds}}})
    split = split_by_merge([m.merge_id for m in merges], fractions=config.fractions, seed=config.split_seed)
    policy, what, once["BC training"] = _policy(args, merges, config)
    t0 = time.process_time()
    context = make_context(config, merges, policy, split)
    once["shared context"] = time.process_time() - t0
    print(f"policy: {what}; shared context (tracks, worlds of {len(context.train_ids)} + {len(context.test_ids)} "
          f"merges, {len(args.traffic)} traffic): {once['shared context']:.1f} CPU s, once")
    if args.executor == "ray":
        from safeopt.sweep.executors import start_local_ray

        t0 = time.perf_counter()
        start_local_ray(2)
        once["local Ray start"] = time.perf_counter() - t0
        print(f"local Ray started in {once['local Ray start']:.1f} s wall, once")
    load = [os.getloadavg()[0]]
    sides = {}
    for workers in (1, 2):
        s = sides[workers] = _side(workers, args, config, context)
        n = len(s["frame"])
        print(f"{workers} worker(s), {args.executor}: {n} trials x {len(context.train_ids)} merges x "
              f"{len(args.traffic)} traffic in {s['wall']:.1f} s wall, {s['worker_cpu']:.1f} CPU s = "
              f"{n / s['wall']:.3f} trials/s; {s['trial_cpu'] / n:.2f} CPU s per trial; "
              f"utilisation {s['worker_cpu'] / (s['wall'] * workers):.2f}")
        load.append(os.getloadavg()[0])
    if args.executor == "ray":
        import ray

        ray.shutdown()
    one, two = sides[1], sides[2]
    same = one["frame"].drop(columns=list(TIMING)).equals(two["frame"].drop(columns=list(TIMING)))
    print(f"speed-up of 2 workers over 1: {one['wall'] / two['wall']:.2f} (goal >= 1.7 on an idle machine; results "
          f"identical: {same}; {os.cpu_count()} CPUs, 1-min load average {', '.join(f'{x:.1f}' for x in load)} "
          "before/between/after)")
    n = len(one["frame"])
    c = (one["trial_cpu"] + two["trial_cpu"]) / (2 * n)
    s1, s2 = (max(s["wall"] - s["in_trials"], 0.0) for s in (one, two))
    print(f"idle-machine estimate (one core per worker): ({s1:.1f} + {n} x {c:.2f}) / ({s2:.1f} + "
          f"{math.ceil(n / 2)} x {c:.2f}) = {(s1 + n * c) / (s2 + math.ceil(n / 2) * c):.2f}")
    _projection(args, sides, once, context, policy)
    return 0


if __name__ == "__main__":
    sys.exit(main())
