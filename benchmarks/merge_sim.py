"""Simulation speed: the world of tracks (replay and closed traffic) against the slot simulator it
replaced, measured in the same run.

The slot simulator is the one of an earlier commit (default: the last commit before the world of
tracks), exported with ``git archive`` into a temporary folder and run in a subprocess, so no copy of
the old code lives in the repository. Both sides run the same policy (a smooth numpy function of the
BC features, so that no network training is timed), alone and through the rule-based filter, on
the same merges, each with one BLAS thread. The figure is episode steps per second (the sum over
episodes of the actions taken, divided by the time of the run, building the traffic included), in
process CPU time (the figure to compare on a shared machine) and in wall time, each the best of
``--repeat`` rounds; the rounds alternate old and new, so a change of the machine's load hits both
sides alike. The ratios are new / old.

    python benchmarks/merge_sim.py [--data DIR] [--old-commit REV] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The last commit with the slot simulator (``safeopt.merge.neighbours``, five slots).
OLD_COMMIT = "f9873cf"

POLICY = """
import numpy as np
def policy(f):
    return np.stack([-0.004 * (f[:, 0] - 50.0) - 0.05, 0.1 * f[:, 2] + 0.01 * f[:, 3]], axis=1)
"""

OLD_SCRIPT = POLICY + """
import json, sys, time
from safeopt.merge.data import load_merges
from safeopt.merge.filters.rule import RuleBasedFilter
from safeopt.merge.sim import SimConfig, recorded_traffic, simulate
merges = load_merges(sys.argv[1])
out = {}
for traffic in ("replay", "reactive"):
    for flt in (None, "rule"):
        t, c = time.perf_counter(), time.process_time()
        rec = recorded_traffic(merges)
        build = time.process_time() - c
        ro = simulate(rec, policy, safety_filter=RuleBasedFilter() if flt else None,
                      config=SimConfig(traffic=traffic, neighbours="pool"))
        out[f"{traffic}{'+rule' if flt else ''}"] = {"seconds": time.perf_counter() - t,
                                                     "cpu": time.process_time() - c, "build_cpu": build,
                                                     "steps": int(ro.steps.sum())}
print(json.dumps(out))
"""

NEW_SCRIPT = POLICY + """
import json, sys, time
from safeopt.merge.data import load_merges
from safeopt.merge.filters.rule import RuleBasedFilter
from safeopt.merge.sim import simulate
from safeopt.merge.world.tracks import build_tracks
from safeopt.merge.world.traffic import WorldConfig, episode_world
merges = load_merges(sys.argv[1])
out = {}
for traffic in ("replay", "closed"):
    for flt in (None, "rule"):
        t, c = time.perf_counter(), time.process_time()
        world = episode_world(build_tracks(merges), merges, WorldConfig(traffic=traffic))
        build = time.process_time() - c
        ro = simulate(world, policy, safety_filter=RuleBasedFilter() if flt else None)
        out[f"{traffic}{'+rule' if flt else ''}"] = {"seconds": time.perf_counter() - t,
                                                     "cpu": time.process_time() - c, "build_cpu": build,
                                                     "steps": int(ro.steps.sum())}
print(json.dumps(out))
"""


def _run(code: str, path: Path, data: str) -> dict:
    """One round of ``code`` in a subprocess on the package in ``path``: {case: seconds, cpu, steps}."""
    env = dict(os.environ, PYTHONPATH=str(path), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    res = subprocess.run([sys.executable, "-c", code, data], cwd=path, env=env, capture_output=True,
                         text=True, check=False)
    if res.returncode != 0:
        raise SystemExit(f"benchmark subprocess failed in {path}:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _best(rounds: list[dict]) -> dict:
    """Per case, the fewest wall and CPU seconds over the rounds (the steps are the same in each)."""
    return {k: {"steps": rounds[0][k]["steps"], **{f: min(r[k][f] for r in rounds) for f in ("seconds", "cpu",
                                                                                           "build_cpu")}}
            for k in rounds[0]}


def _export(commit: str, dest: Path) -> Path:
    archive = dest / "old.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", "-o", str(archive), commit, "safeopt"],
                   check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(dest / "old", filter="data")
    return dest / "old"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(ROOT.parent / "shared/ngsim/us101-merges"), help="merge data folder")
    ap.add_argument("--old-commit", default=OLD_COMMIT, help=f"commit of the slot simulator (default {OLD_COMMIT})")
    ap.add_argument("--repeat", type=int, default=3, help="alternating rounds, the best is kept (default 3)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    olds, news = [], []
    with tempfile.TemporaryDirectory() as tmp:
        old_root = _export(args.old_commit, Path(tmp))
        for _ in range(args.repeat):  # alternate, so that a change of load hits both sides
            olds.append(_run(OLD_SCRIPT, old_root, args.data))
            news.append(_run(NEW_SCRIPT, ROOT, args.data))
    old, new = _best(olds), _best(news)
    print(f"episode steps per second, best of {args.repeat} alternating rounds (one BLAS thread each; building "
          "the traffic included)")
    print(f"{'run':<24}{'steps':>7}{'CPU s':>7}{'build':>7}{'wall s':>8}{'steps/CPU s':>12}{'steps/wall s':>13}"
          f"{'sim only':>10}")
    rows = [(f"slots {k}", v) for k, v in old.items()] + [(f"world {k}", v) for k, v in new.items()]
    for name, v in rows:
        sim = v["steps"] / max(v["cpu"] - v["build_cpu"], 1e-9)
        print(f"{name:<24}{v['steps']:>7}{v['cpu']:>7.2f}{v['build_cpu']:>7.2f}{v['seconds']:>8.2f}"
              f"{v['steps'] / v['cpu']:>12.0f}{v['steps'] / v['seconds']:>13.0f}{sim:>10.0f}")
    print("(build: CPU s of building the traffic; sim only: steps per CPU s of the simulation alone)")
    for a, b in (("closed", "reactive"), ("closed+rule", "reactive+rule"), ("replay", "replay"),
                 ("replay+rule", "replay+rule")):
        cpu = (new[a]["steps"] / new[a]["cpu"]) / (old[b]["steps"] / old[b]["cpu"])
        wall = (new[a]["steps"] / new[a]["seconds"]) / (old[b]["steps"] / old[b]["seconds"])
        print(f"ratio world {a} / slots {b}: {cpu:.2f} in CPU time, {wall:.2f} in wall time")
    print(f"(total {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
