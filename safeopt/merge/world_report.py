"""The world's sections of ``summary.md``: the world audit (vehicles, entries, dropped, ghosts,
saturations, created/appeared), the closed world's lane-5 density audit, closed traffic with the fill
off and on, and the recorded human row's overlaps, each traced to the rows it comes from.

Tables are built here; :mod:`safeopt.experiments.merge` assembles them into its report.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from safeopt.merge.data import DEFAULT_OTHER_WIDTH_FT
from safeopt.merge.report import md_table
from safeopt.merge.rollout import Rollout
from safeopt.merge.world.lane5 import REGION_FT
from safeopt.merge.world.limits import VehicleLimits, limit_violations

__all__ = [
    "AUDIT_COLUMNS",
    "FILL_COLUMNS",
    "world_audit_markdown",
    "lane5_density_markdown",
    "traffic_fill_markdown",
    "human_collisions",
    "human_collisions_markdown",
]


#: Columns of the world audit (per traffic mode and policy).
AUDIT_COLUMNS = (
    "policy", "traffic", "vehicles_per_episode", "boundary_entries", "driven_vehicles", "ghost_frames",
    "saturated_steps", "saturated_episodes", "world_saturated_steps", "collided_created", "collided_appeared",
    "unsafe_distance_created", "unsafe_distance_appeared", "unsafe_ttc_created", "unsafe_ttc_appeared",
)


def _past_line(counts: dict) -> str:
    """The closed world's vehicles past their records at the first state
    (:func:`~safeopt.merge.world.traffic.past_start_counts`)."""
    if not any(counts.values()):
        return ""
    leave = (f" {counts['leave']} vehicle-episode pairs have a lead-out that is dropped within the episode: "
             "such a car leaves there, unless it reacted before (the recording shows no room for it)."
             if "leave" in counts else "")
    return (f" Vehicles whose records ended before the first state: {counts['placed']} placed on their lead-outs "
            "(their last record moved on at its last speed with lane keeping, within the vehicle limits, keeping "
            "where it can s0 + v T behind the vehicle ahead, never closer than s0; a car follows its lead-out "
            "until it reacts, safeopt.merge.world.past), "
            f"{counts['dropped']} left out where no admissible place was left or a recorded car behind "
            "squeezed it closer than that (their lead-out was dropped) and "
            f"{counts['dropped_ego']} that would have started within 3.3 ft of the ego (vehicle-episode pairs)."
            + leave)


def world_audit_markdown(summary: pd.DataFrame, audit, overlaps: dict | None = None) -> str:
    """The world audit of summary.md: how the tracks were built (``audit``: a
    :class:`~safeopt.merge.world.tracks.TrackAudit`), the world's own consistency (``overlaps``:
    traffic -> (pairs (n,), of them with an extrapolated vehicle (n,)[, the vehicles past their records
    at the first state, :func:`~safeopt.merge.world.traffic.past_start_counts`]) at the first state, from
    :func:`~safeopt.merge.world.traffic.overlapping_pairs`) and, per traffic mode and policy, the
    world's vehicles, boundary entries, ghosts, saturated steps and the created/appeared split."""
    a = audit
    consistency = [
        f"- {traffic}: at the first state {int(o[0].sum())} pairs of other vehicles overlap each other "
        f"({int((o[0] > 0).sum())} of {o[0].shape[0]} episodes), {int(o[1].sum())} of them involving a car placed "
        "before its first record (closed: on its lead-in from the upstream edge, safeopt.merge.world.entry)."
        + (_past_line(o[2]) if len(o) > 2 else "") for traffic, o in (overlaps or {}).items()]
    lines = [
        "## World audit", "",
        f"- tracks: {a.lane5_tracks} target-lane cars from {a.lane5_records} yielding/front records "
        f"({a.duplicate_records} duplicates of one car seen by several merges, {a.own_row_records} that are a "
        f"merging car's own row); {a.measured_lengths} of them with a length measured from a front/back pair, the "
        "rest 15 ft; frames where one track's records disagree by > 3 ft: "
        f"{a.conflict_frames}.",
        f"- the ego's own car after its recording (ghosts): {a.ghost_links} merging cars continue in "
        f"{a.ghost_records} target-lane records, recognised as themselves and never an obstacle to their own "
        "episode; `ghost_frames` below counts recorded frames at which any world vehicle still sat on the "
        "human's own car (0: every ghost removed).",
        f"- own-lane leaders: {a.leader_frames} merge frames name one; {a.leaders_merging} are a merging car "
        f"(its real position), {a.leaders_lane5} another track, {a.leaders_dropped} frames dropped "
        f"({a.leader_vehicles_dropped} distinct vehicles with no position in the files).",
        f"- own-lane followers: {a.follower_frames} merge frames name one; {a.followers_merging} are a merging "
        f"car, {a.followers_lane5} another track, {a.followers_dropped} frames dropped "
        f"({a.follower_vehicles_dropped} distinct vehicles).", *consistency, "",
        md_table(summary[summary.subset == "all"][list(AUDIT_COLUMNS)]), "",
    ]
    return "\n".join(lines)


#: Columns of the closed-world comparison with the lane-5 fill on and off.
FILL_COLUMNS = ("merged", "failed", "collided", "unsafe_distance", "mean_correction")


#: Columns of the density audit's table (those present), and their headers.
_DENSITY_COLUMNS = {
    "records_median": "records alone", "episodes_recorded_median": "episodes, fill off",
    "episodes_recorded_vs_implied": "off vs implied", "episodes_recorded_speed_ft_s": "speed, fill off (ft/s)",
    "episodes_filled_median": "episodes, fill on",
    "episodes_filled_vs_implied": "on vs implied", "episodes_filled_speed_ft_s": "speed, fill on (ft/s)",
    "recorded_median": "file run, off", "filled_median": "file run, on", "lane5_speed_ft_s": "recorded speed (ft/s)",
    "spacing_ft": "merge spacing (ft)", "implied": "implied"}


def lane5_density_markdown(density: pd.DataFrame, *, figure: str | None = None) -> str:
    """The density audit of the closed world's target lane (``density``:
    :func:`~safeopt.merge.world.density.density_table`, with or without the fill's and the episodes'
    columns)."""
    lo, hi = REGION_FT
    d = density.assign(**{c: density[c].map(lambda v: f"{v:+.0%}") for c in density.columns
                          if c.endswith("_vs_implied")})
    cols = [c for c in _DENSITY_COLUMNS if c in d.columns]
    lines = ["## The closed world's target lane: density audit", "",
             f"Lane-5 vehicles (front left of 60 ft, merged cars included) with Local_Y {lo:.0f}-{hi:.0f} ft, "
             "median per frame. 'episodes': as the closed episodes realise it, every episode and state of the "
             "human's recording, the ego driving the human's positions (fill on: the first fill seed); "
             "'records alone': a car counts only at its recorded frames; 'file run': every vehicle of the file "
             "as the closed world plans it (lead-ins, records, then the last speed), without an ego (the "
             "ground the fill is placed on); 'implied': the region's length over the median spacing around "
             "the mergers (front gap + front length). Goal: the episodes with the fill within +-15 % of the "
             "implied density.", "",
             md_table(d[["file"] + cols].rename(columns=_DENSITY_COLUMNS)), "",
             "Where the file run's recorded vehicles are (mean per frame): "
             + "; ".join(f"{r.file}: {r.recorded_lead_in_mean:.1f} on lead-ins, {r.recorded_records_mean:.1f} "
                         f"on records, {r.recorded_past_mean:.1f} past their records (last speed)"
                         for r in density.itertuples()) + ".", ""]
    if "synthetic_vehicles" in density.columns:
        lines += ["Synthetic vehicles: " + "; ".join(
            f"{r.file}: {r.synthetic_vehicles} entered, {r.synthetic_removed} removed for an overlap, "
            f"{r.synthetic_mean:.1f} in the region per frame of the file run" for r in density.itertuples()) + ".", ""]
    if figure:
        lines += [f"![lane-5 density over time]({figure})", ""]
    return "\n".join(lines)


def traffic_fill_markdown(fill_summary: pd.DataFrame) -> str:
    """Closed-world results (``fill_summary``: rows of the "all" subset with columns ``fill``,
    ``seed``, ``policy`` and :data:`FILL_COLUMNS`) with the fill off and on, mean (min-max) over the
    fill seeds."""
    on = fill_summary[fill_summary.fill != "none"]
    off = fill_summary[fill_summary.fill == "none"].set_index("policy")
    seeds = sorted(on.seed.unique().tolist())
    rows = []
    for pol, g in on.groupby("policy", sort=False):
        row = {"policy": pol}
        for c in FILL_COLUMNS:
            row[f"{c} off"] = off.loc[pol, c] if pol in off.index else float("nan")
            row[f"{c} on"] = f"{g[c].mean():.3g} ({g[c].min():.3g}-{g[c].max():.3g})"
        rows.append(row)
    lines = ["## Closed traffic with the synthetic lane-5 fill off and on", "",
             f"All simulated merges, fill off and on (fill seeds {seeds}: mean (min-max)); the merge command's "
             "seed (split and training) is the same in every row. The main tables above are closed traffic with "
             f"the fill on (seed {seeds[0] if seeds else 0})"
             + ("; a default run uses one fill seed, `--fill-seeds 0 1 2` reports three." if len(seeds) < 3 else ".")
             + " Fill off: `--traffic-fill none`.", "", md_table(pd.DataFrame(rows)), ""]
    return "\n".join(lines)


def _recorded_motion(r: Rollout, i: int, trk: int, t: int, span: int = 3) -> tuple[str, float]:
    """The limits of :class:`~safeopt.merge.world.limits.VehicleLimits` that track ``trk``'s recorded motion
    exceeds within ``span`` states of state t in episode i (its positions as the replayed world shows them,
    frame to frame), and its largest lateral acceleration there, ft/s^2."""
    pos = []
    for s in range(max(0, t - span), min(r.near["x"].shape[2], t + span + 1)):
        j = np.flatnonzero((r.near["track"][i, :, s] == trk) & r.near["present"][i, :, s])
        pos.append((r.near["x"][i, j[0], s], r.near["y"][i, j[0], s]) if j.size else (np.nan, np.nan))
    steps = np.diff(np.asarray(pos, float), axis=0)
    ok = np.isfinite(steps).all(axis=1)
    pairs = np.flatnonzero(ok[:-1] & ok[1:])
    if pairs.size == 0:
        return "", float("nan")
    prev, nxt = steps[pairs], steps[pairs + 1]
    bad = limit_violations(prev, nxt, VehicleLimits())
    names = ", ".join(k for k, v in bad.items() if v.any())
    return names, round(float(np.max(np.abs(nxt[:, 0] - prev[:, 0])) / 0.01), 1)


def human_collisions(rollout: Rollout, tracks) -> pd.DataFrame:
    """The recorded human row's overlaps, one row per episode: the track, its kind, the step, and by
    how much the boxes overlap laterally and longitudinally there (ft); where the other's width comes
    from (measured: a merging car's own rows; default: the
    :data:`~safeopt.merge.data.DEFAULT_OTHER_WIDTH_FT` of every target-lane car); and which
    vehicle limits the other's recorded motion exceeds within 3 frames of it, with its largest lateral
    acceleration there (ft/s^2; :func:`_recorded_motion`): a recorded track beyond the limits is video
    tracking, not a motion a car can make."""
    r = rollout
    rows = []
    for i in np.flatnonzero(r.human_collided):
        t, trk = int(r.collided_step[i]), int(r.collided_track[i])
        j = np.flatnonzero(r.near["track"][i, :, t] == trk)
        if j.size == 0:
            continue
        j = j[0]
        x, y = r.near["x"][i, j, t], r.near["y"][i, j, t]
        L, W = r.near["length"][i, j, t], r.near["width"][i, j, t]
        lat = 0.5 * (W + r.ego_width[i]) - abs(x - r.ego_x[i, t])
        lon = min(y, r.ego_y[i, t]) - max(y - L, r.ego_y[i, t] - r.ego_length[i])
        kind = "merging car" if tracks.kind[trk] == 0 else "target-lane car"
        beyond, lat_acc = _recorded_motion(r, i, trk, t)
        rows.append((r.merge_ids[i], t, trk, kind, round(float(lat), 3), round(float(lon), 2),
                     round(float(r.ego_x[i, t]), 2), round(float(x), 2), float(r.ego_width[i]), float(W),
                     "measured" if tracks.kind[trk] == 0 else "default", beyond or "none", lat_acc))
    return pd.DataFrame(rows, columns=["merge_id", "step", "track", "kind", "lateral_overlap_ft",
                                       "longitudinal_overlap_ft", "human_x", "other_x", "human_width", "other_width",
                                       "other_width_source", "other_beyond_limits", "other_max_lat_acc_ft_s2"])


def human_collisions_markdown(table: pd.DataFrame) -> str:
    """summary.md's explanation of each overlap in the recorded human row."""
    lines = ["## The recorded human row's overlaps", ""]
    if table.empty:
        return "\n".join(lines + ["None: no recorded human car's box meets another vehicle's.", ""])
    lines += [
        "Each is the recording as it is: side by side, the two boxes overlap laterally by a fraction of a foot "
        "while the human drives on or next to the lane line, so the recorded positions and the widths (the "
        f"merging cars' from NGSIM, the target-lane cars' the {DEFAULT_OTHER_WIDTH_FT:g} ft default) decide it; no "
        "car ran into another.",
        f"`other_width_source`: measured (a merging car's own rows) or the {DEFAULT_OTHER_WIDTH_FT:g} ft default of a "
        "target-lane car, which no record measures (the median width of the merging cars, the only widths "
        "measured); `other_beyond_limits`: the vehicle limits that the other's recorded motion "
        "exceeds within 3 frames of the overlap (docs/merging.md, \"Vehicle limits\"; a lateral acceleration of "
        "several g is video tracking, not a motion a car makes), with its largest lateral acceleration there.",
        "", md_table(table), "",
    ]
    return "\n".join(lines)
