"""Tables and summary figures of the chapter-5 comparison (built here; :mod:`safeopt.experiments.merge`
assembles them into its report).

Figures of single episodes are in :mod:`safeopt.merge.scene_figures`, the goals in
:mod:`safeopt.merge.goals`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from safeopt.merge.rollout import Rollout
from safeopt.merge.world.fill import is_synthetic
from safeopt.tables import markdown_table

__all__ = [
    "THESIS_REFERENCE",
    "SUMMARY_COLUMNS",
    "MAIN_COLUMNS",
    "DEFINITIONS",
    "md_table",
    "summary_markdown",
    "trajectories_frame",
    "activation_bars",
    "comparison_bars",
    "pick_showcase_merge",
    "paired_filter_figure",
]

#: What the thesis reports over the 280 merges (section 5.2.5), for the side-by-side table.
THESIS_REFERENCE = {
    "filter activations": "35 of 280 (12.5%)",
    "BC + filter: crashes": "0",
    "BC + filter: unsafe merges": "0",
    "BC + filter: failed merges": "3",
    "human drivers: unsafe maneuvers": "6 (not defined numerically in the thesis)",
}

#: The long table's columns (summary.csv holds them and more; summary.md shows :data:`MAIN_COLUMNS`).
SUMMARY_COLUMNS = (
    "policy", "traffic", "episodes", "merged", "failed", "unresolved", "collided", "collided_from_behind",
    "rear_ended_by_replay", "collided_created", "unsafe_distance", "unsafe_distance_created", "unsafe_ttc",
    "min_ttc_p5_s", "saturated_steps", "activations", "mean_correction", "filter_ms_per_step",
)
def md_table(df: pd.DataFrame) -> str:
    """A markdown table of ``df`` (numbers to 3 significant digits: :func:`safeopt.tables.markdown_table`,
    style ``short``)."""
    return markdown_table(df, style="short")


def _thesis_side_by_side(summary: pd.DataFrame) -> list[str]:
    """Rows "quantity | thesis | here" over all merges, per traffic mode (where present)."""
    part = summary[(summary.subset == "all")]

    def row(policy, traffic):
        r = part[(part.policy == policy) & (part.traffic == traffic)]
        return None if r.empty else r.iloc[0]

    out = ["| quantity | thesis (replayed traffic) | here |", "|---|---|---|"]
    for traffic in ("replay", "closed"):
        f = row("bc+rule", traffic)
        if f is None:
            continue
        out += [
            f"| filter activations ({traffic}) | {THESIS_REFERENCE['filter activations']} | {int(f.activations)} of "
            f"{int(f.episodes)} ({f.activations_pct:.1f}%) |",
            f"| BC + filter: crashes ({traffic}) | 0 | {int(f.collided)} ({int(f.collided_from_behind)} hit from "
            "behind) |",
            f"| BC + filter: unsafe merges ({traffic}) | 0 | {int(f.unsafe_distance)} (distance < 3.3 ft), "
            f"{int(f.unsafe_ttc)} (TTC < 1.5 s) |",
            f"| BC + filter: failed merges ({traffic}) | 3 | {int(f.failed)} at the gore, {int(f.unresolved)} "
            "unresolved |",
        ]
    h = row("human", "recorded")
    if h is not None:
        out.append(f"| human drivers: unsafe maneuvers | 6 (undefined) | {int(h.unsafe_distance)} (distance < 3.3 ft), "
                   f"{int(h.unsafe_ttc)} (TTC < 1.5 s) |")
    return out + [""]


#: summary.md's main table: summary.csv column -> its heading (summary.csv and episodes.csv hold the rest).
MAIN_COLUMNS = {
    "policy": "policy", "traffic": "traffic", "episodes": "merges", "merged": "merged", "failed": "failed at gore",
    "unresolved": "unresolved", "collided": "collided", "rear_ended_by_replay": "of which rear-ended by replay",
    "unsafe_distance": "unsafe", "activations": "interventions",
    "mean_correction": "mean correction (ft/frame)",
}
#: The definitions at the top of summary.md, one per heading of the main table.
DEFINITIONS = (
    "merged: the ego's front centre crossed into the target lane (Local_X < 57.15 ft).",
    "failed at gore: the ego's front reached the gore (Local_Y 1344.5 ft) without merging.",
    "unresolved: the episode ended first (replay: the recording stops; closed: the time limit); never counted "
    "as failed.",
    "collided: the ego's box met another vehicle's at some instant of a frame (continuous check).",
    "of which rear-ended by replay: collisions in replayed traffic where a car behind, driving its recording "
    "and unable to react, closed in on the ego and ran into it (always 0 in closed traffic, where the car "
    "behind reacts, and for the recorded humans); summary.csv's collided_appeared counts the cars whose first "
    "record lies on the ego.",
    "unsafe: the ego came closer than 3.3 ft (closest points of the boxes) to some vehicle at some frame.",
    "interventions: merges on which the safety filter changed the policy's action at least once.",
    "mean correction: over those merges, the mean size of the filter's change, ||filter - policy|| in ft/frame "
    "(frames of 0.1 s).",
)


def summary_markdown(summary: pd.DataFrame, *, bc_errors: dict | None, sim_seconds: dict, notes: list[str],
                     goals: str | None = None, audit: str | None = None, human: str | None = None,
                     like_for_like: bool = False) -> str:
    """summary.md, assembled from its sections (each its own function, so sections can be added): the
    header, the definitions, the main table per subset ("all", "test"), the filter targets (``goals``:
    markdown of :func:`~safeopt.merge.goals.goals_markdown`), the world audit and the human row's
    overlaps (markdown, if given), the thesis's figures beside this run's (only when ``like_for_like``:
    all 280 merges, replayed traffic, the full BC training), the BC error, timings, and the run's notes."""
    sections = [
        header_section(like_for_like), definitions_section(), results_section(summary), goals, audit, human,
        thesis_section(summary) if like_for_like else None, bc_section(bc_errors), timing_section(summary, sim_seconds),
        notes_section(notes),
    ]
    return "\n".join(s.rstrip("\n") + "\n" for s in sections if s)


def header_section(like_for_like: bool) -> str:
    """Title, what the report holds, and whether it is compared with the thesis."""
    thesis = ("This run is like-for-like with the thesis (all 280 merges, replayed traffic, the full BC "
              "training), so its figures are set beside the thesis's at the end." if like_for_like else
              "This run is not like-for-like with the thesis (a subset of the merges, a shorter training or a "
              "policy of its own), so it is not compared with the thesis's figures.")
    return "\n".join(["# Merging on the NGSIM US-101 on-ramp", "",
                      "The recorded human drivers, the policy alone and the policy with each safety filter, in "
                      "replayed and closed traffic. The main tables count merges; `summary.csv` holds every "
                      "aggregate, `episodes.csv` every merge. " + thesis, ""])


def definitions_section() -> str:
    """The definitions of the main table's headings."""
    return "\n".join(["## Definitions", "", *[f"- {d}" for d in DEFINITIONS], ""])


def results_section(summary: pd.DataFrame) -> str:
    """The main table for every merge and for the held-out test merges."""
    lines = []
    for sub, title in (("all", "All merges"), ("test", "Held-out test merges only (never seen in training)")):
        part = summary[summary.subset == sub]
        if part.empty:
            continue
        table = part[list(MAIN_COLUMNS)].rename(columns=MAIN_COLUMNS)
        lines += [f"## {title} ({int(part.episodes.iloc[0])} merges)", "", md_table(table), ""]
    return "\n".join(lines)


def thesis_section(summary: pd.DataFrame) -> str:
    """This run's figures beside the thesis's (section 5.2.5)."""
    return "\n".join(["## Beside the thesis (section 5.2.5: 280 merges, replayed traffic)", "",
                      *_thesis_side_by_side(summary)])


def bc_section(bc_errors: dict | None) -> str | None:
    """The BC network's error per output (None for a policy of the user's own)."""
    if not bc_errors:
        return None
    err = pd.DataFrame([{"split": s, "output": o, "rmse": v["rmse"], "mae": v["mae"]}
                        for s, outs in bc_errors.items() for o, v in outs.items()])
    return "\n".join(["## BC network error per output (ft/frame, by-merge split)", "", md_table(err), ""])


def timing_section(summary: pd.DataFrame, sim_seconds: dict) -> str:
    """Simulation wall time per run, and each filter's time per simulated step (all merges at once)."""
    lines = ["## Simulation time (s, all merges of a run at once)", ""]
    lines += [f"- {p} / {t}: {s:.2f}" for (p, t), s in sim_seconds.items()]
    part = summary[(summary.subset == "all") & summary.filter_ms_per_step.notna()]
    lines += [f"- {r.policy} / {r.traffic}: filter_ms_per_step {r.filter_ms_per_step:.3g} ms"
              for r in part.itertuples()]
    return "\n".join(lines + [""])


def notes_section(notes: list[str]) -> str:
    """How this run was made (data, world, thresholds, parameters)."""
    return "\n".join(["## About this run", "", *[f"- {n}" for n in notes], ""])


def trajectories_frame(rollout: Rollout) -> pd.DataFrame:
    """Per step of every episode: the ego's position and size, the policy's, the filter's and the
    applied action, the filter status, whether the limits saturated it, and the nearby vehicles
    (``near{j}_track``, position of the front centre, size, present, ``synthetic``: a vehicle of the
    closed world's lane-5 fill) of the filter's scene."""
    r = rollout
    n, H1 = r.ego_x.shape
    ii, tt = np.nonzero(np.arange(H1)[None, :] <= r.steps[:, None])
    H = r.action.shape[1]
    ts = np.minimum(tt, H - 1)
    has_action = tt < r.steps[ii]

    def act(a, c):
        return np.where(has_action, a[ii, ts, c], np.nan)

    data = {
        "policy": r.policy, "traffic": r.traffic, "merge_id": np.asarray(r.merge_ids)[ii], "step": tt,
        "ego_x": r.ego_x[ii, tt], "ego_y": r.ego_y[ii, tt], "ego_length": r.ego_length[ii],
        "ego_width": r.ego_width[ii],
        "a_bc_x": act(r.action_bc, 0), "a_bc_y": act(r.action_bc, 1), "a_filter_x": act(r.action_filter, 0),
        "a_filter_y": act(r.action_filter, 1), "a_x": act(r.action, 0), "a_y": act(r.action, 1),
        "filter_status": np.where(has_action, r.status[ii, ts], -1),
        "saturated": np.where(has_action, r.saturated[ii, ts], False),
    }
    synthetic = np.isin(r.near["track"], np.unique(r.world_track[is_synthetic(r.world_kind)]))
    for j in range(r.near["x"].shape[1]):
        for f in ("track", "x", "y", "length", "width", "present"):
            data[f"near{j}_{f}"] = r.near[f][ii, j, tt]
        data[f"near{j}_synthetic"] = synthetic[ii, j, tt]
    return pd.DataFrame(data)


def activation_bars(summary: pd.DataFrame):
    """Bar chart: share of merges on which each filter acted, per traffic mode and subset, with the
    thesis's 12.5 %."""
    import matplotlib.pyplot as plt

    part = summary[summary.policy.str.contains(r"\+")]
    labels = [f"{p}, {t}, {s} merges" for p, t, s in zip(part.policy, part.traffic, part.subset)]
    fig, ax = plt.subplots(figsize=(8, 1.2 + 0.32 * max(len(labels), 1)))
    pos = np.arange(len(labels))[::-1]  # first row at the top
    ax.barh(pos, part.activations_pct, color="tab:blue", height=0.7)
    for k, v, c in zip(pos, part.activations_pct, part.activations):
        ax.text(v, k, f" {int(c)}", ha="left", va="center", fontsize=8)
    ax.set_yticks(pos, labels, fontsize=8)
    ax.axvline(12.5, color="tab:red", ls="--", label="thesis: 35 of 280 (12.5%)")
    ax.set_xlabel("merges with >= 1 filtered step (%)")
    ax.set_xlim(0, max(float(part.activations_pct.max()) if len(part) else 0.0, 12.5) * 1.15 + 1)
    ax.set_title("How often each filter acted (number of merges at the bar's end)", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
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


def pick_showcase_merge(episodes: pd.DataFrame, *, policy: str, traffic: str, test_ids) -> str:
    """The test merge on which ``policy`` modified the most steps (else the first test merge)."""
    part = episodes[(episodes.policy == policy) & (episodes.traffic == traffic) & episodes.merge_id.isin(set(test_ids))]
    if part.empty:
        return str(episodes.merge_id.iloc[0])
    return str(part.sort_values("filter_steps", ascending=False).merge_id.iloc[0])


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
