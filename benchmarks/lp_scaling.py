"""How planning (and imitation) LPs scale on N x N gridworlds: one command, one table.

    python benchmarks/lp_scaling.py                      # N = 5, 20, 50, 100, 200
    python benchmarks/lp_scaling.py --sizes 5 20 50 --timeout 60

For each N: model build, value iteration, policy evaluation, and the SSP dual (occupancy) LP on
every backend, each in a fresh child process (so peak memory is that job's own) with a timeout.
Columns: build_s (model or LP construction), solve_s (time inside the backend, cvxpy's compile
included), total_s (the whole call: build, solve, safeopt's certificate), peak_MB (child's peak
RSS minus its RSS after imports), x_VI (total_s / value iteration's at the same N) and x_cvxpy
(total_s / cvxpy+Clarabel's at the same N), all measured in the same run. The
imitation LPs (identity and 16 random features) are added from ``benchmarks/imitation_lps.py`` when it
is present.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _grid_mdp(N: int, seed: int = 0):
    from safeopt.envs import GridWorld

    g = GridWorld(N, N)
    return g.to_mdp(g.random_reward(np.random.default_rng(seed)))


def job_build(N: int) -> dict:
    t0 = time.perf_counter()
    mdp = _grid_mdp(N)
    return {"build_s": time.perf_counter() - t0, "solve_s": 0.0, "info": f"S={mdp.n_states}, nnz={mdp.P.nnz}"}


def job_value_iteration(N: int) -> dict:
    from safeopt.mdp import value_iteration

    mdp = _grid_mdp(N)
    t0 = time.perf_counter()
    res = value_iteration(mdp, tol=1e-6)
    return {"build_s": 0.0, "solve_s": time.perf_counter() - t0, "info": f"{res.iterations} it, bound {res.bound:.1e}"}


def job_policy_evaluation(N: int) -> dict:
    from safeopt.mdp import policy_evaluation, proper_policy

    mdp = _grid_mdp(N)
    pi = proper_policy(mdp)
    t0 = time.perf_counter()
    policy_evaluation(mdp, pi)
    return {"build_s": 0.0, "solve_s": time.perf_counter() - t0, "info": ""}


def job_dual_lp(N: int, backend: str) -> dict:
    from safeopt.mdp import solve_dual_lp
    from safeopt.mdp.lp import dual_lp

    mdp = _grid_mdp(N)
    t0 = time.perf_counter()
    dual_lp(mdp)
    build = time.perf_counter() - t0
    opts = {"solver": "CLARABEL"} if backend == "cvxpy" else {}
    t0 = time.perf_counter()
    res = solve_dual_lp(mdp, backend=backend, **opts)
    total = time.perf_counter() - t0
    s = res.solution
    return {"build_s": build, "solve_s": s.wall_time, "total_s": total,
            "info": f"gap {s.duality_gap:.1e}, pres {s.primal_residual:.1e}, dres {s.dual_residual:.1e}"}


def _child(conn, fn, args):
    base = _rss_mb()
    try:
        out = fn(*args)
        out["peak_MB"] = _rss_mb() - base
        conn.send(("ok", out))
    except Exception as exc:  # reported in the table, never hidden
        conn.send(("error", f"{type(exc).__name__}: {str(exc)[:80]}"))
    finally:
        conn.close()


def run_job(fn, args, timeout: float) -> dict:
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_child, args=(child, fn, args))
    t0 = time.perf_counter()
    p.start()
    child.close()
    if parent.poll(timeout):
        kind, payload = parent.recv()
    else:
        kind, payload = "timeout", f"> {timeout:.0f} s"
        p.terminate()
    p.join()
    wall = time.perf_counter() - t0
    if kind != "ok":
        return {"status": kind, "info": payload, "total_s": float("nan"), "build_s": float("nan"),
                "solve_s": float("nan"), "peak_MB": float("nan"), "wall_s": wall}
    payload.setdefault("total_s", payload["build_s"] + payload["solve_s"])
    return {"status": "ok", **payload, "wall_s": wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[5, 20, 50, 100, 200])
    ap.add_argument("--backends", nargs="+", default=["structured", "ipm", "clarabel", "cvxpy", "highs"])
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per job (default 120)")
    ap.add_argument("--no-imitation", action="store_true", help="skip the imitation-LP rows")
    args = ap.parse_args(argv)

    # import once in the parent so that forked children do not time first imports
    import clarabel  # noqa: F401
    import cvxpy  # noqa: F401
    import scipy.optimize  # noqa: F401

    import safeopt.envs  # noqa: F401
    import safeopt.mdp  # noqa: F401

    imitation_jobs = []
    if not args.no_imitation:
        try:
            import imitation_lps  # benchmarks/imitation_lps.py
        except ImportError:
            imitation_lps = None
        if imitation_lps is not None and hasattr(imitation_lps, "jobs"):
            imitation_jobs = imitation_lps.jobs(args.backends)

    rows = []
    for N in args.sizes:
        jobs = [("model build", "-", job_build, (N,)),
                ("value iteration", "-", job_value_iteration, (N,)),
                ("policy evaluation", "-", job_policy_evaluation, (N,))]
        jobs += [("dual LP (SSP planning)", b, job_dual_lp, (N, b)) for b in args.backends]
        jobs += [(name, b, fn, (N, *extra)) for name, b, fn, extra in imitation_jobs]
        for name, backend, fn, fargs in jobs:
            r = run_job(fn, fargs, args.timeout)
            rows.append({"N": N, "S": N * N, "job": name, "backend": backend, **r})
            print(f"  N={N:4d} {name:28s} {backend:10s} {r['status']:8s} total {r['total_s']:.3f} s", flush=True,
                  file=sys.stderr)

    # ratios against baselines measured in this same run
    for r in rows:
        same = [q for q in rows if q["N"] == r["N"]]
        vi = next((q["total_s"] for q in same if q["job"] == "value iteration"), float("nan"))
        lp_job = r["job"] if r["backend"] != "-" else "dual LP (SSP planning)"
        cv = next((q["total_s"] for q in same if q["job"] == lp_job and q["backend"] == "cvxpy"), float("nan"))
        r["x_VI"] = r["total_s"] / vi
        r["x_cvxpy"] = r["total_s"] / cv

    cols = ["N", "S", "job", "backend", "status", "build_s", "solve_s", "total_s", "peak_MB", "x_VI", "x_cvxpy",
            "info"]

    def fmt(v):
        if isinstance(v, float):
            return "-" if v != v else f"{v:.3g}"
        return str(v)

    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |")
    print("\nx_VI: total time / value iteration's at the same N; x_cvxpy: / cvxpy+Clarabel's on the same LP "
          "(for model build, VI and evaluation: / the planning LP's). Same run, same machine.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
