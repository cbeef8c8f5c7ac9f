"""Safety and comfort metrics of merge rollouts, per episode and aggregated.

Definitions (every distance in ft, between the closest points of the boxes of
:mod:`safeopt.merge.geometry`, over every state 0..steps of an episode, to every vehicle of the
filter's scene at that state: every world vehicle within the scene radius):

- ``min_distance_ft``: to any vehicle (thesis eq. 5.2); ``min_dist_front_ft``, ``min_dist_back_ft``,
  ``min_dist_leader_ft``, ``min_dist_follower_ft``: to the vehicle in that role at each state.
- ``min_ttc_s``: constant-velocity time to collision (:func:`~safeopt.merge.geometry.time_to_collision`:
  only for pairs whose boxes would overlap in both axes within 10 s); the ego's velocity from its
  smoothed positions (:mod:`safeopt.merge.kinematics`), the others' from the world's state.
- ``max_drac``: the largest deceleration rate to avoid a crash, ft/s^2, of the ego behind any
  vehicle and of any vehicle behind the ego (conflict threshold 3.4 m/s^2 = 11.15 ft/s^2).
- unsafe maneuvers, two definitions: ``unsafe_distance`` (min distance < 3.3 ft, the thesis's
  delta_emergency) and ``unsafe_ttc`` (min TTC < 1.5 s); ``*_new``: not already below the threshold
  at state 0.
- ``collided``: the simulator's continuous check (the boxes met at some instant of a frame, with
  any world vehicle; a pair overlapping from state 0 on counts only after it first separated);
  ``collided_from_behind``: the vehicle hit was behind the ego (a rear-end by a follower). For the
  recorded human row it reports the recording as it is, without ending the episode.
- ``rear_ended_by_replay``: a created collision from behind in replayed traffic (the car behind was
  in the world, at 3.3 ft or more, before it closed in): it drives its recording and cannot react to
  the ego, so the filter could only have avoided it by not being slower than the human the car
  followed, or by leaving its path. A subset of ``collided``, which keeps counting it; an appeared
  collision (a car whose first record lies on the ego, ``collided_appeared``) is not a rear-end.
  Always False in closed traffic (the car behind drives by IDM where it reacts) and for the recorded
  human row.
- appeared vs created: every vehicle has an identity (its track), so a conflict (distance < 3.3 ft,
  TTC < 1.5 s, or a collision) is **appeared** when its vehicle came into the world already below
  the same threshold (its distance or TTC when it was first present), else **created**.
  ``collided_created``, ``unsafe_distance_created``, ``unsafe_ttc_created``: at least one created
  conflict; ``*_appeared``: conflicts, but only appeared ones (``unsafe = created + appeared``).
- world audit: ``vehicles`` (world vehicles present at some state), ``boundary_entries`` (present
  only after state 0: entering at the upstream edge in closed traffic, at their first record in
  replay), ``driven`` (closed: drove by IDM at some point), ``ghost_frames`` (states at which a
  world vehicle sat on the human's own car; 0 when every ghost was recognised), ``saturated_steps``
  (the ego's steps whose motion the vehicle limits changed), ``world_saturated_steps`` (closed: the
  IDM steps of the world's vehicles that the same limits changed, summed over them).
- ``end_x_ft``: the ego's lateral position at its last state.
- filter: ``fallback_steps`` (steps with status FALLBACK), ``filter_steps`` (modified steps),
  ``filter_share`` (of the steps), ``activated`` (at least one), ``mean_correction`` /
  ``max_correction`` of ||a_filtered - a_BC|| over the modified steps (ft/frame).
- comfort (nuPlan's limits, converted to ft): longitudinal acceleration in [-13.29, 7.87] ft/s^2,
  |lateral acceleration| <= 16.04 ft/s^2, |longitudinal jerk| <= 13.55 ft/s^3, from
  Savitzky-Golay derivatives of the ego's positions (21-frame window); the lateral jerk is reported
  (``max_abs_lat_jerk``) without a limit (nuPlan sets none).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from safeopt.merge.geometry import FRAME_S, box_distance, drac, time_to_collision
from safeopt.merge.kinematics import smoothed_derivative_rows, smoothed_velocity_rows
from safeopt.merge.rollout import ROLES, Rollout
from safeopt.merge.scene import STATUS_FALLBACK, VehicleBatch

__all__ = [
    "UNSAFE_DISTANCE_FT",
    "UNSAFE_TTC_S",
    "TTC_THRESHOLDS_S",
    "DRAC_CONFLICT_FT_S2",
    "COMFORT_LIMITS",
    "pairwise",
    "episode_metrics",
    "summarize",
]

UNSAFE_DISTANCE_FT = 3.3
UNSAFE_TTC_S = 1.5
TTC_THRESHOLDS_S = (1.5, 3.0)
DRAC_CONFLICT_FT_S2 = 3.4 / 0.3048
_M = 1.0 / 0.3048
#: nuPlan comfort limits in ft/s^2 and ft/s^3.
COMFORT_LIMITS = {
    "lon_acc_min": -4.05 * _M, "lon_acc_max": 2.40 * _M, "lat_acc_abs": 4.89 * _M, "lon_jerk_abs": 4.13 * _M,
}


def _ego_motion(r: Rollout) -> dict[str, np.ndarray]:
    """(n, H + 1) smoothed ego velocities (ft/frame) and accelerations / jerks (ft/s^2, ft/s^3)."""
    k = r.steps + 1  # every episode at once (rows of different lengths)
    out = {"vx": smoothed_velocity_rows(r.ego_x, k), "vy": smoothed_velocity_rows(r.ego_y, k)}
    for name, pos in (("lon", r.ego_y), ("lat", r.ego_x)):
        out[f"{name}_acc"] = smoothed_derivative_rows(pos, k, 2) / FRAME_S**2
        out[f"{name}_jerk"] = smoothed_derivative_rows(pos, k, 3) / FRAME_S**3
    return out


def pairwise(r: Rollout) -> dict[str, np.ndarray]:
    """The ego against every nearby vehicle of every state, each (n, k, H + 1): ``distance`` (ft, inf
    where absent or past the episode), ``ttc`` (s), ``drac`` (ft/s^2, both directions), ``valid``."""
    n, k, H1 = r.near["x"].shape
    valid = (np.arange(H1)[None, None, :] <= r.steps[:, None, None]) & r.near["present"]
    mo = _ego_motion(r)
    # the valid pairs only (an absent vehicle's distance and TTC are inf, its DRAC 0, as the functions give)
    i, j, t = np.nonzero(valid)
    e = VehicleBatch(x=np.nan_to_num(r.ego_x)[i, t], y=np.nan_to_num(r.ego_y)[i, t], vx=mo["vx"][i, t],
                     vy=mo["vy"][i, t], length=r.ego_length[i], width=r.ego_width[i], present=np.ones(i.size, bool))
    o = VehicleBatch(**{f: r.near[f][i, j, t] for f in ("x", "y", "vx", "vy", "length", "width")},
                     present=np.ones(i.size, bool))
    distance, ttc, dr = np.full((n, k, H1), np.inf), np.full((n, k, H1), np.inf), np.zeros((n, k, H1))
    with np.errstate(over="ignore", invalid="ignore"):
        ttc[i, j, t] = time_to_collision(e, o)
        dr[i, j, t] = np.maximum(drac(e, o), drac(o, e))
    distance[i, j, t] = box_distance(e, o)
    return {"distance": distance, "ttc": ttc, "drac": dr, "valid": valid, "motion": mo}


def _world_lookup(r: Rollout, values: np.ndarray) -> np.ndarray:
    """(n, k, H + 1) the per-world-vehicle ``values`` (n, K) of each nearby vehicle (by track id)."""
    n, K = r.world_track.shape
    big = int(max(r.world_track.max(), r.near["track"].max(), 0)) + 2
    wkey = np.where(r.world_track >= 0, r.world_track, big - 1) + big * np.arange(n)[:, None]
    order = np.argsort(wkey, axis=None)
    flat_keys = wkey.ravel()[order]
    q = np.where(r.near["track"] >= 0, r.near["track"], big - 1) + big * np.arange(n)[:, None, None]
    j = np.clip(np.searchsorted(flat_keys, q), 0, flat_keys.shape[0] - 1)
    hit = (flat_keys[j] == q) & (r.near["track"] >= 0)
    return np.where(hit, values.ravel()[order][j], np.inf)


def _role_min(r: Rollout, dist: np.ndarray, role: str) -> np.ndarray:
    """(n,) the smallest distance to the vehicle in ``role`` over the episode."""
    same = (r.near["track"] == r.role_track[role][:, None, :]) & (r.role_track[role][:, None, :] >= 0)
    return np.where(same, dist, np.inf).min(axis=(1, 2), initial=np.inf)


def _conflicts(r: Rollout, pw: dict) -> dict[str, np.ndarray]:
    """Per-episode safety columns (see the module docstring), each (n,)."""
    d, ttc = pw["distance"], pw["ttc"]
    n = r.n
    collided = r.human_collided if r.policy == "human" else r.outcome == "collided"
    entry_d = _world_lookup(r, r.entry_distance)
    entry_t = _world_lookup(r, r.entry_ttc)
    hit_col = np.flatnonzero(collided)
    coll_entry = np.full(n, np.inf)
    for i in hit_col:  # one lookup per collided episode
        w = np.flatnonzero(r.world_track[i] == r.collided_track[i])
        coll_entry[i] = r.entry_distance[i, w[0]] if w.size else np.inf
    d_min = d.min(axis=(1, 2), initial=np.inf)
    t_min = ttc.min(axis=(1, 2), initial=np.inf)
    d0, t0 = d[:, :, 0].min(axis=1, initial=np.inf), ttc[:, :, 0].min(axis=1, initial=np.inf)
    created_d = np.any((d < UNSAFE_DISTANCE_FT) & (entry_d >= UNSAFE_DISTANCE_FT), axis=(1, 2))
    created_t = np.any((ttc < UNSAFE_TTC_S) & (entry_t >= UNSAFE_TTC_S), axis=(1, 2))
    created_c = collided & (coll_entry >= UNSAFE_DISTANCE_FT)
    unsafe_d, unsafe_t = d_min < UNSAFE_DISTANCE_FT, t_min < UNSAFE_TTC_S
    flat = d.reshape(n, -1)
    arg = np.argmin(flat, axis=1)
    H1 = d.shape[2]
    return {
        "collided": collided, "collided_from_behind": collided & r.collided_from_behind,
        "rear_ended_by_replay": (created_c & r.collided_from_behind & (r.traffic == "replay")
                                 & (r.policy != "human")),
        "collided_track": np.where(collided, r.collided_track, -1),
        "min_distance_ft": d_min, **{f"min_dist_{ro}_ft": _role_min(r, d, ro) for ro in ROLES},
        "start_distance_ft": d0, "min_ttc_s": t_min, "start_ttc_s": t0,
        "max_drac": pw["drac"].max(axis=(1, 2), initial=0.0),
        "unsafe_distance": unsafe_d, "unsafe_distance_new": unsafe_d & ~(d0 < UNSAFE_DISTANCE_FT),
        "unsafe_ttc": unsafe_t, "unsafe_ttc_new": unsafe_t & ~(t0 < UNSAFE_TTC_S),
        "collided_created": created_c, "collided_appeared": collided & ~created_c,
        "unsafe_distance_created": unsafe_d & created_d, "unsafe_distance_appeared": unsafe_d & ~created_d,
        "unsafe_ttc_created": unsafe_t & created_t, "unsafe_ttc_appeared": unsafe_t & ~created_t,
        "conflict_track": np.where(np.isfinite(d_min), r.near["track"].reshape(n, -1)[np.arange(n), arg], -1),
        "conflict_frame": np.where(np.isfinite(d_min), arg % H1, -1),
    }


def _filter_columns(r: Rollout) -> dict[str, np.ndarray]:
    H = r.modified.shape[1]
    step_valid = np.arange(H)[None, :] < r.steps[:, None]
    mod = r.modified & step_valid
    n_mod = mod.sum(1)
    total = np.where(mod, r.correction, 0.0).sum(axis=1)
    return {
        "fallback_steps": ((r.status == STATUS_FALLBACK) & step_valid).sum(1),
        "filter_steps": n_mod, "filter_share": n_mod / np.maximum(r.steps, 1), "activated": n_mod > 0,
        "mean_correction": np.where(n_mod > 0, total / np.maximum(n_mod, 1), 0.0),
        "max_correction": np.where(n_mod > 0, np.max(np.where(mod, r.correction, 0.0), axis=1), 0.0),
        "saturated_steps": (r.saturated & step_valid).sum(1),
    }


def _rowwise(a: np.ndarray, how) -> np.ndarray:
    with np.errstate(all="ignore"):
        return np.array([how(row[np.isfinite(row)]) if np.isfinite(row).any() else np.nan for row in a])


def episode_metrics(rollout: Rollout) -> pd.DataFrame:
    """One row per episode of ``rollout`` with the columns described in the module docstring."""
    r = rollout
    n = r.n
    pw = pairwise(r)
    mo = pw["motion"]
    seen = r.entry_state >= 0
    df = pd.DataFrame({
        "merge_id": list(r.merge_ids), "policy": r.policy, "traffic": r.traffic, "filter": r.filter,
        "outcome": r.outcome, "reason": r.reason, "steps": r.steps,
        "end_x_ft": r.ego_x[np.arange(n), r.steps], "start_conflict": r.start_conflict,
        **_conflicts(r, pw),
        "vehicles": seen.sum(1), "boundary_entries": r.boundary_entry.sum(1), "driven": r.driven.sum(1),
        "world_saturated_steps": (np.zeros(n, int) if r.world_saturated is None else r.world_saturated.sum(1)),
        "ghost_frames": r.ghost_frames,
        **_filter_columns(r),
        "min_lon_acc": _rowwise(mo["lon_acc"], np.min), "max_lon_acc": _rowwise(mo["lon_acc"], np.max),
        "max_abs_lat_acc": _rowwise(np.abs(mo["lat_acc"]), np.max),
        "max_abs_lon_jerk": _rowwise(np.abs(mo["lon_jerk"]), np.max),
        "max_abs_lat_jerk": _rowwise(np.abs(mo["lat_jerk"]), np.max),
    })
    lim = COMFORT_LIMITS
    df["comfort_violation"] = (
        (df.min_lon_acc < lim["lon_acc_min"]) | (df.max_lon_acc > lim["lon_acc_max"])
        | (df.max_abs_lat_acc > lim["lat_acc_abs"]) | (df.max_abs_lon_jerk > lim["lon_jerk_abs"])
    )
    return df


def summarize(episodes: pd.DataFrame, *, subsets: dict[str, Sequence[str]] | None = None) -> pd.DataFrame:
    """Aggregate :func:`episode_metrics` rows per (policy, traffic) and per subset of merges.

    ``subsets``: name -> merge ids (default: {"all": every merge}). One row per (subset, policy,
    traffic): counts of merged / failed (gore, traffic end) / collided, unsafe under both
    definitions (and the ``_new`` variants), TTC shares below 1.5 and 3.0 s, DRAC conflicts,
    filter activations (count and %), share of modified steps, corrections, percentiles (5, 25, 50)
    of the min distance and min TTC, comfort violations, and the world audit (vehicles per episode,
    boundary entries, IDM-driven vehicles, ghost frames, saturated steps).
    """
    subsets = subsets or {"all": sorted(set(episodes.merge_id))}
    rows = []
    for sub, ids in subsets.items():
        ids = set(ids)
        part = episodes[episodes.merge_id.isin(ids)]
        for (policy, traffic), g in part.groupby(["policy", "traffic"], sort=False):
            n = len(g)
            steps = g.steps.sum()
            row = {
                "subset": sub, "policy": policy, "traffic": traffic, "episodes": n,
                "merged": int((g.outcome == "merged").sum()),
                "failed": int((g.outcome == "failed").sum()),
                "unresolved": int((g.outcome == "unresolved").sum()),
                "collided": int(g.collided.sum()),
                "collided_from_behind": int(g.collided_from_behind.sum()),
                "rear_ended_by_replay": int(g.rear_ended_by_replay.sum()),
                "start_conflict": int(g.start_conflict.sum()),
                "unsafe_distance": int(g.unsafe_distance.sum()),
                "unsafe_distance_new": int(g.unsafe_distance_new.sum()),
                "unsafe_ttc": int(g.unsafe_ttc.sum()),
                "unsafe_ttc_new": int(g.unsafe_ttc_new.sum()),
                **{f"{k}_{w}": int(g[f"{k}_{w}"].sum()) for k in ("collided", "unsafe_distance", "unsafe_ttc")
                   for w in ("created", "appeared")},
                "vehicles_per_episode": float(g.vehicles.mean()),
                "boundary_entries": int(g.boundary_entries.sum()),
                "driven_vehicles": int(g.driven.sum()),
                "ghost_frames": int(g.ghost_frames.sum()),
                "saturated_steps": int(g.saturated_steps.sum()),
                "saturated_episodes": int((g.saturated_steps > 0).sum()),
                "world_saturated_steps": int(g.world_saturated_steps.sum()),
                "fallback_steps": int(g.fallback_steps.sum()),
                "ttc_below_1.5_pct": 100.0 * float((g.min_ttc_s < 1.5).mean()),
                "ttc_below_3.0_pct": 100.0 * float((g.min_ttc_s < 3.0).mean()),
                "drac_conflicts": int((g.max_drac > DRAC_CONFLICT_FT_S2).sum()),
                "activations": int(g.activated.sum()),
                "activations_pct": 100.0 * float(g.activated.mean()),
                "modified_steps_pct": 100.0 * float(g.filter_steps.sum() / max(steps, 1)),
                "mean_correction": float(g.mean_correction[g.activated].mean()) if g.activated.any() else 0.0,
                "max_correction": float(g.max_correction.max()),
                "comfort_violations": int(g.comfort_violation.sum()),
            }
            for q in (5, 25, 50):
                # "nearest": a percentile is one episode's value (no arithmetic on inf = no conflict)
                row[f"min_distance_p{q}_ft"] = float(np.percentile(g.min_distance_ft, q, method="nearest"))
                row[f"min_ttc_p{q}_s"] = float(np.percentile(g.min_ttc_s, q, method="nearest"))
            rows.append(row)
    return pd.DataFrame(rows)
