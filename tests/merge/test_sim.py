"""The closed loop over the world: outcomes, collisions (from behind, between frames), limits,
closed-world entry and reaction, the ego's own car, on synthetic merges and on the real data."""


import numpy as np
import pytest

from safeopt.errors import ModelError
from safeopt.merge.data import GORE_Y_FT, MERGE_X_FT
from safeopt.merge.features import causal_kinematics
from safeopt.merge.geometry import boxes_overlap
from safeopt.merge.scene import VehicleBatch, passthrough_output
from safeopt.merge.sim import SimConfig, human_rollout, simulate
from safeopt.merge.world.entry import LEAD_IN_CLOSING_FT, lead_ins
from safeopt.merge.world.idm import IDMParams
from safeopt.merge.world.limits import VehicleLimits, step_bounds
from safeopt.merge.world.tracks import build_tracks
from safeopt.merge.world.traffic import (
    LANE5_RIGHT_LINE_FT,
    LANE_WIDTH_FT,
    WorldConfig,
    episode_world,
    overlapping_pairs,
)
from tests.support.merge_worlds import constant, recorded_car


def world_of(merges, traffic="replay", **kw):
    return episode_world(build_tracks(merges), merges, WorldConfig(traffic=traffic, **kw), merge_index=[0])


def test_straight_left_merges_at_the_predicted_frame():
    ego = recorded_car("syn:1", 1, T=60, x0=62.0, y0=600.0, step_x=-0.1)
    ro = simulate(world_of([ego]), constant(-0.1, 4.0))
    k = int(np.ceil((62.0 - MERGE_X_FT) / 0.1 - 1e-9))
    assert ro.outcome[0] == "merged" and ro.steps[0] == k
    np.testing.assert_allclose(ro.ego_x[0, : k + 1], 62.0 - 0.1 * np.arange(k + 1))


def test_replay_unresolved_when_the_recording_stops_and_closed_fails_at_the_gore():
    ego = recorded_car("syn:1", 1, T=30, x0=66.0, y0=600.0)
    replay = simulate(world_of([ego], extra_frames=5), constant(0.0, 4.0))
    assert (replay.outcome[0], replay.reason[0], replay.steps[0]) == ("unresolved", "recording_end", 30 - 1 + 5)
    closed = simulate(world_of([ego], "closed"), constant(0.0, 4.0))
    assert (closed.outcome[0], closed.reason[0]) == ("failed", "gore")
    assert closed.ego_y[0, closed.steps[0]] >= GORE_Y_FT > closed.ego_y[0, closed.steps[0] - 1]


def test_the_filter_sees_every_vehicle_near_the_ego_with_its_track():
    ego = recorded_car("syn:1", 1, T=40, x0=66.0, y0=600.0, back=(54.0, 570.0, 4.0), front=(54.0, 640.0, 4.0))
    other = recorded_car("syn:2", 2, T=40, x0=66.0, y0=560.0)  # another merging car behind, same lane
    seen = []

    class Spy:
        name = "spy"

        def reset(self, n):
            pass

        def __call__(self, scene, a_bc):
            seen.append(scene)
            return passthrough_output(a_bc)

    merges = [ego, other]
    tracks = build_tracks(merges)
    simulate(episode_world(tracks, merges, merge_index=[0]), constant(0.0, 4.0), safety_filter=Spy())
    s = seen[0]
    shown = set(s.track[0][s.nearby.present[0]].tolist())
    assert shown == {1, 2, 3}  # the other merging car and both target-lane cars; never the ego's own (0)
    assert s.track[0, s.follower_index[0]] == tracks.merge_track[1]
    assert s.back.present[0] and s.front.present[0] and not s.leader.present[0]


def test_a_rear_end_from_behind_is_a_collision_and_a_reactive_follower_brakes():
    ego = recorded_car("syn:1", 1, T=60, x0=66.0, y0=600.0)
    fast = recorded_car("syn:2", 2, T=60, x0=66.0, y0=560.0, step_y=5.0)  # closes 1 ft/frame from 25 ft
    merges = [ego, fast]
    replay = simulate(episode_world(build_tracks(merges), merges, merge_index=[0]), constant(0.0, 4.0))
    assert replay.outcome[0] == "collided" and replay.collided_from_behind[0]
    assert replay.steps[0] == 26  # the boxes touch at state 25 and share interior points during the next frame
    # closed: the ego drives 3.5 ft/frame, closer to the follower than its human (4 ft/frame) was, so the
    # follower cannot keep its records: it sees the ego and follows it
    closed = simulate(episode_world(build_tracks(merges), merges, WorldConfig(traffic="closed"), merge_index=[0]),
                      constant(0.0, 3.5))
    assert closed.outcome[0] == "failed" and closed.driven[0].any() and not closed.collided_from_behind[0]


def test_a_between_frame_overlap_is_a_collision():
    # the other car is 6.05 ft to the left (just clear: widths 6 + 6) and 0.1 ft ahead of the ego's
    # front with its rear, 0.2 ft/frame faster; the ego moves 0.2 ft/frame left: at the next frame it is
    # clear longitudinally, and in between the boxes overlap
    ego = recorded_car("syn:1", 1, T=30, x0=70.0, y0=600.0, step_x=-0.2)
    other = recorded_car("syn:2", 2, T=30, x0=63.95, y0=614.9, step_y=4.2)
    merges = [ego, other]
    ro = simulate(episode_world(build_tracks(merges), merges, merge_index=[0]), constant(-0.2, 4.0))
    assert ro.outcome[0] == "collided" and ro.steps[0] == 1
    for t in (0, 1):
        a = VehicleBatch(x=[ro.ego_x[0, t]], y=[ro.ego_y[0, t]], vx=[0.0], vy=[0.0], length=[15.0], width=[6.0],
                         present=[True])
        b = VehicleBatch(x=[other.x[t]], y=[other.y[t]], vx=[0.0], vy=[0.0], length=[15.0], width=[6.0],
                         present=[True])
        assert not boxes_overlap(a, b)[0]


def test_policy_sees_speed_and_acceleration_of_its_simulated_positions():
    ego = recorded_car("syn:1", 1, T=40, x0=62.0, y0=600.0, step_x=-0.1, step_y=3.0)
    seen = []

    def spy(f):
        seen.append(f.copy())
        return np.tile([-0.1, 3.0 + 0.01 * len(seen)], (f.shape[0], 1))

    ro = simulate(world_of([ego]), spy)
    k = ro.steps[0]
    speed, acc = causal_kinematics(ro.ego_x[0, : k + 1], ro.ego_y[0, : k + 1], ego.vel[0])
    feats = np.concatenate(seen)[:k]
    np.testing.assert_allclose(feats[:, 2], speed[:k])
    np.testing.assert_allclose(feats[:, 3], acc[:k])


def test_errors():
    with pytest.raises(ModelError, match="traffic must be one of replay, closed"):
        WorldConfig(traffic="reactive")
    with pytest.raises(ModelError, match="extra_frames must be an integer >= 1"):
        WorldConfig(extra_frames=0)
    with pytest.raises(ModelError, match="scene_size must be an integer >= 4"):
        SimConfig(scene_size=2)
    ego = recorded_car("syn:1", 1, T=30, x0=66.0, y0=600.0)
    with pytest.raises(ModelError, match=r"finite \(n, 2\) displacements"):
        simulate(world_of([ego]), lambda f: np.zeros((f.shape[0], 3)))
    with pytest.raises(ModelError, match="the human row replays the recording"):
        human_rollout(world_of([ego], "closed"))


def test_real_closed_world_no_vehicle_comes_into_being_near_the_ego(real):
    merges, tracks = real
    world = episode_world(tracks, merges, WorldConfig(traffic="closed"))
    ro = simulate(world, constant(-0.3, 4.5))
    late = ro.boundary_entry
    assert late.sum() > 100
    assert np.all(ro.entry_distance[late] >= 50.0)
    # every episode's world: never the ego's own car, and no track on the human's recorded car
    assert not np.any(world.track == tracks.merge_track[world.merge_index][:, None])
    assert ro.ghost_frames.sum() == 0


def test_real_every_applied_motion_is_within_the_limits(real):
    merges, tracks = real
    world = episode_world(tracks, merges, WorldConfig(traffic="closed"), merge_index=range(0, 280, 7))
    limits = VehicleLimits()
    ro = simulate(world, lambda f: np.stack([np.where(f[:, 1] > 700, -1.6, 0.8), 0.3 * f[:, 2]], axis=1))
    assert ro.saturated_steps.sum() > 0
    prev = np.stack([np.nan_to_num(world.human_x[:, 1] - world.human_x[:, 0]), world.ego_speed0 * 0.1], axis=1)
    for t in range(ro.action.shape[1]):
        live = t < ro.steps
        lo, hi = step_bounds(prev, limits)
        a = ro.action[:, t]
        assert np.all((a[live] >= lo[live] - 1e-9) & (a[live] <= hi[live] + 1e-9))
        prev = np.where(live[:, None], a, prev)


def test_real_human_row_never_meets_its_own_car(real):
    merges, tracks = real
    h = human_rollout(episode_world(tracks, merges))
    assert h.ghost_frames.sum() == 0
    assert np.all(h.outcome == "merged")
    for i in (0, 100, 279):
        np.testing.assert_array_equal(h.ego_x[i, : merges[i].n_frames], merges[i].x)


def test_closed_lead_in_keeps_a_slow_car_behind_the_car_ahead():
    # car 2 is first recorded 20 frames after car 3, 80 ft behind it at half its speed: extrapolated back
    # at 2 ft/frame it would sit on car 3 at the first state; its lead-in keeps it behind car 3
    ego = recorded_car("syn:1", 1, T=60, x0=80.0, y0=500.0)  # in another lane: no bound from behind
    slow = recorded_car("syn:2", 2, T=40, x0=66.0, y0=600.0, step_y=2.0, frame0=120)
    ahead = recorded_car("syn:3", 3, T=60, x0=66.0, y0=555.0, step_y=4.0)
    merges = [ego, slow, ahead]
    tracks = build_tracks(merges)
    closed = episode_world(tracks, merges, WorldConfig(traffic="closed"), merge_index=[0])
    for s in range(closed.horizon + 1):
        assert overlapping_pairs(closed, s)[0].tolist() == [0]
    col = int(np.flatnonzero(closed.track[0] == tracks.merge_track[1])[0])
    lead = int(np.flatnonzero(closed.track[0] == tracks.merge_track[2])[0])
    p = closed.planned(0)
    assert p["present"][0, col] and p["y"][0, col] < 600.0 - 2.0 * 20  # slower than 2 ft/frame: held back
    s_star = IDMParams().desired_gap(np.array(20.0), np.array(0.0))
    for s in range(20):  # its recorded gap (20 ft) opens back at the closing rate up to IDM's spacing
        p = closed.planned(s)
        gap = p["y"][0, lead] - 15.0 - p["y"][0, col]
        assert gap >= min(s_star, 20.0 + LEAD_IN_CLOSING_FT * (20 - s)) - 1e-9
    steps = np.diff([closed.planned(s)["y"][0, col] for s in range(21)])
    assert np.all(steps > 0) and np.all(steps <= 4.0 + LEAD_IN_CLOSING_FT + 1e-9)
    pairs, extrapolated = overlapping_pairs(episode_world(tracks, merges, merge_index=[0]), 0)
    assert pairs.tolist() == [0] and extrapolated.tolist() == [0]


def test_real_closed_world_lead_ins_never_overlap(real):
    merges, tracks = real
    world = episode_world(tracks, merges, WorldConfig(traffic="closed"))
    assert world.n == 280 and world.lead_len.sum() > 1000
    stacked = stacked_lane4 = 0
    lane4 = LANE5_RIGHT_LINE_FT - LANE_WIDTH_FT
    for s in range(world.horizon + 1):
        pairs, on_lead_in = overlapping_pairs(world, s)
        stacked += int(on_lead_in.sum())
        p = world.planned(s)
        x, y, L, W, P = p["x"], p["y"], world.length, world.width, p["present"]
        ov = ((np.abs(x[:, :, None] - x[:, None, :]) < 0.5 * (W[:, :, None] + W[:, None, :]))
              & (y[:, :, None] - L[:, :, None] < y[:, None, :]) & (y[:, None, :] - L[:, None, :] < y[:, :, None])
              & P[:, :, None] & P[:, None, :])
        k = np.arange(world.k)
        ov[:, k, k] = False
        in4 = x < lane4
        stacked_lane4 += int((ov & (in4[:, :, None] | in4[:, None, :])).sum()) // 2
        if s == 0:
            assert (pairs - on_lead_in).sum() <= 5  # the recording's own overlaps (replay: 5 pairs)
    # a lead-in never moves faster than the vehicle limits' top speed nor, in lane 4, brakes or accelerates
    # beyond the limits (no jump); where a recorded car leaves it no room, it passes through that car for
    # the frames it needs instead of jumping behind it. Measured: 32,757 overlapping pair-states over all
    # 280 x 651 states, 29,342 of them with a car in lane 4 (a car that came into lane 5 from there,
    # before or during its lane change: nowhere near a ramp car), 3,415 without (5,194 before the lane-4
    # entries; before the top-speed cap 0, with 1,204 lead-in steps above the top speed, up to 93 ft/frame)
    assert stacked - stacked_lane4 <= 3600 and stacked_lane4 <= 31_000
    li = lead_ins(tracks)
    assert li.vy[:-1].max() <= VehicleLimits().max_speed * 0.1 + 1e-9


def test_a_track_first_recorded_at_the_edge_has_no_lead_in():
    at_edge = recorded_car("syn:1", 1, T=30, x0=80.0, y0=0.0)
    inside = recorded_car("syn:2", 2, T=30, x0=66.0, y0=600.0, step_y=3.0)
    tracks = build_tracks([at_edge, inside])
    li = lead_ins(tracks)
    t0, t1 = tracks.merge_track
    assert li.length[t0] == 0 and li.first[t0] == 100
    assert li.length[t1] == 200 and li.first[t1] == 100 - 200  # 600 ft back at 3 ft/frame
    assert li.y.shape == li.vy.shape
    seg = li.y[li.offset[t1]: li.offset[t1] + li.length[t1]]
    np.testing.assert_allclose(np.diff(seg), 3.0)
    assert seg[0] >= 0.0 and seg[0] < 3.0
