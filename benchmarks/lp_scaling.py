"""How planning (and imitation) LPs scale on N x N gridworlds: one command, one table.

    python benchmarks/lp_scaling.py                      # N = 5, 20, 50, 100, 200
    python benchmarks/lp_scaling.py --sizes 5 20 50 --timeout 60
    python benchmarks/lp_scaling.py --sizes 100 200 300 500 --backends structured ipm cvxpy --timeout 300
    python benchmarks/lp_scaling.py --sizes 100 200 --backends ipm --no-imitation --threads 1 2

For each N: model build, value iteration, policy evaluation, and the SSP dual (occupancy) LP on
every backend, each in a fresh child process (so peak memory is that job's own) with a timeout.
Columns, all measured in the same run:

* build_s (model or LP construction), solve_s (time inside the backend, cvxpy's compile included),
  total_s (the whole call: build, solve, safeopt's certificate);
* cpu_s: CPU time (user + system, all threads) of what total_s times, else of the whole job; on a
  loaded machine the closest figure to the time on an idle one;
* iters: interior-point iterations (``+`` between the LPs of one call), or policy improvements for
  ``structured``; gap: the largest scaled duality gap safeopt recomputed;
* peak_MB: the child's peak RSS minus its RSS after imports;
* x_VI, x_PE, x_cvxpy: total_s / value iteration's, / one policy evaluation's, / cvxpy+Clarabel's on
  the same LP at the same N (``-`` when cvxpy did not finish: its row shows the timeout).

The imitation LPs (identity and 16 random features) are added from ``benchmarks/imitation_lps.py`` on
exactly the backends asked for (``structured`` runs the imitation LPs' ``auto`` path, ``ipm`` every LP on
the IPM, ``cvxpy`` the textbook baseline under ``--baseline-timeout``). With ``random16`` on ``structured``
or ``ipm`` a row ``imitation l1 (random16), two-stage tie-break`` times issue 18's fallback: the same LP
with the two-stage tie-break forced (the l1 LP, then the face LP; ``info`` gives each stage's seconds and
iterations, and whether the face LP was warm-started). ``--threads`` runs every ipm/auto
job once per BLAS thread count (``$SAFEOPT_IPM_THREADS``); the load average is printed before and after
the table. The last two tables: the fitted exponent ``b`` of ``time ~ S^b`` per job, and issue 18's goals
(N = 300: each LP <= 20 s; N = 500: <= 90 s and <= 4 GB; the fallback two-stage tie-break at N = 100:
<= 2 s) against this run.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parent.parent))  # the checkout, when safeopt is not installed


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
    t0, c0 = time.perf_counter(), time.process_time()
    res = solve_dual_lp(mdp, backend=backend, **opts)
    total, cpu = time.perf_counter() - t0, time.process_time() - c0
    s, w = res.solution, res.weighted
    return {"build_s": build, "solve_s": s.wall_time, "total_s": total, "cpu_s": cpu, "iters": s.iterations,
            "gap": max(s.duality_gap, w.duality_gap),
            "info": f"pres {max(s.primal_residual, w.primal_residual):.1e}, "
                    f"dres {max(s.dual_residual, w.dual_residual):.1e}, repairs {res.repairs}"}


def _with_threads(fn, threads):
    """``fn`` run with ``$SAFEOPT_IPM_THREADS = threads`` (in the child process only)."""
    def run(*args):
        if threads is not None:
            os.environ["SAFEOPT_IPM_THREADS"] = str(threads)
        return fn(*args)
    return run


def _cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def _child(conn, fn, args):
    base, cpu0 = _rss_mb(), _cpu_s()
    try:
        out = fn(*args)
        out["peak_MB"] = _rss_mb() - base
        out.setdefault("cpu_s", _cpu_s() - cpu0)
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
                "solve_s": float("nan"), "peak_MB": float("nan"), "cpu_s": float("nan"), "wall_s": wall}
    payload.setdefault("total_s", payload["build_s"] + payload["solve_s"])
    return {"status": "ok", **payload, "wall_s": wall}


def _add_ratios(rows) -> None:
    """x_VI, x_PE and x_cvxpy of every row, against the baselines at the same N in this run."""
    for r in rows:
        same = [q for q in rows if q["N"] == r["N"]]
        vi = next((q["total_s"] for q in same if q["job"] == "value iteration"), float("nan"))
        pe = next((q["total_s"] for q in same if q["job"] == "policy evaluation"), float("nan"))
        lp_job = r["job"] if r["backend"] != "-" else "dual LP (SSP planning)"
        cv = next((q["total_s"] for q in same if q["job"] == lp_job and q["backend"] == "cvxpy"), float("nan"))
        r["x_VI"] = r["total_s"] / vi
        r["x_PE"] = r["total_s"] / pe
        r["x_cvxpy"] = r["total_s"] / cv


def _table(rows) -> str:
    cols = ["N", "S", "job", "backend", "status", "build_s", "solve_s", "total_s", "cpu_s", "iters", "peak_MB", "gap",
            "x_VI", "x_PE", "x_cvxpy", "info"]

    def fmt(v):
        if isinstance(v, float):
            return "-" if v != v else f"{v:.3g}"
        return str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    lines.append("\nx_VI, x_PE: total time / value iteration's, / one policy evaluation's at the same N; x_cvxpy: / "
                 "cvxpy+Clarabel's on the same LP (for model build, VI and evaluation: / the planning LP's). Same "
                 "run, same machine.")
    return "\n".join(lines)


def fitted_exponents(rows) -> str:
    """``b`` of the least-squares fit ``log total_s = a + b log S`` per (job, backend) over the sizes where
    the job finished (at least two), as a small table; also on cpu_s."""
    lines = ["| job | backend | sizes N | exponent b (total_s ~ S^b) | b on cpu_s |", "|---|---|---|---|---|"]
    keys = dict.fromkeys((r["job"], r["backend"]) for r in rows)
    for job, backend in keys:
        ok = [r for r in rows if (r["job"], r["backend"]) == (job, backend) and r["status"] == "ok"
              and r["total_s"] > 0]
        if len({r["N"] for r in ok}) < 2:
            continue
        logS = np.log([r["S"] for r in ok])
        b = np.polyfit(logS, np.log([r["total_s"] for r in ok]), 1)[0]
        bc = np.polyfit(logS, np.log([max(r.get("cpu_s", np.nan), 1e-9) for r in ok]), 1)[0]
        lines.append(f"| {job} | {backend} | {' '.join(str(r['N']) for r in ok)} | {b:.2f} | {bc:.2f} |")
    return "\n".join(lines)


#: issue 18's goals: N -> (seconds per LP, peak MB); the LPs: the planning LP and the 16-feature imitation LP
GOALS = {300: (20.0, None), 500: (90.0, 4096.0)}
GOAL_JOBS = ("dual LP (SSP planning)", "imitation l1 (random16)")
#: issue 18's goal for the fallback two-stage tie-break (the 16-feature imitation LP with the two-stage path
#: forced, ``imitation_lps.TWO_STAGE_JOB``): N -> seconds for the whole call
FALLBACK_GOALS = {100: 2.0}
FALLBACK_JOB = "imitation l1 (random16), two-stage tie-break"


def goal_lines(rows) -> str:
    """Each goal of :data:`GOALS` against the rows at that N (every backend that ran the LP): wall and CPU
    time, peak memory, the certificate's gap, and whether the wall time meets it in this run."""
    lines = ["| N | LP | backend | goal | total_s | cpu_s | peak_MB | gap | met (wall, this run) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["job"] == FALLBACK_JOB and r["N"] in FALLBACK_GOALS:
            secs, mb = FALLBACK_GOALS[r["N"]], None
        elif r["N"] in GOALS and r["job"] in GOAL_JOBS:
            secs, mb = GOALS[r["N"]]
        else:
            continue
        goal = f"<= {secs:g} s" + (f", <= {mb:g} MB" if mb else "")
        ok = r["status"] == "ok" and r["total_s"] <= secs and (mb is None or r["peak_MB"] <= mb)
        met = "yes" if ok else ("no" if r["status"] == "ok" else r["status"])
        cpu, gap = r.get("cpu_s", float("nan")), r.get("gap", float("nan"))
        lines.append(f"| {r['N']} | {r['job']} | {r['backend']} | {goal} | {r['total_s']:.3g} | {cpu:.3g} | "
                     f"{r['peak_MB']:.4g} | {gap:.2g} | {met} |")
    return "\n".join(lines) if len(lines) > 2 else ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[5, 20, 50, 100, 200])
    ap.add_argument("--backends", nargs="+", default=["structured", "ipm", "clarabel", "cvxpy", "highs"])
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per job (default 120)")
    ap.add_argument("--baseline-timeout", type=float, default=None,
                    help="seconds per cvxpy job (default: --timeout)")
    ap.add_argument("--no-imitation", action="store_true", help="skip the imitation-LP rows")
    ap.add_argument("--no-vi", action="store_true", help="skip value iteration (slow at N >= 300; no x_VI)")
    ap.add_argument("--no-fallback", action="store_true",
                    help="skip the fallback two-stage tie-break rows (imitation l1 (random16), two-stage tie-break)")
    ap.add_argument("--features", nargs="+", default=["identity", "random16"], help="imitation LPs to run")
    ap.add_argument("--threads", type=int, nargs="+", default=[1],
                    help="BLAS thread counts for the ipm/auto jobs (default 1)")
    args = ap.parse_args(argv)
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}; {os.cpu_count()} cores",
          flush=True)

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
            imitation_jobs = [j for j in imitation_lps.jobs(args.backends)
                              if any(f"({f})" in j[0] for f in args.features)
                              and not (args.no_fallback and j[0] == FALLBACK_JOB)]

    rows = []
    for N in args.sizes:
        jobs = [("model build", "-", job_build, (N,)),
                ("value iteration", "-", job_value_iteration, (N,)),
                ("policy evaluation", "-", job_policy_evaluation, (N,))]
        if args.no_vi:
            jobs.pop(1)
        jobs += [("dual LP (SSP planning)", b, job_dual_lp, (N, b)) for b in args.backends]
        jobs += [(name, b, fn, (N, *extra)) for name, b, fn, extra in imitation_jobs]
        jobs = [(name, b if len(args.threads) == 1 or b not in ("ipm", "auto") else f"{b} t{t}",
                 _with_threads(fn, t), fargs)
                for name, b, fn, fargs in jobs for t in (args.threads if b in ("ipm", "auto") else [None])]
        for name, backend, fn, fargs in jobs:
            limit = args.baseline_timeout if backend == "cvxpy" and args.baseline_timeout else args.timeout
            r = run_job(fn, fargs, limit)
            rows.append({"N": N, "S": N * N, "job": name, "backend": backend, **r})
            print(f"  N={N:4d} {name:28s} {backend:10s} {r['status']:8s} total {r['total_s']:.3f} s", flush=True,
                  file=sys.stderr)

    _add_ratios(rows)
    print(_table(rows))
    print(fitted_exponents(rows))
    print(goal_lines(rows))
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
