"""Episode metrics and aggregates on synthetic rollouts whose values are known by hand."""

import numpy as np
import pandas as pd
import pytest
from test_merge_sim import constant, make_merge

from safeopt.merge.filters.rule import RuleBasedFilter
from safeopt.merge.metrics import UNSAFE_DISTANCE_FT, episode_metrics, summarize
from safeopt.merge.sim import SimConfig, human_rollout, simulate


def test_distance_and_ttc_to_a_leader_closing_at_constant_speed():
    m = make_merge(T=40, leader_gap=30.0)  # leader front 30 ft ahead, rear 15 ft ahead, 40 ft/s
    ro = simulate([m], constant(0.0, 5.0), config=SimConfig(extra_frames=3))  # 50 ft/s: closes 1 ft/frame
    ep = episode_metrics(ro).iloc[0]
    assert ep.outcome == "collided" and ep.reason == "collision_leader" and ep.collided
    assert ep.min_distance_ft == 0.0 and ep.min_dist_leader_ft == 0.0
    assert ep.start_distance_ft == pytest.approx(15.0)
    assert ep.start_ttc_s == pytest.approx(15.0 / 10.0, rel=1e-6)  # 15 ft at 10 ft/s
    assert ep.steps == 16
    assert ep.unsafe_distance and ep.unsafe_ttc and ep.unsafe_distance_new
    assert ep.max_drac > 0.0
    assert ep.filter_steps == 0 and not ep.activated


def test_clear_episode_has_no_conflict():
    m = make_merge(T=60)
    ep = episode_metrics(simulate([m], constant(-0.5, 4.0))).iloc[0]
    assert ep.outcome == "merged" and not ep.collided
    assert np.isinf(ep.min_distance_ft) and np.isinf(ep.min_ttc_s)
    assert not ep.unsafe_distance and not ep.unsafe_ttc
    # constant displacements: no acceleration, no jerk
    assert abs(ep.max_lon_acc) < 1e-9 and abs(ep.max_abs_lon_jerk) < 1e-9 and not ep.comfort_violation


def test_filter_activation_counts_and_corrections():
    # the front car's rear 4.5 ft ahead of the ego at the start: the filter slows the merge down
    m = make_merge(T=50, y0=700.0, x0=60.0, front=(58.0, 704.5 + 15.0 - 15.0, 40.0))
    ro = simulate([m], constant(-0.2, 4.0), safety_filter=RuleBasedFilter())
    ep = episode_metrics(ro).iloc[0]
    modified = ro.modified[0, : ro.steps[0]]
    assert ep.filter_steps == modified.sum() > 0 and ep.activated
    assert ep.filter_share == pytest.approx(modified.sum() / ro.steps[0])
    assert ep.mean_correction == pytest.approx(ro.correction[0, : ro.steps[0]][modified].mean())
    assert ep.max_correction == pytest.approx(ro.correction[0, : ro.steps[0]].max())


def test_pairs_overlapping_from_the_start_are_flagged_not_counted():
    m = make_merge(T=30, leader_gap=10.0)  # the leader's box overlaps the ego's from frame 0 on
    h = human_rollout([m])
    assert h.start_conflict[0]
    ep = episode_metrics(h).iloc[0]
    assert not ep.collided and ep.start_conflict and ep.min_distance_ft == 0.0
    assert ep.unsafe_distance and not ep.unsafe_distance_new


def test_summary_counts_per_policy_and_subset():
    merges = [make_merge(T=40, mid=f"syn:{i}", leader_gap=30.0 if i % 2 else None) for i in range(6)]
    fast = episode_metrics(simulate(merges, constant(0.0, 5.0), name="fast", config=SimConfig(extra_frames=3)))
    calm = episode_metrics(simulate(merges, constant(-0.5, 4.0), name="calm"))
    s = summarize(pd.concat([fast, calm]), subsets={"all": [m.merge_id for m in merges], "odd": ["syn:1", "syn:3"]})
    row = s.set_index(["subset", "policy"])
    assert row.loc[("all", "fast"), "collided_leader"] == 3
    assert row.loc[("all", "fast"), "failed_traffic_end"] == 3
    assert row.loc[("all", "calm"), "merged"] == 6 and row.loc[("all", "calm"), "collided"] == 0
    assert row.loc[("odd", "fast"), "episodes"] == 2 and row.loc[("odd", "fast"), "collided"] == 2
    assert row.loc[("all", "fast"), "unsafe_distance"] == 3
    assert row.loc[("all", "calm"), "activations"] == 0
    assert UNSAFE_DISTANCE_FT == 3.3
