"""Tables and figures of the chapter-5 comparison (built here, written by :mod:`safeopt.cli.merge`).

Figures follow the published simulator's drawing (Local_Y along the road, Local_X downwards, lane
lines every 12 ft, the ramp edge and the Cahuenga gore): the controlled car in blue, the human's
recorded car as a light-blue shadow (thesis Figure 16), the other cars in yellow.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from safeopt.merge.data import GORE_Y_FT, MERGE_X_FT
from safeopt.merge.experiment import THESIS_REFERENCE
from safeopt.merge.sim import SLOTS, Rollout

__all__ = [
    "SUMMARY_COLUMNS",
    "summary_markdown",
    "trajectories_frame",
    "activation_bars",
    "comparison_bars",
    "scene_snapshot",
    "scene_animation",
    "pick_showcase_merge",
    "closest_frame",
    "filter_goals",
    "goal_misses",
    "goals_markdown",
    "paired_filter_figure",
    "pick_missed_merge",
    "GOALS",
]

#: Columns of summary.md's main table (summary.csv holds every column).
SUMMARY_COLUMNS = (
    "policy", "traffic", "episodes", "merged", "failed", "collided", "collided_front", "collided_back",
    "collided_leader", "collided_created", "unsafe_distance", "unsafe_distance_created", "unsafe_ttc",
    "unsafe_ttc_created", "activations", "activations_pct", "modified_steps_pct", "mean_correction",
    "fallback_steps", "filter_ms_per_step", "min_distance_p5_ft", "min_distance_p25_ft", "min_distance_p50_ft",
    "min_ttc_p5_s", "min_ttc_p25_s", "min_ttc_p50_s",
)


def _md_table(df: pd.DataFrame) -> str:
    def fmt(v):
        if isinstance(v, (float, np.floating)):
            return "-" if np.isnan(v) else "inf" if np.isinf(v) else f"{v:.3g}" if abs(v) < 1 else f"{v:.2f}"
        return str(v)

    head = "| " + " | ".join(df.columns) + " |"
    rule = "|" + "|".join("---" for _ in df.columns) + "|"
    body = ["| " + " | ".join(fmt(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join([head, rule, *body])


def _thesis_side_by_side(summary: pd.DataFrame) -> list[str]:
    """Rows "quantity | thesis | here" for the replayed-traffic run over all merges (where present)."""
    part = summary[(summary.subset == "all")]

    def row(policy, traffic="replay"):
        r = part[(part.policy == policy) & (part.traffic == traffic)]
        return None if r.empty else r.iloc[0]

    f, h = row("bc+rule"), row("human", "recorded")
    out = ["| quantity | thesis | here |", "|---|---|---|"]
    if f is not None:
        out += [
            f"| filter activations | {THESIS_REFERENCE['filter activations']} | {int(f.activations)} of "
            f"{int(f.episodes)} ({f.activations_pct:.1f}%) |",
            f"| BC + filter: crashes | 0 | {int(f.collided)} (front {int(f.collided_front)}, back "
            f"{int(f.collided_back)}, own-lane leader {int(f.collided_leader)}) |",
            f"| BC + filter: unsafe merges | 0 | {int(f.unsafe_distance)} (distance < 3.3 ft), {int(f.unsafe_ttc)} "
            "(TTC < 1.5 s) |",
            f"| BC + filter: failed merges | 3 | {int(f.failed)} (gore {int(f.failed_gore)}, traffic end "
            f"{int(f.failed_traffic_end)}) |",
        ]
    if h is not None:
        out.append(f"| human drivers: unsafe maneuvers | 6 (undefined) | {int(h.unsafe_distance)} (distance < 3.3 ft), "
                   f"{int(h.unsafe_ttc)} (TTC < 1.5 s) |")
    return out + [""]


def summary_markdown(summary: pd.DataFrame, *, bc_errors: dict, sim_seconds: dict, notes: list[str],
                     goals: str | None = None) -> str:
    """summary.md: the table per subset ("all", "test"), the filter goals (``goals``: the markdown of
    :func:`goals_markdown`, if given), the BC test error, timings, the thesis's figures and the
    definitions."""
    lines = ["# Chapter 5: merging on the NGSIM US-101 on-ramp", ""]
    for sub, title in (("all", "All merges"), ("test", "Held-out test merges only (never seen in training)")):
        part = summary[summary.subset == sub]
        if part.empty:
            continue
        lines += [f"## {title} ({int(part.episodes.iloc[0])} merges)", "", _md_table(part[list(SUMMARY_COLUMNS)]), ""]
    if goals:
        lines += [goals, ""]
    lines += ["## Beside the thesis (section 5.2.5: 280 merges, replayed traffic)", ""]
    lines += _thesis_side_by_side(summary)
    lines += ["", "## BC network error per output (ft/frame, by-merge split)", ""]
    err = pd.DataFrame([{"split": s, "output": o, "rmse": v["rmse"], "mae": v["mae"]}
                        for s, outs in bc_errors.items() for o, v in outs.items()])
    lines += [_md_table(err), "", "## Simulation time (s, all merges of a run at once)", ""]
    lines += [f"- {p} / {t}: {s:.2f}" for (p, t), s in sim_seconds.items()]
    lines += ["", "## Definitions and notes", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(lines)


def trajectories_frame(rollout: Rollout) -> pd.DataFrame:
    """Per step of every episode: the ego's position and size, the raw and filtered action, the
    filter status, and the front/back/leader vehicles' positions (front) and sizes."""
    r = rollout
    n, H1 = r.ego_x.shape
    ii, tt = np.nonzero(np.arange(H1)[None, :] <= r.steps[:, None])
    H = r.action.shape[1]
    ts = np.minimum(tt, H - 1)
    has_action = tt < r.steps[ii]
    data = {
        "policy": r.policy, "traffic": r.traffic, "merge_id": np.asarray(r.merge_ids)[ii], "step": tt,
        "ego_x": r.ego_x[ii, tt], "ego_y": r.ego_y[ii, tt],
        "ego_length": r.ego_length[ii], "ego_width": r.ego_width[ii],
        "a_bc_x": np.where(has_action, r.action_bc[ii, ts, 0], np.nan),
        "a_bc_y": np.where(has_action, r.action_bc[ii, ts, 1], np.nan),
        "a_x": np.where(has_action, r.action[ii, ts, 0], np.nan),
        "a_y": np.where(has_action, r.action[ii, ts, 1], np.nan),
        "filter_status": np.where(has_action, r.status[ii, ts], -1),
    }
    for s in SLOTS:
        for f in ("x", "y", "length", "width", "present"):
            data[f"{s}_{f}"] = r.others[s][f][ii, tt]
    return pd.DataFrame(data)


def activation_bars(summary: pd.DataFrame):
    """Bar chart: share of merges on which each filter acted, per traffic mode and subset, with the
    thesis's 12.5 %."""
    import matplotlib.pyplot as plt

    part = summary[summary.policy.str.contains(r"\+")]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    labels = [f"{p}\n{t} / {s}" for p, t, s in zip(part.policy, part.traffic, part.subset)]
    ax.bar(labels, part.activations_pct, color="tab:blue")
    for k, (v, c) in enumerate(zip(part.activations_pct, part.activations)):
        ax.text(k, v, f"{int(c)}", ha="center", va="bottom")
    ax.axhline(12.5, color="tab:red", ls="--", label="thesis: 35 of 280 (12.5%)")
    ax.set_ylabel("merges with >= 1 filtered step (%)")
    ax.legend()
    fig.tight_layout()
    return fig


def comparison_bars(summary: pd.DataFrame, *, subset: str = "all"):
    """Grouped bars per policy of merged / failed / collided / unsafe (both definitions), one panel
    per traffic mode (the human row in every panel)."""
    import matplotlib.pyplot as plt

    part = summary[summary.subset == subset]
    human = part[part.policy == "human"]
    modes = [t for t in part.traffic.unique() if t != "recorded"]
    metrics = ("merged", "failed", "collided", "unsafe_distance", "unsafe_ttc")
    fig, axes = plt.subplots(1, max(len(modes), 1), figsize=(6 * max(len(modes), 1), 3.8), squeeze=False)
    for ax, mode in zip(axes[0], modes):
        rows = pd.concat([human, part[part.traffic == mode]])
        width = 0.8 / len(rows)
        for k, row in enumerate(rows.itertuples(index=False)):
            vals = [getattr(row, m) for m in metrics]
            ax.bar(np.arange(len(metrics)) + k * width, vals, width, label=row.policy)
        ax.set_xticks(np.arange(len(metrics)) + 0.4 - width / 2, metrics, rotation=15)
        ax.set_title(f"{mode} traffic ({subset}: {int(rows.episodes.iloc[0])} merges)")
        ax.set_ylabel("merges")
        ax.legend()
    fig.tight_layout()
    return fig


def _draw_road(ax) -> None:
    kw = {"color": "black", "ls": "-.", "lw": 0.6}
    for k in range(1, 5):
        ax.plot([195, 1405], [12 * k, 12 * k], **kw)
    ax.plot([470, 1405], [60, 60], **kw)
    ax.plot([195, 540], [60, 60], color="tab:blue", lw=1)
    ax.plot([370.5, 540], [82 - 12, 72 - 12], color="c", lw=1)
    ax.plot([370.5, 540], [82, 72], color="c", lw=1)
    ax.plot([540, 1405], [72, 72], color="tab:blue", lw=1)
    ax.plot([GORE_Y_FT, GORE_Y_FT], [60, 72], color="red", lw=1.5)
    ax.axhline(MERGE_X_FT, color="tab:green", lw=0.5, ls=":")


def _box(ax, x, y, length, width, **kw) -> None:
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((y - length, x - width / 2), length, width, **kw))


def _draw_frame(ax, r: Rollout, i: int, t: int, window_ft: float = 250.0) -> None:
    ax.clear()
    _draw_road(ax)
    t = int(min(t, r.steps[i]))
    for s in SLOTS:
        o = r.others[s]
        if o["present"][i, t]:
            _box(ax, o["x"][i, t], o["y"][i, t], o["length"][i, t], o["width"][i, t], fc="gold", ec="k", lw=0.5)
    if t < r.human_x.shape[1] and np.isfinite(r.human_x[i, t]):
        _box(ax, r.human_x[i, t], r.human_y[i, t], r.ego_length[i], r.ego_width[i],
             fc=(0, 1, 1, 0.35), ec=(0, 0, 0, 0.6), lw=0.5, label="human (recorded)")
    _box(ax, r.ego_x[i, t], r.ego_y[i, t], r.ego_length[i], r.ego_width[i], fc=(0, 0.6, 1), ec="k", lw=0.5,
         label=r.policy)
    y0 = r.ego_y[i, t]
    ax.set_xlim(y0 - window_ft / 2, y0 + window_ft / 2)
    ax.set_ylim(80, 40)
    ax.set_xlabel("Local_Y (ft)")
    ax.set_ylabel("Local_X (ft)")
    ax.set_title(f"{r.merge_ids[i]} {r.policy} / {r.traffic}: frame {t} ({r.outcome[i]}, {r.reason[i]})")
    ax.legend(loc="upper left", fontsize=7)


def closest_frame(rollout: Rollout, i: int) -> int:
    """The frame of episode ``i`` at which the ego is closest to another car (box distance)."""
    from safeopt.merge.geometry import box_distance
    from safeopt.merge.scene import VehicleBatch

    r = rollout
    k = int(r.steps[i]) + 1
    ego = VehicleBatch(x=r.ego_x[i, :k], y=r.ego_y[i, :k], vx=np.zeros(k), vy=np.zeros(k),
                       length=np.full(k, r.ego_length[i]), width=np.full(k, r.ego_width[i]), present=np.ones(k, bool))
    d = np.full(k, np.inf)
    for s in SLOTS:
        o = r.others[s]
        other = VehicleBatch(**{f: o[f][i, :k] for f in ("x", "y", "vx", "vy", "length", "width", "present")})
        d = np.minimum(d, box_distance(ego, other))
    return int(np.argmin(d)) if np.isfinite(d).any() else k // 2


def scene_snapshot(rollout: Rollout, i: int, t: int | None = None):
    """One frame of episode ``i`` (default: the frame of its smallest distance to another car)."""
    import matplotlib.pyplot as plt

    if t is None:
        t = closest_frame(rollout, i)
    fig, ax = plt.subplots(figsize=(9, 2.8))
    _draw_frame(ax, rollout, i, t)
    fig.tight_layout()
    return fig


def scene_animation(rollout: Rollout, i: int, *, stride: int = 2):
    """A matplotlib animation of episode ``i`` (every ``stride``-th frame), for a GIF."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation

    fig, ax = plt.subplots(figsize=(9, 2.8))
    frames = list(range(0, int(rollout.steps[i]) + 1, stride))
    anim = FuncAnimation(fig, lambda t: _draw_frame(ax, rollout, i, t), frames=frames, interval=100 * stride)
    return fig, anim


def pick_showcase_merge(episodes: pd.DataFrame, *, policy: str, traffic: str, test_ids) -> str:
    """The test merge on which ``policy`` modified the most steps (else the first test merge)."""
    part = episodes[(episodes.policy == policy) & (episodes.traffic == traffic) & episodes.merge_id.isin(set(test_ids))]
    if part.empty:
        return str(episodes.merge_id.iloc[0])
    return str(part.sort_values("filter_steps", ascending=False).merge_id.iloc[0])


# ----------------------------------------------------------------------------------------------------
# issue 6: the QP filter's goals, the paired figure, a missed merge
# ----------------------------------------------------------------------------------------------------
#: Issue 6's goals for the QP filter: (name, episode column or "failed" or "correction").
GOALS = (
    ("0 collisions", "collided"),
    ("0 unsafe (distance < 3.3 ft)", "unsafe_distance"),
    ("0 unsafe (TTC < 1.5 s)", "unsafe_ttc"),
    ("failed <= rule-based", "failed"),
    ("mean correction < rule-based", "correction"),
)


def _step_mean_correction(e: pd.DataFrame) -> float:
    """Mean ||a - a_bc|| over every modified step of the episodes (ft/frame)."""
    w = e.filter_steps.to_numpy(float)
    return float(np.nansum(e.mean_correction.to_numpy(float) * w) / max(w.sum(), 1.0))


def _cause(row, col: str) -> str:
    if col == "failed":
        return (f"failed ({row.reason}), {row.end_x_ft - MERGE_X_FT:.1f} ft short of the lane line, filter on "
                f"{100 * row.filter_share:.0f}% of its steps")
    kind = "created" if bool(getattr(row, f"{col}_created")) else "appeared"
    return f"{kind}, {row.conflict_slot} at frame {int(row.conflict_frame)}, {row.min_distance_ft:.1f} ft"


def goal_misses(episodes: pd.DataFrame, *, qp: str = "bc+qp", rule: str = "bc+rule") -> pd.DataFrame:
    """One row per (traffic, goal, merge) that the ``qp`` policy misses, with its cause.

    Columns ``traffic``, ``goal``, ``merge_id``, ``test_merge``, ``cause``: for conflicts "created" (the
    policy drove into it) or "appeared" (the vehicle was first shown already inside the threshold;
    :mod:`safeopt.merge.metrics`), the slot and frame of the smallest distance; for "failed <=
    rule-based" (only when more fail under ``qp`` than under ``rule``), the merges that fail under
    ``qp`` but not under ``rule``, with the failure reason.
    """
    rows = []
    for traffic, e in episodes[episodes.policy == qp].groupby("traffic", sort=False):
        r = episodes[(episodes.policy == rule) & (episodes.traffic == traffic)].set_index("merge_id")
        for goal, col in GOALS:
            if col == "correction":
                continue
            if col == "failed":
                rule_failed = r.outcome.reindex(e.merge_id).eq("failed").to_numpy()
                if (e.outcome == "failed").sum() <= rule_failed.sum():
                    continue  # the goal (a count) is met
                miss = e[(e.outcome == "failed").to_numpy() & ~rule_failed]
            else:
                miss = e[e[col].astype(bool)]
            for row in miss.itertuples(index=False):
                rows.append((traffic, goal, row.merge_id, bool(row.test_merge), _cause(row, col)))
    return pd.DataFrame(rows, columns=["traffic", "goal", "merge_id", "test_merge", "cause"])


def filter_goals(episodes: pd.DataFrame, *, qp: str = "bc+qp", rule: str = "bc+rule") -> pd.DataFrame:
    """Issue 6's goals per traffic mode and subset ("all", "test"): the QP's value, the target (0 or the
    rule-based filter's value), whether it is met, and for conflicts how many were created by the
    policy (the rest appeared: data artefacts). Mean correction: over every modified step."""
    rows = []
    subsets = {"all": np.ones(len(episodes), bool), "test": episodes.test_merge.to_numpy(bool)}
    for sub, mask in subsets.items():
        part = episodes[mask]
        for traffic, e in part[part.policy.isin([qp, rule])].groupby("traffic", sort=False):
            q, r = e[e.policy == qp], e[e.policy == rule]
            if q.empty:
                continue
            for goal, col in GOALS:
                if col == "correction":
                    vq = round(_step_mean_correction(q), 4)
                    vr = round(_step_mean_correction(r), 4) if not r.empty else float("nan")
                    rows.append((sub, traffic, goal, vq, vr, bool(vq < vr), ""))
                elif col == "failed":
                    vq, vr = int((q.outcome == "failed").sum()), int((r.outcome == "failed").sum())
                    rows.append((sub, traffic, goal, vq, vr if not r.empty else float("nan"), bool(vq <= vr), ""))
                else:
                    vq = int(q[col].sum())
                    rows.append((sub, traffic, goal, vq, 0, vq == 0, str(int(q[f"{col}_created"].sum()))))
    return pd.DataFrame(rows, columns=["subset", "traffic", "goal", "qp", "target", "met", "created by the policy"])


def goals_markdown(episodes: pd.DataFrame, *, qp: str = "bc+qp", rule: str = "bc+rule",
                   figure: str | None = None) -> str:
    """The goals section of summary.md: :func:`filter_goals`, then every missed goal with its merges
    and why (:func:`goal_misses`), and the name of the figure of one missed merge."""
    goals = filter_goals(episodes, qp=qp, rule=rule)
    shown = goals.astype({"qp": object, "target": object})
    for col in ("qp", "target"):
        shown[col] = [f"{v:.4g}" for v in goals[col].astype(float)]
    lines = [f"## Issue 6 goals: {qp} against {rule}", "", _md_table(shown), ""]
    misses = goal_misses(episodes, qp=qp, rule=rule)
    if misses.empty:
        lines += ["Every goal is met on every merge.", ""]
    else:
        lines += ["Merges that miss a goal and why (created: the policy closed the distance on a vehicle it was "
                  "shown in time; appeared: the vehicle entered its slot already inside the threshold, a data "
                  "artefact; failed: the episode ended unmerged, gore or traffic end):", ""]
        for (traffic, goal), g in misses.groupby(["traffic", "goal"], sort=False):
            items = "; ".join(f"{m} ({c}{', test' if t else ''})" for m, c, t in zip(g.merge_id, g.cause, g.test_merge))
            lines.append(f"- {traffic}, {goal}: {len(g)}: {items}")
        lines.append("")
    if figure:
        lines += [f"Figure of one missed merge: `{figure}`.", ""]
    return "\n".join(lines)


def pick_missed_merge(episodes: pd.DataFrame, *, policy: str = "bc+qp", traffic: str = "replay",
                      rule: str = "bc+rule") -> str | None:
    """The merge to draw for a missed goal (:func:`goal_misses` in ``traffic``): a created collision,
    else a created unsafe distance or TTC, else any other miss (the closest first); None if every goal
    is met."""
    misses = goal_misses(episodes, qp=policy, rule=rule)
    misses = misses[misses.traffic == traffic]
    if misses.empty:
        return None
    e = episodes[(episodes.policy == policy) & (episodes.traffic == traffic)].set_index("merge_id")
    for col in ("collided_created", "unsafe_distance_created", "unsafe_ttc_created"):
        hit = e.loc[e.index.isin(set(misses.merge_id)) & e[col].astype(bool)]
        if not hit.empty:
            return str(hit.min_distance_ft.idxmin())
    return str(e.loc[list(misses.merge_id)].min_distance_ft.idxmin())


def paired_filter_figure(episodes: pd.DataFrame, *, traffic: str, a: str = "bc+rule", b: str = "bc+qp"):
    """Per merge: mean correction (ft/frame) and minimum distance (ft, clipped at 60), filter ``a``
    (x axis) against filter ``b`` (y axis); the diagonal and the 3.3 ft threshold drawn."""
    import matplotlib.pyplot as plt

    e = episodes[episodes.traffic == traffic]
    ea = e[e.policy == a].set_index("merge_id")
    eb = e[e.policy == b].set_index("merge_id").reindex(ea.index)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    for ax, col, label in zip(axes, ("mean_correction", "min_distance_ft"),
                              ("mean correction (ft/frame)", "minimum distance (ft)")):
        x = ea[col].astype(float).fillna(0.0).clip(upper=60)
        y = eb[col].astype(float).fillna(0.0).clip(upper=60)
        ax.scatter(x, y, s=12, alpha=0.7)
        hi = float(max(x.max(), y.max(), 1e-3))
        ax.plot([0, hi], [0, hi], "k--", lw=0.8)
        if col == "min_distance_ft":
            ax.axhline(3.3, color="r", lw=0.8)
            ax.axvline(3.3, color="r", lw=0.8)
        ax.set_xlabel(f"{a}: {label}")
        ax.set_ylabel(f"{b}: {label}")
    fig.suptitle(f"per merge, {a} vs {b} ({traffic} traffic, {len(ea)} merges)")
    fig.tight_layout()
    return fig
