"""Safety and comfort metrics of merge rollouts, per episode and aggregated.

Definitions (every distance in ft, between the closest points of the boxes of
:mod:`safeopt.merge.geometry`, over every frame 0..steps of an episode):

- ``min_distance_ft``: to any other vehicle of the scene (front, back, own-lane leader; thesis eq.
  5.2); ``min_dist_front_ft``, ``min_dist_back_ft``, ``min_dist_leader_ft`` per vehicle.
- ``min_ttc_s``: constant-velocity time to collision (:func:`~safeopt.merge.geometry.time_to_collision`:
  only for pairs whose boxes would overlap in both axes within 10 s), with every velocity from
  smoothed positions (:mod:`safeopt.merge.kinematics`): the ego's from its own trajectory,
  recorded or simulated; the others' from their recorded positions (or IDM's).
- ``max_drac``: the largest deceleration rate to avoid a crash, ft/s^2, of the ego behind the
  front car or the leader, and of the back car behind the ego (conflict threshold 3.4 m/s^2 =
  11.15 ft/s^2).
- unsafe maneuvers, two definitions: ``unsafe_distance`` (min distance < 3.3 ft, the thesis's
  delta_emergency) and ``unsafe_ttc`` (min TTC < 1.5 s); ``*_new`` variants count only episodes
  that were not already below the threshold at frame 0 (a conflict the policy created).
- ``collided`` (and ``collided_front|back|leader``): the boxes overlap at some frame (a pair
  overlapping from frame 0 on counts only after it first separated); for simulated policies this
  is the "collided" outcome, for the recorded human row it reports the recording as it is
  (position noise, assumed sizes).
- appeared vs created (DOMAIN.md: separate the conflicts that already exist when a vehicle enters the
  scene from those the policy creates): every vehicle is followed across frames and slots
  (:func:`vehicle_first_values`: the vehicle of a slot continues one of the previous frame, in any
  slot, when it moved by that one's velocity within :data:`SWITCH_JUMP_FT`; otherwise it ENTERS the
  scene there: it appears, or a slot switched to a car not shown before). A conflict (distance <
  3.3 ft, TTC < 1.5 s, or overlap) is **appeared** when its vehicle entered the scene (at frame 0 or
  later) already below the same threshold (first shown inside it: a data artefact no filter can
  act on), else **created**.
  ``collided_created``, ``unsafe_distance_created``, ``unsafe_ttc_created``: at least one created
  conflict; ``*_appeared``: conflicts, but only appeared ones (so ``unsafe = created + appeared``).
  ``slot_switches``: vehicles entering after frame 0 (all slots); ``conflict_slot``: the slot of the
  smallest distance; ``conflict_frame``: its frame.
- ``end_x_ft``: the ego's lateral position at its last state (for failed merges: how far right of
  the lane line, 57.15 ft, it stayed).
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

from safeopt.merge.geometry import FRAME_S, box_distance, boxes_overlap, drac, time_to_collision
from safeopt.merge.kinematics import smoothed_derivative, smoothed_velocity
from safeopt.merge.scene import STATUS_FALLBACK, VehicleBatch
from safeopt.merge.sim import SLOTS, Rollout

__all__ = [
    "UNSAFE_DISTANCE_FT",
    "UNSAFE_TTC_S",
    "TTC_THRESHOLDS_S",
    "DRAC_CONFLICT_FT_S2",
    "COMFORT_LIMITS",
    "SWITCH_JUMP_FT",
    "slot_segments",
    "vehicle_first_values",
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


#: A slot's position jumping by more than this beyond its own velocity over one frame means the slot
#: now holds another vehicle (cars in one lane are at least a car length apart), ft.
SWITCH_JUMP_FT = 3.0


def slot_segments(slot: dict) -> np.ndarray:
    """(n, H + 1) int: the frame at which the identity segment holding each frame began.

    ``slot``: a :class:`~safeopt.merge.sim.Rollout` ``others[name]`` dict of (n, H + 1) arrays. A
    segment begins at frame 0, where the vehicle appears (``present`` turns True), and where its
    front centre moves by more than :data:`SWITCH_JUMP_FT` beyond ``(vx, vy)`` of the previous frame
    or its size changes (another vehicle took the slot).
    """
    x, y, vx, vy = slot["x"], slot["y"], slot["vx"], slot["vy"]
    pres = slot["present"]
    n, H1 = x.shape
    start = np.zeros((n, H1), bool)
    start[:, 0] = True
    if H1 > 1:
        with np.errstate(invalid="ignore"):
            jump = ((np.abs(x[:, 1:] - x[:, :-1] - vx[:, :-1]) > SWITCH_JUMP_FT)
                    | (np.abs(y[:, 1:] - y[:, :-1] - vy[:, :-1]) > SWITCH_JUMP_FT)
                    | (np.abs(slot["length"][:, 1:] - slot["length"][:, :-1]) > 0.5)
                    | (np.abs(slot["width"][:, 1:] - slot["width"][:, :-1]) > 0.5))
        start[:, 1:] = pres[:, 1:] & (~pres[:, :-1] | jump)
    idx = np.where(start, np.arange(H1)[None, :], 0)
    return np.maximum.accumulate(idx, axis=1)


def _continues(o: dict, p: dict, t: int) -> np.ndarray:
    """(n,) the vehicle in slot ``o`` at frame t is the one in slot ``p`` at t - 1 (same size, moved by
    its velocity within :data:`SWITCH_JUMP_FT`)."""
    with np.errstate(invalid="ignore"):
        return (o["present"][:, t] & p["present"][:, t - 1]
                & (np.abs(o["x"][:, t] - p["x"][:, t - 1] - p["vx"][:, t - 1]) <= SWITCH_JUMP_FT)
                & (np.abs(o["y"][:, t] - p["y"][:, t - 1] - p["vy"][:, t - 1]) <= SWITCH_JUMP_FT)
                & (np.abs(o["length"][:, t] - p["length"][:, t - 1]) <= 0.5)
                & (np.abs(o["width"][:, t] - p["width"][:, t - 1]) <= 0.5))


def vehicle_first_values(others: dict, dist: dict, ttc: dict) -> tuple[dict, dict, dict]:
    """Follow each vehicle across slots and frames; per slot (n, H + 1) arrays of the distance and TTC
    it had when it first entered the scene, and a bool mask of the frames where a vehicle enters.

    ``others``: a rollout's slots (:data:`~safeopt.merge.sim.SLOTS`); ``dist``, ``ttc``: per slot
    (n, H + 1) the ego's distance (ft) and TTC (s) to it. The vehicle in slot s at frame t is the one of
    slot s' at t - 1 when it moved by that one's velocity (within :data:`SWITCH_JUMP_FT`, same size;
    its own slot is tried first), so a car handed from "front2" to "front" keeps its first values;
    otherwise it enters at t (frame 0: every present vehicle).
    """
    names = list(others)
    n, H1 = others[names[0]]["x"].shape
    first_d = {s: np.full((n, H1), np.inf) for s in names}
    first_t = {s: np.full((n, H1), np.inf) for s in names}
    born = {s: np.zeros((n, H1), bool) for s in names}
    for t in range(H1):
        for s in names:
            o = others[s]
            cont = np.zeros(n, bool)
            fd, ft = dist[s][:, t].copy(), ttc[s][:, t].copy()
            if t > 0:
                for s2 in [s] + [q for q in names if q != s]:
                    m = _continues(o, others[s2], t) & ~cont
                    fd = np.where(m, first_d[s2][:, t - 1], fd)
                    ft = np.where(m, first_t[s2][:, t - 1], ft)
                    cont |= m
            first_d[s][:, t], first_t[s][:, t] = fd, ft
            born[s][:, t] = o["present"][:, t] & ~cont
    return first_d, first_t, born


def _flat(slot: dict, valid: np.ndarray) -> VehicleBatch:
    return VehicleBatch(x=slot["x"][valid], y=slot["y"][valid], vx=slot["vx"][valid], vy=slot["vy"][valid],
                        length=slot["length"][valid], width=slot["width"][valid], present=slot["present"][valid])


def _scatter(values: np.ndarray, valid: np.ndarray, fill: float) -> np.ndarray:
    out = np.full(valid.shape, fill)
    out[valid] = values
    return out


def episode_metrics(rollout: Rollout) -> pd.DataFrame:
    """One row per episode of ``rollout`` with the columns described in the module docstring."""
    r = rollout
    n, H1 = r.ego_x.shape
    valid = np.arange(H1)[None, :] <= r.steps[:, None]
    # ego velocities from smoothed positions, per episode (ft/frame)
    evx = np.zeros((n, H1))
    evy = np.zeros((n, H1))
    lon_acc = np.full((n, H1), np.nan)
    lat_acc = np.full((n, H1), np.nan)
    lon_jerk = np.full((n, H1), np.nan)
    lat_jerk = np.full((n, H1), np.nan)
    for i in range(n):
        k = int(r.steps[i]) + 1
        evx[i, :k] = smoothed_velocity(r.ego_x[i, :k])
        evy[i, :k] = smoothed_velocity(r.ego_y[i, :k])
        lon_acc[i, :k] = smoothed_derivative(r.ego_y[i, :k], 2) / FRAME_S**2
        lat_acc[i, :k] = smoothed_derivative(r.ego_x[i, :k], 2) / FRAME_S**2
        lon_jerk[i, :k] = smoothed_derivative(r.ego_y[i, :k], 3) / FRAME_S**3
        lat_jerk[i, :k] = smoothed_derivative(r.ego_x[i, :k], 3) / FRAME_S**3
    ego = VehicleBatch(x=r.ego_x[valid], y=r.ego_y[valid], vx=evx[valid], vy=evy[valid],
                       length=np.broadcast_to(r.ego_length[:, None], (n, H1))[valid],
                       width=np.broadcast_to(r.ego_width[:, None], (n, H1))[valid],
                       present=np.ones(int(valid.sum()), bool))
    dist, ttc, overlap = {}, {}, {}
    for s in SLOTS:
        other = _flat(r.others[s], valid)
        dist[s] = _scatter(box_distance(ego, other), valid, np.inf)
        ttc[s] = _scatter(time_to_collision(ego, other), valid, np.inf)
        overlap[s] = _scatter(boxes_overlap(ego, other).astype(float), valid, 0.0) > 0.5
    dr = np.maximum.reduce([
        _scatter(drac(ego, _flat(r.others["front"], valid)), valid, 0.0),
        _scatter(drac(ego, _flat(r.others["leader"], valid)), valid, 0.0),
        _scatter(drac(_flat(r.others["back"], valid), ego), valid, 0.0),
    ])
    # a pair overlapping from frame 0 on counts as a collision only after it first separated
    collided_with = {}
    for s in SLOTS:
        ov = overlap[s]
        separated = np.cumsum(~ov, axis=1) > 0
        collided_with[s] = np.any(ov & separated & valid, axis=1)
    collided = np.logical_or.reduce([collided_with[s] for s in SLOTS])
    # appeared vs created: the conflict's vehicle entered the scene already below the threshold
    first_d, first_t, born = vehicle_first_values({s: r.others[s] for s in SLOTS}, dist, ttc)
    created = {"collided": np.zeros(n, bool), "unsafe_distance": np.zeros(n, bool), "unsafe_ttc": np.zeros(n, bool)}
    n_switch = np.zeros(n, int)
    for s in SLOTS:
        n_switch += np.sum(valid & born[s] & (np.arange(H1)[None, :] > 0), axis=1)
        ov = overlap[s] & (np.cumsum(~overlap[s], axis=1) > 0) & valid
        created["collided"] |= np.any(ov & (first_d[s] >= UNSAFE_DISTANCE_FT), axis=1)
        created["unsafe_distance"] |= np.any((dist[s] < UNSAFE_DISTANCE_FT) & (first_d[s] >= UNSAFE_DISTANCE_FT),
                                             axis=1)
        created["unsafe_ttc"] |= np.any((ttc[s] < UNSAFE_TTC_S) & (first_t[s] >= UNSAFE_TTC_S), axis=1)
    slot_of_min = np.argmin(np.stack([dist[s].min(1) for s in SLOTS], axis=1), axis=1)
    d_all = np.minimum.reduce([dist[s] for s in SLOTS])
    t_all = np.minimum.reduce([ttc[s] for s in SLOTS])
    H = r.modified.shape[1]
    step_valid = np.arange(H)[None, :] < r.steps[:, None]
    mod = r.modified & step_valid
    n_mod = mod.sum(1)
    corr = np.where(mod, r.correction, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_corr = np.where(n_mod > 0, np.nansum(np.nan_to_num(corr), axis=1) / np.maximum(n_mod, 1), 0.0)
    max_corr = np.where(n_mod > 0, np.max(np.where(mod, r.correction, 0.0), axis=1), 0.0)

    def nanmax(a):
        return np.array([np.nanmax(row) if np.isfinite(row).any() else np.nan for row in a])

    def nanmin(a):
        return np.array([np.nanmin(row) if np.isfinite(row).any() else np.nan for row in a])

    min_d = d_all.min(1)
    min_t = t_all.min(1)
    fallback = ((r.status == STATUS_FALLBACK) & step_valid).sum(1)
    unsafe = {"collided": collided, "unsafe_distance": min_d < UNSAFE_DISTANCE_FT, "unsafe_ttc": min_t < UNSAFE_TTC_S}
    df = pd.DataFrame({
        "merge_id": list(r.merge_ids),
        "policy": r.policy,
        "traffic": r.traffic,
        "filter": r.filter,
        "outcome": r.outcome,
        "reason": r.reason,
        "steps": r.steps,
        "end_x_ft": r.ego_x[np.arange(n), r.steps],
        "start_conflict": r.start_conflict,
        "collided": collided,
        "collided_front": collided_with["front"],
        "collided_back": collided_with["back"],
        "collided_leader": collided_with["leader"],
        "min_distance_ft": min_d,
        "min_dist_front_ft": dist["front"].min(1),
        "min_dist_back_ft": dist["back"].min(1),
        "min_dist_leader_ft": dist["leader"].min(1),
        "start_distance_ft": d_all[:, 0],
        "min_ttc_s": min_t,
        "start_ttc_s": t_all[:, 0],
        "max_drac": dr.max(1),
        "unsafe_distance": min_d < UNSAFE_DISTANCE_FT,
        "unsafe_distance_new": (min_d < UNSAFE_DISTANCE_FT) & ~(d_all[:, 0] < UNSAFE_DISTANCE_FT),
        "unsafe_ttc": min_t < UNSAFE_TTC_S,
        "unsafe_ttc_new": (min_t < UNSAFE_TTC_S) & ~(t_all[:, 0] < UNSAFE_TTC_S),
        "collided_created": created["collided"] & collided,
        "collided_appeared": collided & ~created["collided"],
        "unsafe_distance_created": created["unsafe_distance"] & unsafe["unsafe_distance"],
        "unsafe_distance_appeared": unsafe["unsafe_distance"] & ~created["unsafe_distance"],
        "unsafe_ttc_created": created["unsafe_ttc"] & unsafe["unsafe_ttc"],
        "unsafe_ttc_appeared": unsafe["unsafe_ttc"] & ~created["unsafe_ttc"],
        "slot_switches": n_switch,
        "conflict_slot": np.where(np.isfinite(min_d), np.asarray(SLOTS)[slot_of_min], ""),
        "conflict_frame": np.where(np.isfinite(min_d), np.argmin(d_all, axis=1), -1),
        "fallback_steps": fallback,
        "filter_steps": n_mod,
        "filter_share": n_mod / np.maximum(r.steps, 1),
        "activated": n_mod > 0,
        "mean_correction": mean_corr,
        "max_correction": max_corr,
        "min_lon_acc": nanmin(lon_acc),
        "max_lon_acc": nanmax(lon_acc),
        "max_abs_lat_acc": nanmax(np.abs(lat_acc)),
        "max_abs_lon_jerk": nanmax(np.abs(lon_jerk)),
        "max_abs_lat_jerk": nanmax(np.abs(lat_jerk)),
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
    of the min distance and min TTC, comfort violations.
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
                "failed_gore": int((g.reason == "gore").sum()),
                "failed_traffic_end": int((g.reason == "traffic_end").sum()),
                "collided": int(g.collided.sum()),
                "collided_front": int(g.collided_front.sum()),
                "collided_back": int(g.collided_back.sum()),
                "collided_leader": int(g.collided_leader.sum()),
                "start_conflict": int(g.start_conflict.sum()),
                "unsafe_distance": int(g.unsafe_distance.sum()),
                "unsafe_distance_new": int(g.unsafe_distance_new.sum()),
                "unsafe_ttc": int(g.unsafe_ttc.sum()),
                "unsafe_ttc_new": int(g.unsafe_ttc_new.sum()),
                **{f"{k}_{w}": int(g[f"{k}_{w}"].sum()) for k in ("collided", "unsafe_distance", "unsafe_ttc")
                   for w in ("created", "appeared")},
                "slot_switches": int(g.slot_switches.sum()),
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
