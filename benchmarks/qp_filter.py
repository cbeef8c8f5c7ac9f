"""How fast and how exact is the QP filter's solver, against the solvers a user would reach for?

Question: per-call latency (median, p99) of one two-variable QP (the merge filter's: its distance,
gap and bound rows) on two instance mixes, and a 25,000-instance pass of the vectorised solver:

- **the closed loop's own QPs**: every QP the QP filters pose during a short closed-loop run
  (replayed traffic, every 7th merge, both QP filters), recorded by a hook on the batch solver
  (``--bc DIR`` takes the BC network from a ``safeopt merge`` output folder, else a 5-epoch one is
  trained); most of them have a feasible a_bc;
- **filter-shaped random QPs** (:func:`safeopt.solvers.qp2.random_qp2_instances`: 4 random rows + 4
  bounds + 1 padding/contradiction row, random SPD W, 10% infeasible).

Paths: ``solve_qp2`` with ``engine="daqp"`` (daqp behind safeopt's certificate: what a scalar call
costs, answer AND certificate) and ``engine="exact"`` (the vectorised solver on one instance); daqp
alone (its Python API, no certificate); daqp, quadprog, OSQP and Clarabel through qpsolvers; casadi's
conic interface (daqp plugin). Every path is called on the same instance in turn (interleaved, the
order rotating), over ``--reps`` repetitions (default 5); the repetition with the smallest median is
reported. Ratios are against qpsolvers + OSQP measured in the same run; each path's disagreement with
the exact answer (> 1e-6 counts as wrong). Then the filter itself on every recorded step of the 280
NGSIM merges as one scene.

Run:  .venv/bin/python benchmarks/qp_filter.py [--n 2000] [--pass-n 25000] [--bc results/merge]
(the targets of issue 6: a single call's median <= 10 us, the vectorised 25,000-instance pass <= 0.1 s.)

The rule this answered: a hand-written scalar solver is kept only where it is at least 2x faster than
daqp behind safeopt's own certificate on the closed loop's QPs. A numba-compiled scalar twin of the
vectorised solver (with the same input checks, the same feasible-a0 return and the same residual
function) was measured here, interleaved with ``engine="daqp"``, on 13,328-15,358 recorded QPs (77%
with a feasible a0; 2-core machine shared with other jobs): 0.90-1.09x at the median call, 1.5-2.9x in
the mean, 2.7-3.3x at the median call with an infeasible a0. Not 2x on the mix, so it was removed.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
import warnings
from ctypes import c_int
from pathlib import Path

import numpy as np

from safeopt.solvers.qp2 import random_qp2_instances, solve_qp2, solve_qp2_batch
from safeopt.solvers.status import Status

DAQP = "solve_qp2, engine='daqp' (daqp + safeopt's certificate)"
OSQP = "osqp default (qpsolvers)"


def _daqp_raw():
    import daqp

    def run(a0, G, h, W):
        m = G.shape[0]
        x, _, flag, _ = daqp.solve(2.0 * W, -2.0 * (W @ a0), G, h, np.full(m, -np.inf), np.zeros(m, dtype=c_int))
        return x if flag == 1 else None

    return run


def _qpsolvers_path(solver: str, **opts):
    import qpsolvers

    def run(a0, G, h, W):
        r = qpsolvers.solve_problem(qpsolvers.Problem(2.0 * W, -2.0 * W @ a0, G, h), solver=solver, **opts)
        return r.x if r.found else None

    return run


def _casadi_path():
    import casadi as ca

    H = ca.DM.ones(2, 2).sparsity()
    cache = {}

    def run(a0, G, h, W):
        m = G.shape[0]
        if m not in cache:
            cache[m] = ca.conic("q", "daqp", {"h": H, "a": ca.DM.ones(m, 2).sparsity()}, {"error_on_fail": False})
        S = cache[m]
        r = S(h=2.0 * W, g=-2.0 * W @ a0, a=G, lba=-np.inf * np.ones(m), uba=h)
        return np.asarray(r["x"]).ravel() if S.stats()["success"] else None

    return run


def paths() -> dict:
    return {
        DAQP: lambda a0, G, h, W: solve_qp2(a0, G, h, W=W),
        "solve_qp2, engine='exact' (vectorised solver on one)": lambda a0, G, h, W: solve_qp2(a0, G, h, W=W,
                                                                                                 engine="exact"),
        "daqp alone (its Python API, no certificate)": _daqp_raw(),
        "daqp (qpsolvers)": _qpsolvers_path("daqp"),
        "quadprog (qpsolvers)": _qpsolvers_path("quadprog"),
        OSQP: _qpsolvers_path("osqp", verbose=False),
        "clarabel (qpsolvers)": _qpsolvers_path("clarabel"),
        "casadi conic (daqp plugin)": _casadi_path(),
    }


def interleaved(fns: dict, a0, G, h, W, idx, reps: int):
    """Every path on every instance in turn (the order rotating per instance), ``reps`` times; per path the
    repetition with the smallest median: ``{name: (answers, times (len(idx),))}``."""
    names = list(fns)
    best: dict = {}
    for _ in range(max(1, reps)):
        out = {p: [] for p in names}
        times = {p: [] for p in names}
        for c, k in enumerate(idx):
            for p in names[c % len(names):] + names[: c % len(names)]:
                t = time.perf_counter()
                x = fns[p](a0[k], G[k], h[k], W[k])
                times[p].append(time.perf_counter() - t)
                out[p].append(x)
        for p in names:
            t = np.asarray(times[p])
            if p not in best or np.median(t) < np.median(best[p][1]):
                best[p] = (out[p], t)
    return best


@contextlib.contextmanager
def recording_filter_qps():
    """Record (a0, G, h, W) of every QP the merge filters hand to the batch solver (a hook on its name in
    the filter modules); yields the list the records go to."""
    import safeopt.merge.filters.qp  # noqa: F401  (the filter modules must be imported to be hooked)

    records = []
    hooked = [(mod, mod.solve_qp2_batch) for name, mod in list(sys.modules.items())
              if name.startswith("safeopt.merge.filters") and hasattr(mod, "solve_qp2_batch")]

    def hook(a0, G, h, *, W=None, **kw):
        n = len(a0)
        Wb = np.broadcast_to(np.eye(2) if W is None else np.asarray(W, float), (n, 2, 2))
        records.append((np.array(a0, float), np.array(G, float), np.array(h, float), np.array(Wb)))
        return solve_qp2_batch(a0, G, h, W=W, **kw)

    for mod, _ in hooked:
        mod.solve_qp2_batch = hook
    try:
        yield records
    finally:
        for mod, fn in hooked:
            mod.solve_qp2_batch = fn


def closed_loop_qps(merges, bc_folder):
    """The QPs of a short closed loop (every 7th merge, replayed world, both QP filters), as arrays of the
    most common row count: ``(a0, G, h, W)``."""
    from safeopt.merge.bc import BCConfig, load_bc, train_bc
    from safeopt.merge.filters.qp import qp_assist_filter_factory, qp_filter_factory
    from safeopt.merge.sim import simulate
    from safeopt.merge.world.tracks import build_tracks
    from safeopt.merge.world.traffic import episode_world

    bc = load_bc(bc_folder) if bc_folder else train_bc(merges, BCConfig(epochs=5))
    world = episode_world(build_tracks(merges), merges, merge_index=range(0, len(merges), 7))
    with recording_filter_qps() as records:
        for make in (qp_filter_factory, qp_assist_filter_factory):
            simulate(world, bc.policy, safety_filter=make())
    m = max({r[1].shape[1] for r in records}, key=lambda k: sum(len(r[0]) for r in records if r[1].shape[1] == k))
    keep = [r for r in records if r[1].shape[1] == m]
    return tuple(np.ascontiguousarray(np.concatenate([r[i] for r in keep])) for i in range(4))


def latency_table(title, a0, G, h, W, idx, reps) -> None:
    exact = solve_qp2_batch(a0[idx], G[idx], h[idx], W=W[idx])
    best = interleaved(paths(), a0, G, h, W, idx, reps)
    feasible_a0 = np.all(np.einsum("nmd,nd->nm", G[idx], a0[idx]) <= h[idx], axis=1).mean()
    print(f"\n## {title}: {len(idx)} instances ({np.mean(exact.status == Status.OPTIMAL.code):.0%} optimal, "
          f"{feasible_a0:.0%} with a feasible a0), interleaved, best of {reps}")
    ref = np.median(best[OSQP][1])
    print("\n| path | median us | p99 us | ratio vs qpsolvers+osqp | wrong (>1e-6) or unsolved optimal | "
          "infeasible reported solved |")
    print("|---|---|---|---|---|---|")
    for name, (res, t) in best.items():
        xs = [r.a if hasattr(r, "a") and r.status == "optimal" else (None if hasattr(r, "a") else r) for r in res]
        opt = exact.status == Status.OPTIMAL.code
        wrong = sum(1 for k, x in enumerate(xs) if opt[k] and (x is None or np.abs(x - exact.a[k]).max() > 1e-6))
        said = sum(1 for k, x in enumerate(xs) if not opt[k] and x is not None)
        print(f"| {name} | {np.median(t) * 1e6:.1f} | {np.percentile(t, 99) * 1e6:.1f} | "
              f"{ref / np.median(t):.2f}x | {wrong} | {said} |")
    raw = best["daqp alone (its Python API, no certificate)"][1]
    certified = all(r.accepted() for r, s in zip(best[DAQP][0], exact.status) if s == Status.OPTIMAL.code)
    print(f"\n- daqp + safeopt's certificate / daqp alone: {np.median(best[DAQP][1]) / np.median(raw):.2f}x at the "
          f"median call; every optimal answer of the daqp engine certified: {certified}")


def batch_pass(a0, G, h, W, reps=7) -> None:
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        sol = solve_qp2_batch(a0, G, h, W=W)
        times.append(time.perf_counter() - t)
    ok = sol.status == Status.OPTIMAL.code
    print(f"- vectorised, {len(a0)} instances: best {min(times):.3f} s, median {np.median(times):.3f} s of {reps}; "
          f"{ok.sum()} optimal, {(~ok).sum()} infeasible; every optimal one certified: "
          f"{bool(sol.accepted()[ok].all())}")


def _data_folder(arg):
    shared = Path(__file__).resolve().parents[1].parent / "shared" / "ngsim" / "us101-merges"
    return arg or os.environ.get("SAFEOPT_DATA") or (shared if shared.is_dir() else None)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="instances per latency table")
    ap.add_argument("--pass-n", type=int, default=25_000, help="instances of the vectorised pass")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reps", type=int, default=5, help="repetitions of each latency loop (the best median is kept)")
    ap.add_argument("--data", default=None, help="NGSIM folder (default: SAFEOPT_DATA, the cache, ../shared/...)")
    ap.add_argument("--bc", default=None, help="folder with bc_state.pt + bc_config.json (default: train 5 epochs)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    rng = np.random.default_rng(args.seed)
    a0, G, h, W, _ = random_qp2_instances(rng, args.pass_n, infeasible_share=0.1)
    solve_qp2(a0[0], G[0], h[0], W=W[0])  # the certificate's first call compiles it (or loads numba's cache)
    print("# QP filter solver benchmark (one call = answer + certificate for the solve_qp2 rows)")
    merges = None
    try:
        from safeopt.merge.data import load_merges

        merges = load_merges(_data_folder(args.data), verify=False)
    except Exception as err:  # no data here: the random mix only
        print(f"\n(no NGSIM data, so no closed-loop mix and no filter pass: {err})")
    if merges is not None:
        A0, GG, H, WW = closed_loop_qps(merges, args.bc)
        idx = np.random.default_rng(args.seed).permutation(len(A0))[: args.n]
        latency_table(f"The closed loop's own QPs ({len(A0)} recorded, m = {H.shape[1]} rows)", A0, GG, H, WW,
                      idx, args.reps)
    latency_table("Filter-shaped random QPs (10% infeasible)", a0, G, h, W, np.arange(args.n), args.reps)
    print(f"\n## The vectorised solver ({args.pass_n} random instances, 10% infeasible)")
    batch_pass(a0, G, h, W)
    if merges is not None:
        batch_pass(A0, GG, H, WW)
        filter_pass(merges)


def recorded_step_scene(merges):
    """Every recorded step of the merges as ONE scene: the ego where the human was (its velocity the
    human's previous displacement), the nearby vehicles of the replayed world as the simulator shows
    them (:mod:`safeopt.merge.world`); a_bc = the human's next displacement."""
    from safeopt.merge.scene import Scene, VehicleBatch
    from safeopt.merge.sim import human_rollout, lane_of
    from safeopt.merge.world.tracks import build_tracks
    from safeopt.merge.world.traffic import WorldConfig, episode_world

    world = episode_world(build_tracks(merges), merges, WorldConfig(traffic="replay", extra_frames=1))
    ro = human_rollout(world)
    hx, hy = world.human_x, world.human_y
    ok = np.isfinite(hx[:, 1:]) & np.isfinite(hx[:, :-1])  # steps t -> t + 1 inside the recording
    i, t = np.nonzero(ok)
    dx, dy = hx[i, t + 1] - hx[i, t], hy[i, t + 1] - hy[i, t]
    prev = t > 0
    vx = np.where(prev, hx[i, t] - hx[i, np.maximum(t - 1, 0)], 0.0)
    vy = np.where(prev, hy[i, t] - hy[i, np.maximum(t - 1, 0)], 0.1 * world.ego_speed0[i])
    n = i.size
    ego = VehicleBatch(x=hx[i, t], y=hy[i, t], vx=vx, vy=vy, length=world.ego_length[i], width=world.ego_width[i],
                       present=np.ones(n, bool))
    nearby = VehicleBatch(**{f: ro.near[f][i, :, t] for f in ("x", "y", "vx", "vy", "length", "width", "present")})
    track = ro.near["track"][i, :, t]
    index = {}
    for role in ("front", "back", "leader", "follower"):
        hit = (track == ro.role_track[role][i, t][:, None]) & (ro.role_track[role][i, t][:, None] >= 0)
        index[f"{role}_index"] = np.where(hit.any(axis=1), np.argmax(hit, axis=1), -1)
    scene = Scene(ego=ego, nearby=nearby, track=track, lane=lane_of(hx[i, t], hy[i, t]), frame=t, **index)
    return scene, np.stack([dx, dy], axis=1)


def filter_pass(merges) -> None:
    """The QP filter on every recorded step of the merges (human actions as a_bc), and per-call latencies."""
    from safeopt.merge.filters.qp import QPSafetyFilter

    scene, a_h = recorded_step_scene(merges)
    filt = QPSafetyFilter()
    times = []
    for _ in range(3):
        filt.reset(scene.n)
        t = time.perf_counter()
        out = filt(scene, a_h)
        times.append(time.perf_counter() - t)
    modes = np.bincount(out.info["mode"], minlength=4)
    rng2 = np.random.default_rng(1)
    lat1, lat280 = [], []
    for _ in range(300):
        k = rng2.integers(scene.n)
        t = time.perf_counter()
        filt(scene.take(np.array([k])), a_h[k : k + 1])
        lat1.append(time.perf_counter() - t)
    for _ in range(50):
        idx = rng2.choice(scene.n, 280, replace=False)
        t = time.perf_counter()
        filt(scene.take(idx), a_h[idx])
        lat280.append(time.perf_counter() - t)
    print(f"\n## The QP filter on all {scene.n} recorded steps of {len(merges)} merges (human actions as a_bc)")
    print(f"- one vectorised call: {min(times):.3f} s (best of 3), {min(times) / scene.n * 1e6:.1f} us per step")
    print(f"- passed {modes[0]}, corrected {modes[1]}, soft QP {modes[2]}, emergency {modes[3]}; "
          f"mean correction over corrected steps {out.correction[out.modified].mean():.3f} ft/frame")
    print(f"- a whole filter call for ONE merge: median {np.median(lat1) * 1e6:.0f} us, "
          f"p99 {np.percentile(lat1, 99) * 1e6:.0f} us")
    print(f"- a whole filter call for 280 merges (one closed-loop step): median {np.median(lat280) * 1e3:.2f} ms, "
          f"p99 {np.percentile(lat280, 99) * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
