"""Figures of single episodes: one frame of the road, or an animation of the whole episode.

Drawn as the published simulator draws (Local_Y along the road, Local_X downwards, lane lines every
12 ft, the ramp edge and the Cahuenga gore): the controlled car in blue, the human's recorded car as
a light-blue shadow (thesis Figure 16), the recorded target-lane cars in yellow, the other merging
cars in orange, the closed world's synthetic lane-5 cars in plum, each labelled with its track id
(and its role: front, back, leader, follower). A legend beside the road names every box and line;
the title gives the policy, the traffic and the episode's outcome in words, the axes their units.
"""

from __future__ import annotations

import numpy as np

from safeopt.merge.data import GORE_Y_FT, MERGE_X_FT
from safeopt.merge.geometry import box_distance
from safeopt.merge.rollout import ROLES, Rollout
from safeopt.merge.scene import VehicleBatch
from safeopt.merge.world.entry import KIND_SYNTHETIC
from safeopt.merge.world.tracks import KIND_MERGING

__all__ = ["scene_snapshot", "scene_animation", "closest_frame", "outcome_words", "traffic_words"]

#: Box colours: target-lane (recorded), other merging car, synthetic target-lane car.
_COLOURS = {KIND_MERGING: "orange", KIND_SYNTHETIC: "plum"}
_TARGET_LANE = "gold"


def outcome_words(r: Rollout, i: int) -> str:
    """Episode ``i``'s outcome in words (``merged into lane 5 at step 42``, ``collided with track 893
    (from behind) at step 16``, ...)."""
    out, why, step = str(r.outcome[i]), str(r.reason[i]), int(r.steps[i])
    if out == "merged":
        return f"merged into lane 5 at step {step}"
    if out == "collided":
        behind = " from behind" if bool(r.collided_from_behind[i]) else ""
        return f"collided with track {int(r.collided_track[i])}{behind} at step {int(r.collided_step[i])}"
    if out == "failed":
        return f"failed: reached the gore unmerged at step {step}"
    if why == "time_limit":
        return f"unresolved: still unmerged at the time limit (step {step})"
    if why == "recording_end":
        return f"unresolved: the recording ended first (step {step})"
    return f"{out} ({why}) at step {step}"


def traffic_words(r: Rollout, i: int) -> str:
    """The traffic of episode ``i`` in words."""
    if r.traffic == "closed":
        fill = (r.world_kind[i] == KIND_SYNTHETIC).any()
        return "closed traffic (IDM" + (", synthetic lane-5 fill)" if fill else ", recorded vehicles only)")
    if r.traffic == "replay":
        return "replayed traffic"
    return f"{r.traffic} traffic"


def _draw_road(ax) -> None:
    kw = {"color": "black", "ls": "-.", "lw": 0.6}
    for k in range(1, 5):
        ax.plot([195, 1405], [12 * k, 12 * k], **kw, label="lane lines (every 12 ft)" if k == 1 else None)
    ax.plot([470, 1405], [60, 60], **kw)
    ax.plot([195, 540], [60, 60], color="tab:blue", lw=1, label="road edges")
    ax.plot([370.5, 540], [82 - 12, 72 - 12], color="c", lw=1, label="on-ramp edges")
    ax.plot([370.5, 540], [82, 72], color="c", lw=1)
    ax.plot([540, 1405], [72, 72], color="tab:blue", lw=1)
    ax.plot([GORE_Y_FT, GORE_Y_FT], [60, 72], color="red", lw=1.5, label=f"gore (Local_Y {GORE_Y_FT} ft)")
    ax.axhline(MERGE_X_FT, color="tab:green", lw=0.5, ls=":", label=f"merged: left of Local_X {MERGE_X_FT} ft")


def _box(ax, x, y, length, width, **kw) -> None:
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((y - length, x - width / 2), length, width, **kw))


def _kind_of(r: Rollout, i: int, track: int) -> int:
    w = np.flatnonzero(r.world_track[i] == track)
    return int(r.world_kind[i, w[0]]) if w.size else -1


def _draw_frame(ax, r: Rollout, i: int, t: int, window_ft: float = 250.0) -> None:
    ax.clear()
    _draw_road(ax)
    t = int(min(t, r.steps[i]))
    role_of = {int(r.role_track[ro][i, t]): ro for ro in ROLES if r.role_track[ro][i, t] >= 0}
    for j in np.flatnonzero(r.near["present"][i, :, t]):
        trk = int(r.near["track"][i, j, t])
        colour = _COLOURS.get(_kind_of(r, i, trk), _TARGET_LANE)
        x, y = r.near["x"][i, j, t], r.near["y"][i, j, t]
        _box(ax, x, y, r.near["length"][i, j, t], r.near["width"][i, j, t], fc=colour, ec="k", lw=0.5)
        ax.text(y - r.near["length"][i, j, t] / 2, x, f"{trk}" + (f" {role_of[trk]}" if trk in role_of else ""),
                fontsize=6, ha="center", va="center", clip_on=True)
    if t < r.human_x.shape[1] and np.isfinite(r.human_x[i, t]):
        _box(ax, r.human_x[i, t], r.human_y[i, t], r.ego_length[i], r.ego_width[i],
             fc=(0, 1, 1, 0.35), ec=(0, 0, 0, 0.6), lw=0.5, label="human (recorded)")
    _box(ax, r.ego_x[i, t], r.ego_y[i, t], r.ego_length[i], r.ego_width[i], fc=(0, 0.6, 1), ec="k", lw=0.5,
         label=f"ego: {_policy_name(r)} (controlled)")
    _box(ax, np.nan, np.nan, 0, 0, fc=_TARGET_LANE, ec="k", lw=0.5, label="recorded target-lane car")
    _box(ax, np.nan, np.nan, 0, 0, fc=_COLOURS[KIND_MERGING], ec="k", lw=0.5, label="recorded merging car")
    if (r.world_kind[i] == KIND_SYNTHETIC).any():
        _box(ax, np.nan, np.nan, 0, 0, fc=_COLOURS[KIND_SYNTHETIC], ec="k", lw=0.5, label="synthetic target-lane car")
    y0 = r.ego_y[i, t]
    ax.set_xlim(y0 - window_ft / 2, y0 + window_ft / 2)
    ax.set_ylim(80, 40)
    ax.set_xlabel("Local_Y (ft, direction of travel)")
    ax.set_ylabel("Local_X (ft, lateral)")
    ax.set_title(f"merge {r.merge_ids[i]}: {_policy_name(r)} in {traffic_words(r, i)}\n"
                 f"step {t} ({0.1 * t:.1f} s); outcome: {outcome_words(r, i)}; labels: track id and role",
                 fontsize=8)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=6, frameon=False)


def _policy_name(r: Rollout) -> str:
    name = r.policy or "policy"
    return f"{name}+{r.filter}" if getattr(r, "filter", "") and f"+{r.filter}" not in name else name


def closest_frame(rollout: Rollout, i: int) -> int:
    """The state of episode ``i`` at which the ego is closest to another vehicle (box distance)."""
    r = rollout
    k = int(r.steps[i]) + 1
    ego = VehicleBatch(x=r.ego_x[i, :k, None], y=r.ego_y[i, :k, None], vx=np.zeros((k, 1)), vy=np.zeros((k, 1)),
                       length=np.full((k, 1), r.ego_length[i]), width=np.full((k, 1), r.ego_width[i]),
                       present=np.ones((k, 1), bool))
    other = VehicleBatch(**{f: r.near[f][i, :, :k].T for f in ("x", "y", "vx", "vy", "length", "width", "present")})
    d = box_distance(ego, other).min(axis=1, initial=np.inf)
    return int(np.argmin(d)) if np.isfinite(d).any() else k // 2


def scene_snapshot(rollout: Rollout, i: int, t: int | None = None):
    """One frame of episode ``i`` (default: the frame of its smallest distance to another vehicle)."""
    import matplotlib.pyplot as plt

    if t is None:
        t = closest_frame(rollout, i)
    fig, ax = plt.subplots(figsize=(11, 3.4))
    _draw_frame(ax, rollout, i, t)
    fig.tight_layout()
    return fig


def scene_animation(rollout: Rollout, i: int, *, stride: int = 2):
    """A matplotlib animation of episode ``i`` (every ``stride``-th frame), for a GIF."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation

    fig, ax = plt.subplots(figsize=(11, 3.4))
    fig.subplots_adjust(left=0.07, right=0.74, top=0.84, bottom=0.16)
    frames = list(range(0, int(rollout.steps[i]) + 1, stride))
    anim = FuncAnimation(fig, lambda t: _draw_frame(ax, rollout, i, t), frames=frames, interval=100 * stride)
    return fig, anim
