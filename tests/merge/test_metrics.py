"""Episode metrics and aggregates on synthetic worlds whose values are known by hand."""

import numpy as np
import pytest

from safeopt.merge.filters.rule import RuleBasedFilter
from safeopt.merge.metrics import UNSAFE_DISTANCE_FT, episode_metrics, summarize
from safeopt.merge.sim import human_rollout, simulate
from safeopt.merge.world.tracks import build_tracks
from safeopt.merge.world.traffic import WorldConfig, episode_world
from tests.support.merge_worlds import constant, recorded_car


def run(merges, policy, *, traffic="replay", filt=None, index=(0,), name=None, **kw):
    world = episode_world(build_tracks(merges), merges, WorldConfig(traffic=traffic, **kw), merge_index=list(index))
    return simulate(world, policy, safety_filter=filt, name=name)


def test_distance_and_ttc_to_a_leader_closing_at_constant_speed():
    ego = recorded_car("syn:1", 1, T=40, x0=66.0, y0=600.0, step_y=5.0)
    lead = recorded_car("syn:2", 2, T=40, x0=66.0, y0=630.0, step_y=4.0)  # rear 15 ft ahead, 1 ft/frame slower
    ep = episode_metrics(run([ego, lead], constant(0.0, 5.0))).iloc[0]
    assert ep.outcome == "collided" and ep.reason == "collision" and ep.collided and not ep.collided_from_behind
    assert ep.min_distance_ft == 0.0 and ep.min_dist_leader_ft == 0.0
    assert ep.start_distance_ft == pytest.approx(15.0)
    assert ep.start_ttc_s == pytest.approx(15.0 / 10.0, rel=1e-6)  # 15 ft at 10 ft/s
    assert ep.steps == 16  # touching at state 15, overlapping during the next frame
    assert ep.unsafe_distance and ep.unsafe_ttc and ep.unsafe_distance_new
    assert ep.collided_created and not ep.collided_appeared
    assert ep.max_drac > 0.0 and ep.filter_steps == 0 and not ep.activated and ep.saturated_steps == 0
    assert ep.vehicles == 1 and ep.boundary_entries == 0 and ep.ghost_frames == 0


def test_clear_episode_has_no_conflict():
    ego = recorded_car("syn:1", 1, T=60, x0=60.0, y0=600.0, step_x=-0.2)
    ep = episode_metrics(run([ego], constant(-0.2, 4.0))).iloc[0]
    assert ep.outcome == "merged" and not ep.collided
    assert np.isinf(ep.min_distance_ft) and np.isinf(ep.min_ttc_s)
    assert not ep.unsafe_distance and not ep.unsafe_ttc
    # constant displacements: no acceleration, no jerk
    assert abs(ep.max_lon_acc) < 1e-9 and abs(ep.max_abs_lon_jerk) < 1e-9 and not ep.comfort_violation


def test_filter_activation_counts_and_corrections():
    # the target-lane front car's rear 4.5 ft ahead of the ego: the rule filter slows the merge down
    ego = recorded_car("syn:1", 1, T=50, x0=60.0, y0=700.0, step_x=-0.2, front=(55.0, 704.5, 4.0))
    ro = run([ego], constant(-0.2, 4.0), filt=RuleBasedFilter())
    ep = episode_metrics(ro).iloc[0]
    modified = ro.modified[0, : ro.steps[0]]
    assert ep.filter_steps == modified.sum() > 0 and ep.activated
    assert ep.filter_share == pytest.approx(modified.sum() / ro.steps[0])
    assert ep.mean_correction == pytest.approx(ro.correction[0, : ro.steps[0]][modified].mean())
    assert ep.max_correction == pytest.approx(ro.correction[0, : ro.steps[0]].max())
    assert ep.saturated_steps == ro.saturated[0, : ro.steps[0]].sum()


def test_a_vehicle_that_comes_into_the_world_inside_the_threshold_is_an_appeared_conflict():
    # replay: another merging car's rows begin at frame 110, its rear 2 ft ahead of the ego
    ego = recorded_car("syn:1", 1, T=40, x0=66.0, y0=600.0)
    late = recorded_car("syn:2", 2, T=30, x0=66.0, y0=600.0 + 40.0 + 17.0, frame0=110)
    ep = episode_metrics(run([ego, late], constant(0.0, 4.0), extra_frames=3)).iloc[0]
    assert ep.unsafe_distance and ep.unsafe_distance_appeared and not ep.unsafe_distance_created
    assert ep.boundary_entries == 1 and ep.conflict_frame == 10


def test_pairs_overlapping_from_the_start_are_flagged_not_counted():
    ego = recorded_car("syn:1", 1, T=30, x0=66.0, y0=600.0)
    on_top = recorded_car("syn:2", 2, T=30, x0=66.0, y0=610.0)  # its box overlaps the ego's from frame 0 on
    merges = [ego, on_top]
    h = human_rollout(episode_world(build_tracks(merges), merges, merge_index=[0]))
    assert h.start_conflict[0] and not h.human_collided[0]
    ep = episode_metrics(h).iloc[0]
    assert not ep.collided and ep.start_conflict and ep.min_distance_ft == 0.0
    assert ep.unsafe_distance and not ep.unsafe_distance_new


def test_summary_counts_per_policy_and_subset():
    cars = []
    for i in range(6):  # even episodes: a slower car 10 ft ahead of the ego's front (rear 5 ft behind it)
        cars.append(recorded_car(f"syn:{i}", 10 * i, T=40, x0=66.0, y0=600.0, step_y=5.0, frame0=1000 * i))
        if i % 2 == 0:
            cars.append(recorded_car(f"syn:{i}b", 10 * i + 1, T=40, x0=66.0, y0=630.0, step_y=4.0, frame0=1000 * i))
    ids = [m.merge_id for m in cars if not m.merge_id.endswith("b")]
    index = [k for k, m in enumerate(cars) if not m.merge_id.endswith("b")]
    fast = episode_metrics(run(cars, constant(0.0, 5.0), index=index, name="fast"))
    s = summarize(fast, subsets={"all": ids, "odd": ["syn:1", "syn:3", "syn:4"]})
    row = s.set_index(["subset", "policy"])
    assert row.loc[("all", "fast"), "collided"] == 3 and row.loc[("all", "fast"), "unresolved"] == 3
    assert row.loc[("odd", "fast"), "episodes"] == 3 and row.loc[("odd", "fast"), "collided"] == 1
    assert row.loc[("all", "fast"), "unsafe_distance"] == 3 and row.loc[("all", "fast"), "activations"] == 0
    assert row.loc[("all", "fast"), "vehicles_per_episode"] == pytest.approx(0.5)
    assert UNSAFE_DISTANCE_FT == 3.3


def test_a_replayed_car_running_into_a_slow_ego_is_rear_ended_by_replay():
    # a recorded car 25 ft behind the ego (its front 10 ft behind the ego's rear), 2 ft/frame faster
    # than the ego the policy drives: replayed, it cannot react and runs into the ego from behind
    ego = recorded_car("syn:1", 1, T=60, x0=66.0, y0=600.0, step_y=4.0)
    behind = recorded_car("syn:2", 2, T=60, x0=66.0, y0=575.0, step_y=4.0)
    slow = constant(0.0, 2.0)
    rep = episode_metrics(run([ego, behind], slow)).iloc[0]
    assert rep.collided and rep.collided_from_behind and rep.rear_ended_by_replay
    assert rep.collided_track >= 0
    # the same car ahead of a faster ego is a collision the ego caused: not a replay rear-end
    lead = recorded_car("syn:3", 3, T=60, x0=66.0, y0=630.0, step_y=4.0)
    ahead = episode_metrics(run([ego, lead], constant(0.0, 5.0))).iloc[0]
    assert ahead.collided and not ahead.rear_ended_by_replay
    # closed traffic: the car behind reacts to the ego (IDM), and a hit would not be the replay's
    closed = episode_metrics(run([ego, behind], slow, traffic="closed")).iloc[0]
    assert not closed.rear_ended_by_replay
    s = summarize(episode_metrics(run([ego, behind], slow))).iloc[0]
    assert s.rear_ended_by_replay == 1 == s.collided


def test_a_car_appearing_behind_on_the_ego_is_not_a_replay_rear_end():
    # a recorded car whose first record (frame 130) has its front 5 ft behind the ego's front, beside it
    ego = recorded_car("syn:1", 1, T=60, x0=66.0, y0=600.0, step_y=4.0)
    late = recorded_car("syn:2", 2, T=30, x0=66.0, y0=715.0, step_y=4.0, frame0=130)
    ep = episode_metrics(run([ego, late], constant(0.0, 4.0))).iloc[0]
    assert ep.collided and ep.collided_from_behind and ep.collided_appeared
    assert not ep.rear_ended_by_replay
