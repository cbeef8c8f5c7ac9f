"""The rule of ``backend="auto"`` measured: ``ipm`` against Clarabel on small and mid-sized flow LPs.

    python benchmarks/lp_auto.py                 # N = 2, 3, 4, 5, 6, 8, 12 gridworlds, 7 repeats
    python benchmarks/lp_auto.py --sizes 3 5 8 --repeats 5

For each N: the SSP occupancy LP of an N x N gridworld (``min c . mu`` over the flow polytope, ``c``
random in [1, 2], right-hand side scaled to max 1), solved by ``backend="ipm"`` and ``backend="clarabel"``
in the same run, interleaved call by call. Columns: the number of variables ``n``, the median CPU time
per solve (``time.process_time``, certificate included: the figure least disturbed by other jobs on a
shared machine), the ratio ``ipm / clarabel`` (below 1: ``ipm`` is faster), what ``auto`` picks
(:func:`safeopt.solvers.choose_backend`) and how many times safeopt certified each answer (always 1).

The threshold :data:`safeopt.solvers.AUTO_IPM_MIN_VARIABLES` was chosen on these synthetic LPs, not on
the imitation or planning LPs the tests and docs report.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the checkout, when safeopt is not installed

from safeopt.envs.gridworld import GridWorld  # noqa: E402
from safeopt.mdp.occupancy import flow_constraints  # noqa: E402
from safeopt.solvers import (  # noqa: E402
    LinearProgram,
    certification,  # noqa: E402
    choose_backend,
    rhs_scale,
    solve_lp,
)


def _lp(n: int, rng: np.random.Generator) -> LinearProgram:
    grid = GridWorld(n, n)
    flow = flow_constraints(grid.to_mdp(grid.random_reward(rng)))
    return LinearProgram(rng.uniform(1.0, 2.0, flow.n_variables), A_eq=flow.A_eq,
                         b_eq=flow.b_eq / rhs_scale(flow.b_eq))


def _cpu(lp: LinearProgram, backend: str, calls: list) -> float:
    t0 = time.process_time()
    solve_lp(lp, backend=backend)
    return time.process_time() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[2, 3, 4, 5, 6, 8, 12])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    calls: list = []
    real = certification.certify

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    certification.certify = counting
    rng = np.random.default_rng(0)
    print("| N | n | ipm cpu ms | clarabel cpu ms | ipm / clarabel | auto picks | certified per solve |")
    print("|---|---|---|---|---|---|---|")
    for n in args.sizes:
        lp = _lp(n, rng)
        for b in ("ipm", "clarabel"):  # warm-up: imports, CHOLMOD's symbolic analysis
            solve_lp(lp, backend=b)
        times = {"ipm": [], "clarabel": []}
        calls.clear()
        for _ in range(args.repeats):
            for b in times:
                times[b].append(_cpu(lp, b, calls))
        med = {b: statistics.median(t) for b, t in times.items()}
        per = len(calls) / (2 * args.repeats)
        print(f"| {n} | {lp.n} | {1e3 * med['ipm']:.2f} | {1e3 * med['clarabel']:.2f} | "
              f"{med['ipm'] / med['clarabel']:.2f} | {choose_backend(lp)} | {per:g} |")
    certification.certify = real
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
