"""Issue 6's reporting: appeared vs created conflicts, fallback and timing columns, the goals section,
the paired figure and the figure of a missed merge."""

from dataclasses import replace

import matplotlib
import numpy as np
from test_merge_sim import constant, make_merge

from safeopt.merge import report
from safeopt.merge.experiment import run_comparison
from safeopt.merge.filters.qp import QPSafetyFilter
from safeopt.merge.filters.rule import RuleBasedFilter
from safeopt.merge.metrics import episode_metrics, slot_segments
from safeopt.merge.sim import SimConfig, simulate

matplotlib.use("Agg")


def late_leader(T=40, gap=17.0, start=10, mid="syn:late"):
    """A leader that appears at frame ``start``, its front ``gap`` ft ahead of the human's front."""
    m = make_merge(T=T, leader_gap=gap, mid=mid)
    return replace(m, leader_present=np.arange(T) >= start)


def test_a_vehicle_shown_inside_the_threshold_is_an_appeared_conflict():
    ro = simulate([late_leader()], constant(0.0, 4.0), config=SimConfig(extra_frames=3))  # same speed as the leader
    ep = episode_metrics(ro).iloc[0]
    assert ep.unsafe_distance and ep.unsafe_distance_appeared and not ep.unsafe_distance_created
    assert ep.min_dist_leader_ft < 3.3 and ep.conflict_slot == "leader" and ep.conflict_frame == 10
    assert ep.slot_switches == 1
    assert np.all(slot_segments(ro.others["leader"])[0, 10:30] == 10)


def test_a_gap_the_policy_closes_is_a_created_conflict():
    ro = simulate([late_leader(gap=40.0, start=5)], constant(0.0, 5.0), config=SimConfig(extra_frames=3))
    ep = episode_metrics(ro).iloc[0]
    assert ep.collided and ep.collided_created and not ep.collided_appeared
    assert ep.unsafe_distance_created and ep.unsafe_ttc_created


def test_a_car_handed_from_one_slot_to_another_keeps_where_it_entered():
    # the leader enters at frame 5, 20 ft ahead, and is closed on at 1 ft/frame; from frame 5 to 22 it
    # is shown in slot "front2", then in "leader" (at 2 ft): one car, a conflict the policy created
    ro = simulate([late_leader(gap=40.0, start=5)], constant(0.0, 5.0), config=SimConfig(extra_frames=3))
    lead, f2 = ro.others["leader"], ro.others["front2"]
    for fld in f2:
        f2[fld][:, 5:23] = lead[fld][:, 5:23]
    lead["present"][:, 5:23] = False
    ep = episode_metrics(ro).iloc[0]
    assert ep.collided_created and ep.unsafe_distance_created and ep.slot_switches == 1
    assert slot_segments(ro.others["leader"])[0, 23] == 23  # the slot alone would call it a new vehicle


def small_comparison():
    merges = [make_merge(T=50, y0=700.0, x0=60.0, front=(58.0, 704.5, 40.0), mid="syn:a"),
              make_merge(T=50, mid="syn:b"), late_leader(T=50, mid="syn:c")]
    filters = {"rule": RuleBasedFilter(), "qp": QPSafetyFilter()}
    return run_comparison(merges, constant(-0.3, 4.0), test_ids=["syn:b"], filters=filters,
                          traffics=("replay", "reactive"), extra_frames=3)


def test_summary_has_fallback_timing_and_created_columns():
    res = small_comparison()
    s = res.summary.set_index(["subset", "policy", "traffic"])
    for col in ("fallback_steps", "filter_ms_per_step", "collided_created", "unsafe_distance_appeared"):
        assert col in s.columns
    for t in ("replay", "reactive"):
        assert s.loc[("all", "bc+qp", t), "filter_ms_per_step"] > 0.0
        assert s.loc[("all", "bc+rule", t), "filter_ms_per_step"] > 0.0
        seconds, calls = res.filter_seconds[("bc+qp", t)]
        assert calls >= res.rollouts[("bc+qp", t)].steps.max() and seconds > 0.0
    assert np.isnan(s.loc[("all", "bc", "replay"), "filter_ms_per_step"])
    e = res.episodes
    assert (e.unsafe_distance == e.unsafe_distance_created | e.unsafe_distance_appeared).all()
    assert not (e.unsafe_distance_created & e.unsafe_distance_appeared).any()
    ro = res.rollouts[("bc+qp", "replay")]
    fb = [int(((ro.status[i, : ro.steps[i]]) == 2).sum()) for i in range(ro.n)]
    assert e[(e.policy == "bc+qp") & (e.traffic == "replay")].fallback_steps.tolist() == fb
    md = report.summary_markdown(res.summary, bc_errors={}, sim_seconds=res.sim_seconds, notes=[],
                                 goals=report.goals_markdown(res.episodes, figure="missed_x.png"))
    for text in ("fallback_steps", "filter_ms_per_step", "Issue 6 goals", "missed_x.png", "0 collisions",
                 "mean correction < rule-based"):
        assert text in md


def test_goals_list_every_missing_merge_with_its_cause():
    res = small_comparison()
    goals = report.filter_goals(res.episodes)
    assert len(goals) == 2 * len(report.GOALS) * 2  # (all, test) x (replay, reactive)
    e = res.episodes[(res.episodes.policy == "bc+qp") & (res.episodes.traffic == "replay")]
    g = goals.set_index(["subset", "traffic", "goal"])
    assert g.loc[("all", "replay", "0 unsafe (distance < 3.3 ft)"), "qp"] == int(e.unsafe_distance.sum())
    assert g.loc[("all", "replay", "0 collisions"), "met"] == (e.collided.sum() == 0)
    misses = report.goal_misses(res.episodes)
    unsafe = misses[(misses.traffic == "replay") & (misses.goal == "0 unsafe (distance < 3.3 ft)")]
    assert sorted(unsafe.merge_id) == sorted(e.merge_id[e.unsafe_distance])
    assert "syn:c" in set(unsafe.merge_id)  # the late leader shown at 2 ft
    assert unsafe.set_index("merge_id").loc["syn:c", "cause"].startswith("appeared, leader at frame 10")
    assert report.pick_missed_merge(res.episodes) in set(e.merge_id)
    failed = misses[misses.goal == "failed <= rule-based"]
    assert failed.cause.str.contains("ft short of the lane line").all()


def test_paired_and_missed_merge_figures_are_drawn():
    res = small_comparison()
    fig = report.paired_filter_figure(res.episodes, traffic="replay")
    assert len(fig.axes) == 2 and all(len(ax.collections) == 1 for ax in fig.axes)
    assert len(fig.axes[0].collections[0].get_offsets()) == 3
    mid = report.pick_missed_merge(res.episodes)
    ro = res.rollouts[("bc+qp", "replay")]
    snap = report.scene_snapshot(ro, ro.merge_ids.index(mid))
    assert snap.axes[0].patches  # the cars are drawn
    clean = res.episodes.assign(collided=False, unsafe_distance=False, unsafe_ttc=False, collided_created=False,
                                unsafe_distance_created=False, unsafe_ttc_created=False, outcome="merged")
    assert report.pick_missed_merge(clean) is None and report.goal_misses(clean).empty
