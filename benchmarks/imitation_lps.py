"""The imitation LPs on N x N gridworlds: safeopt's paths against cvxpy + Clarabel, measured in one run.

    python benchmarks/imitation_lps.py                          # N = 5, 20, 50, 100, 200, backend auto
    python benchmarks/imitation_lps.py --sizes 20 50 --backends auto cvxpy --timeout 120 --baseline-timeout 60
    python benchmarks/imitation_lps.py --programs conic --sizes 30 50     # exact MCE IRL and tabular GAIL

Instance per N: the episodic gridworld (slip 0.3) with a seeded random reward, the optimal expert (policy
iteration), 100 expert demonstrations and their empirical occupancy. Two LPs (issue 3):

* ``identity``: distribution matching (eq. 3.17), ``Phi = I``;
* ``random16``: the l1 minimax LP (eq. 4.10) with 16 random features in [0, 1].

Backends, exactly those of ``--backends`` (default ``auto``): ``auto`` (the least-length stage of the
shortest tie-break by policy iteration, the l1 LPs by safeopt's normal-equation IPM,
:mod:`safeopt.solvers.ipm_backend`, Clarabel as fallback), ``ipm`` (every LP on the IPM), ``clarabel``
(safeopt's LP layer, native Clarabel), ``highs`` (scipy HiGHS IPM), and ``cvxpy``, the baseline, only when
asked for (under ``--baseline-timeout``): the textbook model ``cp.norm1(Phi.T @ (mu - mu_hat))`` over the
flow constraints solved by cvxpy + Clarabel, with no tie-break (what the issue's 5 s / 150 s figures
measured).

Columns: ``first_s`` (the l1 LP: model build + solve + certificate; on the shortest-face-first path,
the restricted l1 LP), ``tie_s`` (the second LP's wall time: the face LP of the shortest-episode
tie-break, or on the shortest-face-first path the least-length planning LP; 0 for the baseline, which
has none), ``total_s`` (the whole call), ``x_cvxpy`` (``total_s`` / the baseline's at the same N and
features, same run), ``l1_opt``, ``regret``
(``J(expert) - J(pi)`` by exact policy evaluation), ``episode_length`` (of the returned policy, from d0)
and ``gap`` (the largest scaled duality gap of the LPs, recomputed by safeopt; for cvxpy, safeopt's
gap of the baseline's primal point against the dual of its constraints is not available: ``-``).

``--programs conic`` adds the rows of the two exponential-cone programs (exact max-causal-entropy IRL and
tabular GAIL, :mod:`conic_programs`): safeopt's certified Clarabel path against the textbook cvxpy model
(and, for MCE IRL, ``maxent_irl``), with ``x_cvxpy`` = ``total_s`` / the cvxpy row's at the same N.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

FEATURES = ("identity", "random16")
BACKENDS = ("auto", "ipm", "clarabel", "highs", "cvxpy")
#: what ``--backends`` of ``benchmarks/lp_scaling.py`` (planning backends) runs here: ``structured`` is the
#: imitation LPs' ``auto`` path (policy iteration for the least-length stage, the ipm for the l1 LP)
PLANNING_TO_IMITATION = {"structured": "auto"}


def _instance(N: int, seed: int = 0):
    from safeopt.envs import GridWorld
    from safeopt.imitation import empirical_occupancy, random_features, sample_trajectories
    from safeopt.mdp import policy_evaluation, policy_iteration

    rng = np.random.default_rng(seed)
    grid = GridWorld(N, N)
    mdp = grid.to_mdp(grid.random_reward(rng))
    expert = policy_iteration(mdp).policy  # exact; value iteration took 100+ s at N = 300 under load
    J_exp = float(mdp.d0 @ policy_evaluation(mdp, expert))
    mu_hat = empirical_occupancy(mdp, sample_trajectories(mdp, expert, 100, rng=rng))
    phi = random_features(np.random.default_rng(seed + 1), mdp, 16)
    return mdp, mu_hat, phi, J_exp


def _baseline_cvxpy(mdp, mu_hat, phi, features):
    """cvxpy + Clarabel on the textbook model; returns (mu, objective, seconds)."""
    import cvxpy as cp

    from safeopt.mdp import flow_constraints

    t0 = time.perf_counter()
    fl = flow_constraints(mdp)
    mh = mu_hat.ravel()[fl.pairs]
    mu = cp.Variable(fl.n_variables, nonneg=True)
    if features == "identity":
        objective = cp.norm1(mu - mh)
    else:
        PhiT = phi[fl.pairs].T.tocsr()
        objective = cp.norm1(PhiT @ mu - PhiT @ mh)
    prob = cp.Problem(cp.Minimize(objective), [fl.A_eq @ mu == fl.b_eq])
    prob.solve(solver="CLARABEL")
    if prob.status != "optimal":
        raise RuntimeError(f"cvxpy status {prob.status}")
    return fl.to_full(np.maximum(mu.value, 0.0)), float(prob.value), time.perf_counter() - t0


def job_imitation(N: int, features: str, backend: str, two_stage: bool = False) -> dict:
    """One benchmark cell (the ``lp_scaling.py`` harness runs it in a child process); ``two_stage``:
    the l1 LP with the two-stage ``"shortest"`` tie-break forced (``imitate_l1(..., two_stage=True)``, the
    path taken when the least-length face holds no l1 optimum)."""
    from safeopt.imitation import distribution_matching, imitate_l1
    from safeopt.imitation.occupancy_lp import extract_policy
    from safeopt.mdp import policy_evaluation

    t0 = time.perf_counter()
    mdp, mu_hat, phi, J_exp = _instance(N)
    build = time.perf_counter() - t0
    if backend == "cvxpy":
        mu, obj, first = _baseline_cvxpy(mdp, mu_hat, phi, features)
        pi, ev, _ = extract_policy(mdp, mu)
        regret = J_exp - float(mdp.d0 @ policy_evaluation(mdp, pi))
        return {"build_s": build, "solve_s": first, "total_s": first, "first_s": first, "tie_s": 0.0,
                "l1_opt": obj, "regret": regret, "episode_length": ev.episode_length, "gap": float("nan"),
                "info": "cvxpy+CLARABEL, no tie-break"}
    t1, c1 = time.perf_counter(), time.process_time()
    if features == "identity":
        res = distribution_matching(mdp, mu_hat, backend=backend)
    else:
        res = imitate_l1(mdp, mu_hat, phi, backend=backend, two_stage=two_stage)
    total, cpu = time.perf_counter() - t1, time.process_time() - c1
    certs = res.certificates
    tie = certs[1].wall_time if len(certs) > 1 else 0.0
    info = " / ".join(f"{c.backend} {c.iterations} it" for c in certs)
    if two_stage:  # the l1 LP, the face LP (warm start or not), and the rest (the warm start's guess included)
        info = (f"l1 LP {certs[0].wall_time:.3g} s {certs[0].iterations} it; face LP {tie:.3g} s "
                f"{certs[1].iterations} it ({certs[1].reason}); rest {total - certs[0].wall_time - tie:.3g} s")
    regret = J_exp - float(mdp.d0 @ policy_evaluation(mdp, res.policy))
    return {"build_s": build, "solve_s": sum(c.wall_time for c in certs), "total_s": total, "cpu_s": cpu,
            "first_s": total - tie, "tie_s": tie, "l1_opt": res.l1_optimum, "regret": regret,
            "episode_length": res.episode_length, "gap": max(c.gap for c in certs),
            "iters": "+".join(str(c.iterations) for c in certs), "info": info}


def jobs(backends) -> list:
    """``(name, backend, fn, extra_args)`` for ``benchmarks/lp_scaling.py`` (``fn(N, *extra_args)``): the
    imitation LPs on exactly the backends asked for (``structured`` meaning ``auto``, see
    :data:`PLANNING_TO_IMITATION`; names the imitation LPs do not take are skipped). The cvxpy baseline runs
    only when ``cvxpy`` is asked for. With ``random16`` on ``auto`` or ``ipm`` comes the two-stage tie-break
    forced (:data:`TWO_STAGE_JOB`), issue 18's fallback."""
    wanted = []
    for b in backends:
        b = PLANNING_TO_IMITATION.get(b, b)
        if b in BACKENDS and b not in wanted:
            wanted.append(b)
    out = [(f"imitation l1 ({f})", b, job_imitation, (f, b)) for f in FEATURES for b in wanted]
    out += [(TWO_STAGE_JOB, b, job_imitation, ("random16", b, True)) for b in wanted if b in ("auto", "ipm")]
    return out


#: the job name of the two-stage tie-break forced (16 random features), in ``benchmarks/lp_scaling.py``'s table
TWO_STAGE_JOB = "imitation l1 (random16), two-stage tie-break"


def _run(fn, args, timeout):
    try:
        from lp_scaling import run_job  # the scaling harness: a fresh child process with a timeout
    except ImportError:
        run_job = None
    if run_job is not None:
        return run_job(fn, args, timeout)
    t0 = time.perf_counter()
    try:
        out = fn(*args)
        return {"status": "ok", **out, "wall_s": time.perf_counter() - t0}
    except Exception as exc:  # reported in the table, never hidden
        return {"status": "error", "info": f"{type(exc).__name__}: {str(exc)[:80]}", "wall_s": time.perf_counter() - t0}


def bench_rows(sizes, backends=("auto",), *, timeout: float = 300.0, baseline_timeout: float | None = None,
               features=FEATURES) -> list[dict]:
    """Run every (N, features, backend) cell; rows carry ``x_cvxpy`` = ``total_s`` / the baseline's. The
    cvxpy cells run under ``baseline_timeout`` (default ``timeout``)."""
    rows = []
    for N in sizes:
        for features_ in features:
            for backend in backends:
                limit = baseline_timeout if backend == "cvxpy" and baseline_timeout else timeout
                r = _run(job_imitation, (N, features_, backend), limit)
                rows.append({"N": N, "S": N * N, "features": features_, "backend": backend, **r})
                print(f"  N={N:4d} {features_:9s} {backend:9s} {r.get('status', '?'):8s} "
                      f"total {r.get('total_s', float('nan')):.3f} s", file=sys.stderr, flush=True)
    for r in rows:
        base = next((q.get("total_s", float("nan")) for q in rows if q["N"] == r["N"]
                     and q["features"] == r["features"] and q["backend"] == "cvxpy"), float("nan"))
        r["x_cvxpy"] = r.get("total_s", float("nan")) / base if base == base else float("nan")
    return rows


COLUMNS = ("N", "S", "features", "backend", "status", "first_s", "tie_s", "total_s", "x_cvxpy", "l1_opt",
           "regret", "episode_length", "gap", "info")


def bench_conic_rows(sizes, *, timeout: float = 300.0) -> list[dict]:
    """Every (N, program, backend) cell of :mod:`conic_programs`, with ``x_cvxpy`` ratios (same run)."""
    from conic_programs import conic_jobs, job_conic

    rows = []
    for N in sizes:
        for program, backend in conic_jobs():
            r = _run(job_conic, (N, program, backend), timeout)
            rows.append({"N": N, "S": N * N, "program": program, "backend": backend, **r})
            print(f"  N={N:4d} {program:5s} {backend:10s} {r.get('status', '?'):8s} "
                  f"total {r.get('total_s', float('nan')):.3f} s", file=sys.stderr, flush=True)
    for r in rows:
        base = next((q.get("total_s", float("nan")) for q in rows if q["N"] == r["N"]
                     and q["program"] == r["program"] and q["backend"] == "cvxpy"), float("nan"))
        r["x_cvxpy"] = r.get("total_s", float("nan")) / base if base == base else float("nan")
        base_cpu = next((q.get("cpu_s", float("nan")) for q in rows if q["N"] == r["N"]
                         and q["program"] == r["program"] and q["backend"] == "cvxpy"), float("nan"))
        r["x_cvxpy_cpu"] = r.get("cpu_s", float("nan")) / base_cpu if base_cpu == base_cpu else float("nan")
    return rows


def format_rows(rows, columns=COLUMNS) -> str:
    def fmt(v):
        if isinstance(v, float):
            return "-" if v != v else f"{v:.3g}"
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r.get(c, float("nan"))) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[5, 20, 50, 100, 200])
    ap.add_argument("--backends", nargs="+", default=["auto"], choices=list(BACKENDS),
                    help="backends to run, exactly these (default: auto); add cvxpy for the baseline")
    ap.add_argument("--features", nargs="+", default=list(FEATURES), choices=list(FEATURES))
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds per cell (default 300)")
    ap.add_argument("--baseline-timeout", type=float, default=None,
                    help="seconds per cvxpy cell (default: --timeout)")
    ap.add_argument("--programs", nargs="+", default=["lp"], choices=["lp", "conic"],
                    help="lp: the l1 LPs (default); conic: exact MCE IRL and tabular GAIL")
    args = ap.parse_args(argv)
    import cvxpy  # noqa: F401  (imported once in the parent, so forked children do not time it)

    import safeopt.imitation  # noqa: F401

    if "lp" in args.programs:
        rows = bench_rows(args.sizes, args.backends, timeout=args.timeout, baseline_timeout=args.baseline_timeout,
                          features=args.features)
        print(format_rows(rows))
        print("\nx_cvxpy: total_s (both LPs) / cvxpy+Clarabel's (one LP, no tie-break; same N, same features, "
              "same run). regret and episode_length "
              "by exact evaluation of the returned policy; gap: the largest scaled duality gap safeopt recomputed.")
    if "conic" in args.programs:
        from conic_programs import COLUMNS as CONIC_COLUMNS

        print(format_rows(bench_conic_rows(args.sizes, timeout=args.timeout), CONIC_COLUMNS))
        print("\nx_cvxpy: total_s / the textbook cvxpy+Clarabel model's (same N, same program, same run); gap: "
              "the conic certificate's relative duality gap recomputed by safeopt; softvi: max |pi - pi_soft| "
              "on visited states, pi_soft by soft value iteration on the recovered reward.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
