"""How often does each policy command a motion outside the vehicle limits, and what does the swept check add?

Question 1: on the closed loop of ``safeopt merge`` (the human row, BC alone, BC + each default
filter, replayed and closed traffic), how many of the filter's actions (``Rollout.action_filter``,
before the simulator applies the nearest admissible motion) lie outside the box of admissible
displacements of :func:`safeopt.merge.world.limits.step_bounds` after the previous APPLIED
displacement, per limit, and what is the hardest braking and acceleration commanded (g)? The applied
motion (``Rollout.action``) must show none: that is checked too.

Question 2: how many collisions does the simulator's continuous check
(:func:`safeopt.merge.geometry.swept_overlap`) find whose boxes do not overlap at either end of the
frame (a check at 10 Hz would have missed them)?

The QP filters run twice in the same run: with their limit rows (``qp``, ``qp-assist``, the
default) and without (``qp-nolimits``, ``qp-assist-nolimits``: ``QPFilterConfig(limits=None)``); the
simulator applies the nearest admissible motion to all of them.

Run:  .venv/bin/python benchmarks/merge_limits.py --bc results/merge [--data DIR] [--max-merges N]
(``--bc``: a folder holding the network of a ``safeopt merge --out`` run, ``bc_state.pt`` and
``bc_config.json``.)
"""

from __future__ import annotations

import argparse

import numpy as np

from safeopt.experiments.merge import run_comparison
from safeopt.merge.bc import load_bc
from safeopt.merge.data import load_merges, locate_data
from safeopt.merge.geometry import FRAME_S, boxes_overlap
from safeopt.merge.scene import VehicleBatch
from safeopt.merge.world.limits import G_FT_S2, LIMIT_NAMES, VehicleLimits, admissible_step, limit_violations


def step_pairs(ro, prev0: np.ndarray, field: str = "action"):
    """(prev (N, 2), step (N, 2)) of every step of a rollout: the previous APPLIED displacement and
    the rollout's ``field`` ("action" or "action_filter"), ft/frame."""
    a = ro.action
    n, H, _ = a.shape
    prev = np.concatenate([prev0[:, None], a[:, :-1]], axis=1)
    taken = np.arange(H)[None, :] < ro.steps[:, None]
    return prev[taken], getattr(ro, field)[taken]


def limit_stats(ro, prev0: np.ndarray, limits: VehicleLimits, field: str) -> dict:
    """Steps outside the box, per-limit counts and the hardest braking / acceleration (g)."""
    prev, step = step_pairs(ro, prev0, field)
    sat = admissible_step(prev, step, limits)[1]
    viol = limit_violations(prev, step, limits)
    dv = (step[:, 1] - prev[:, 1]) / FRAME_S**2 / G_FT_S2  # longitudinal acceleration, g
    return {"steps": int(step.shape[0]), "outside": int(sat.sum()),
            **{k: int(viol[k].sum()) for k in LIMIT_NAMES},
            "max_brake_g": float(max(0.0, -dv.min())) if dv.size else 0.0,
            "max_accel_g": float(max(0.0, dv.max())) if dv.size else 0.0,
            "over_3g": int((dv < -3.0).sum())}


def between_frames_only(ro) -> int:
    """Collided episodes whose boxes overlap at neither end of the colliding frame."""
    count = 0
    for i in np.flatnonzero(ro.outcome == "collided"):
        t, trk = int(ro.collided_step[i]), int(ro.collided_track[i])
        ends = []
        for s in (t - 1, t):
            j = np.flatnonzero(ro.near["track"][i, :, s] == trk)
            if j.size == 0:
                ends.append(False)
                continue
            a = VehicleBatch(x=[ro.ego_x[i, s]], y=[ro.ego_y[i, s]], vx=[0.0], vy=[0.0], length=[ro.ego_length[i]],
                             width=[ro.ego_width[i]], present=[True])
            b = VehicleBatch(**{f: [ro.near[f][i, j[0], s]] for f in ("x", "y", "vx", "vy", "length", "width",
                                                                       "present")})
            ends.append(bool(boxes_overlap(a, b)[0]))
        count += not any(ends)
    return count


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bc", required=True, help="folder with bc_state.pt + bc_config.json (a safeopt merge --out)")
    ap.add_argument("--data", default=None)
    ap.add_argument("--max-merges", type=int, default=None)
    args = ap.parse_args()
    from safeopt.merge.filters.qp import QPFilterConfig, qp_assist_filter_factory, qp_filter_factory
    from safeopt.merge.filters.rule import RuleBasedFilter

    merges = load_merges(locate_data(args.data))
    chosen = merges[:: max(1, len(merges) // args.max_merges)][: args.max_merges] if args.max_merges else merges
    bc = load_bc(args.bc)
    ids = [m.merge_id for m in merges]
    free = QPFilterConfig(limits=None)  # the QP filters without their limit rows, measured in the same run
    filters = {"rule": RuleBasedFilter(), "qp": qp_filter_factory(), "qp-assist": qp_assist_filter_factory(),
               "qp-nolimits": qp_filter_factory(free), "qp-assist-nolimits": qp_assist_filter_factory(free)}
    res = run_comparison(merges, bc.policy, test_ids=bc.split.test, filters=filters,
                         simulate_ids=[m.merge_id for m in chosen])
    limits = VehicleLimits()
    pf = limits.per_frame()
    print(f"limits: accel {limits.accel:.2f} ft/s^2, brake {limits.brake:.2f} ft/s^2 ({limits.brake / G_FT_S2:.3f} g), "
          f"lateral speed {limits.lateral_speed:.2f} ft/s, lateral accel {limits.lateral_accel:.2f} ft/s^2, "
          f"max speed {limits.max_speed:.2f} ft/s ({pf['max_speed']:.3f} ft/frame)")
    head = ("policy", "traffic", "merged", "failed", "collided", "between frames only", "steps", "commanded outside",
            *LIMIT_NAMES, "max_brake_g", "max_accel_g", "over_3g", "applied outside")
    print(" | ".join(head))
    for (policy, traffic), ro in res.rollouts.items():
        prev0 = np.stack([np.nan_to_num(ro.human_x[:, 1] - ro.human_x[:, 0]),
                          np.nan_to_num(ro.human_y[:, 1] - ro.human_y[:, 0])], axis=1)
        if policy != "human":  # the simulator's first previous step: the human's first lateral one, the recorded speed
            prev0[:, 1] = np.array([m.vel[0] for m in merges])[[ids.index(k) for k in ro.merge_ids]] * FRAME_S
        st = limit_stats(ro, prev0, limits, "action_filter")
        applied = limit_stats(ro, prev0, limits, "action")["outside"]
        row = (policy, traffic, int((ro.outcome == "merged").sum()), int((ro.outcome == "failed").sum()),
               int((ro.outcome == "collided").sum()), between_frames_only(ro), st["steps"], st["outside"],
               *(st[k] for k in LIMIT_NAMES), f"{st['max_brake_g']:.2f}", f"{st['max_accel_g']:.2f}", st["over_3g"],
               applied if policy != "human" else "-")
        print(" | ".join(str(v) for v in row))


if __name__ == "__main__":
    main()
