"""The simulator's batch without its ended episodes against the whole batch, measured in the same run.

:class:`safeopt.merge.sim.ClosedLoop` drops the episodes that have ended from its batch once a third of
it has ended, where the filter can follow (``select``); a filter without ``select`` keeps the batch whole
to the last episode's end. Both sides here run the same filter (``--filter``, default qp-merge, the
recommended one) and the same policy (a smooth numpy function of the BC features, so that no network
training is timed) on the same world (every merge, or ``--merges N`` of them, spread over the 280), in
each traffic mode: the whole-batch side wraps the filter in an object without ``select``. Printed per
traffic mode: process CPU s and wall s (each the best of ``--repeat`` rounds; the rounds alternate the
two sides, so a change of the machine's load hits both alike), the ratio whole / dropped, the share of
the batch's episode-states that were still running, and whether the rollouts are identical (every
field). Run it on an otherwise idle machine.

    python benchmarks/batch_compaction.py [--data DIR] [--filter qp-merge] [--merges 0] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import fields
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def policy(f: np.ndarray) -> np.ndarray:
    """A smooth merge policy of the BC features (ft/frame): towards the lane line, at about the speed."""
    return np.stack([-0.004 * (f[:, 0] - 50.0) - 0.05, 0.1 * f[:, 2] + 0.01 * f[:, 3]], axis=1)


class WholeBatch:
    """``inner`` without ``select``: the simulator keeps its batch whole."""

    def __init__(self, inner) -> None:
        self.inner, self.name = inner, inner.name

    def reset(self, n: int) -> None:
        self.inner.reset(n)

    def __call__(self, scene, a_bc):
        return self.inner(scene, a_bc)

    def statistics(self):
        return self.inner.statistics()


def _same(a, b) -> bool:
    for f in fields(a):
        if f.name == "wall_seconds":
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        pairs = [(x[k], y[k]) for k in x] if isinstance(x, dict) else [(x, y)]
        for p, q in pairs:
            p, q = np.asarray(p), np.asarray(q)
            if not np.array_equal(p, q, equal_nan=p.dtype.kind == "f"):
                return False
    return True


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=None, help="merge data folder (default: safeopt's search)")
    ap.add_argument("--filter", default="qp-merge", help="a registered filter (default qp-merge)")
    ap.add_argument("--merges", type=int, default=0, help="simulate N merges spread over all (0: every merge)")
    ap.add_argument("--repeat", type=int, default=3, help="alternating rounds, the best is kept (default 3)")
    args = ap.parse_args()
    from safeopt.merge.data import load_merges, locate_data
    from safeopt.merge.filters.registry import make_filter
    from safeopt.merge.sim import simulate
    from safeopt.merge.world.tracks import build_tracks
    from safeopt.merge.world.traffic import WorldConfig, episode_world

    merges = load_merges(locate_data(args.data))
    tracks = build_tracks(merges)
    index = None if args.merges <= 0 else np.linspace(0, len(merges) - 1, args.merges).round().astype(int)
    print(f"{args.filter}, {len(merges) if index is None else index.size} merges, best of {args.repeat} "
          f"alternating rounds; load average {os.getloadavg()[0]:.2f}")
    # the one-time costs (imports, the solver's compiled kernels) before any timed run
    simulate(episode_world(tracks, merges, WorldConfig(), merge_index=[0, 1]), policy,
             safety_filter=make_filter(args.filter))
    for traffic in ("replay", "closed"):
        world = episode_world(tracks, merges, WorldConfig(traffic=traffic), merge_index=index)
        best = {"dropped": (np.inf, np.inf), "whole": (np.inf, np.inf)}
        runs, running = {}, 0.0
        for _ in range(args.repeat):
            for side in ("dropped", "whole"):
                flt = make_filter(args.filter)
                flt = flt if side == "dropped" else WholeBatch(flt)
                t, c = time.perf_counter(), time.process_time()
                runs[side] = simulate(world, policy, safety_filter=flt)
                c, t = time.process_time() - c, time.perf_counter() - t
                best[side] = (min(best[side][0], c), min(best[side][1], t))
                if side == "whole":
                    running = flt.statistics().steps
        share = (runs["dropped"].steps + 1).sum() / max(running, 1)
        (cd, wd), (cw, ww) = best["dropped"], best["whole"]
        same = _same(runs["dropped"], runs["whole"])
        print(f"{traffic}: batch without its ended episodes {cd:.2f} CPU s / {wd:.2f} wall s; whole batch "
              f"{cw:.2f} / {ww:.2f}; ratio whole / dropped {cw / cd:.2f} (CPU), {ww / wd:.2f} (wall); running "
              f"episode-states {share:.0%} of the whole batch's; rollouts identical: {same}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
