"""The comparison's reporting: the summary, the world audit, the human row's overlaps, the goals and
their misses, the trajectories table and the figures, on a small synthetic world."""

import matplotlib
import numpy as np

from safeopt.experiments.merge import run_comparison
from safeopt.merge import goals, report, scene_figures, world_report
from safeopt.merge.filters.rule import RuleBasedFilter
from tests.support.merge_worlds import constant, recorded_car

matplotlib.use("Agg")


def small_comparison():
    merges = [
        recorded_car("syn:a", 1, T=50, x0=60.0, y0=700.0, step_x=-0.2, front=(55.0, 704.5, 4.0)),
        recorded_car("syn:b", 2, T=50, x0=66.0, y0=600.0, step_x=-0.3, frame0=1000),
        recorded_car("syn:c", 3, T=50, x0=66.0, y0=600.0, frame0=2000),
        recorded_car("syn:d", 4, T=40, x0=66.0, y0=657.0, frame0=2010),  # appears 2 ft ahead of syn:c
    ]
    return run_comparison(merges, constant(-0.3, 4.0), test_ids=["syn:b"], filters={"rule": RuleBasedFilter()},
                          traffics=("replay", "closed"), simulate_ids=["syn:a", "syn:b", "syn:c"])


def test_summary_world_audit_and_human_row():
    res = small_comparison()
    s = res.summary.set_index(["subset", "policy", "traffic"])
    assert set(s.index.get_level_values("traffic")) == {"recorded", "replay", "closed"}
    assert s.loc[("all", "bc", "replay"), "episodes"] == 3 and s.loc[("test", "bc", "closed"), "episodes"] == 1
    for col in ("fallback_steps", "filter_ms_per_step", "collided_created", "unsafe_distance_appeared",
                "saturated_steps", "boundary_entries", "ghost_frames", "vehicles_per_episode", "unresolved"):
        assert col in s.columns
    assert s.loc[("all", "bc+rule", "replay"), "filter_ms_per_step"] > 0.0
    assert np.isnan(s.loc[("all", "bc", "replay"), "filter_ms_per_step"])
    e = res.episodes
    assert (e.unsafe_distance == e.unsafe_distance_created | e.unsafe_distance_appeared).all()
    assert not (e.unsafe_distance_created & e.unsafe_distance_appeared).any()
    audit = world_report.world_audit_markdown(res.summary, res.tracks.audit, res.world_overlaps)
    assert "World audit" in audit and "ghosts" in audit and "own-lane leaders" in audit
    assert set(res.world_overlaps) == {"replay", "closed"} and "pairs of other vehicles overlap" in audit
    human = world_report.human_collisions(res.rollouts[("human", "recorded")], res.tracks)
    assert human.empty  # syn:d appears 2 ft ahead of syn:c: close, but the boxes never meet
    md = report.summary_markdown(res.summary, bc_errors={}, sim_seconds=res.sim_seconds, notes=["a note"],
                                 goals=goals.goals_markdown(res.episodes, qp="bc+rule", figure="missed_x.png"),
                                 audit=audit, human=world_report.human_collisions_markdown(human))
    for text in ("Safety targets of bc+rule", "missed_x.png", "0 collisions", "World audit", "human row's overlaps",
                 "a note", "unresolved"):
        assert text in md
    assert "issue" not in md.lower() and "Beside the thesis" not in md
    head = "| " + " | ".join(report.MAIN_COLUMNS.values()) + " |"
    assert md.count(head) == 2  # all and test merges, the short table only
    assert md.index("## Definitions") < md.index("## All merges") < md.index("## About this run")
    for heading in ("failed at gore", "unresolved", "unsafe", "interventions", "mean correction"):
        assert any(d.startswith(heading) for d in report.DEFINITIONS)
    same = report.summary_markdown(res.summary, bc_errors={}, sim_seconds=res.sim_seconds, notes=[],
                                   like_for_like=True)
    assert "Beside the thesis" in same and "is like-for-like with the thesis" in same


def test_goals_list_every_missing_merge_with_its_cause():
    res = small_comparison()
    table = goals.filter_goals(res.episodes, qp="bc+rule")
    assert len(table) == 2 * len(goals.GOALS) * 2  # (all, test) x (replay, closed)
    e = res.episodes[(res.episodes.policy == "bc+rule") & (res.episodes.traffic == "replay")]
    g = table.set_index(["subset", "traffic", "goal"])
    assert g.loc[("all", "replay", "0 unsafe (distance < 3.3 ft)"), "qp"] == int(e.unsafe_distance.sum())
    assert g.loc[("all", "replay", "0 collisions"), "met"] == (e.collided.sum() == 0)
    misses = goals.goal_misses(res.episodes, qp="bc+rule")
    unsafe = misses[(misses.traffic == "replay") & (misses.goal == "0 unsafe (distance < 3.3 ft)")]
    assert sorted(unsafe.merge_id) == sorted(e.merge_id[e.unsafe_distance])
    assert unsafe.set_index("merge_id").loc["syn:c", "cause"].startswith("appeared, track")
    clean = res.episodes.assign(collided=False, unsafe_distance=False, unsafe_ttc=False, collided_created=False,
                                unsafe_distance_created=False, unsafe_ttc_created=False, outcome="merged")
    assert goals.pick_missed_merge(clean, policy="bc+rule") is None
    assert goals.goal_misses(clean, qp="bc+rule").empty


def test_trajectories_table_and_figures():
    res = small_comparison()
    ro = res.rollouts[("bc+rule", "replay")]
    traj = report.trajectories_frame(ro)
    assert len(traj) == int((ro.steps + 1).sum())
    assert {"a_filter_x", "saturated", "near0_track", "near0_present"} <= set(traj.columns)
    i = ro.merge_ids.index("syn:a")
    snap = scene_figures.scene_snapshot(ro, i)
    assert len(snap.axes[0].patches) >= 3  # the ego, the human's shadow and the front car
    title = snap.axes[0].get_title()
    assert "bc+rule" in title and "replayed traffic" in title and scene_figures.outcome_words(ro, i) in title
    assert "(merged, merged)" not in title and "(merged)" not in title
    assert ro.outcome[i] != "merged" or "merged into lane 5" in title
    legend = [t.get_text() for t in snap.axes[0].get_legend().get_texts()]
    for name in ("ego: bc+rule (controlled)", "human (recorded)", "recorded target-lane car", "recorded merging car",
                 "lane lines (every 12 ft)", "gore (Local_Y 1344.5 ft)"):
        assert name in legend, (name, legend)
    assert "ft" in snap.axes[0].get_xlabel() and "ft" in snap.axes[0].get_ylabel()
    fig, anim = scene_figures.scene_animation(ro, i, stride=5)
    assert len(list(anim.new_frame_seq())) == ro.steps[i] // 5 + 1
    anim._draw_was_started = True  # (not rendered here: the CLI test writes the GIF)
    bars = report.activation_bars(res.summary)  # one labelled row per filtered run: horizontal, no overlap
    labels = [t.get_text() for t in bars.axes[0].get_yticklabels()]
    assert len(labels) == int(res.summary.policy.str.contains(r"\+").sum()) and all(", " in t for t in labels)
    bars.canvas.draw()
    boxes = [t.get_window_extent() for t in bars.axes[0].get_yticklabels()]
    assert not any(a.overlaps(b) for a, b in zip(boxes, boxes[1:]))
    fig = report.paired_filter_figure(res.episodes, traffic="replay", a="bc", b="bc+rule")
    assert len(fig.axes) == 2 and len(fig.axes[0].collections[0].get_offsets()) == 3
