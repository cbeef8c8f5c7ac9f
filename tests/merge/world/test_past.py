"""The closed world past the records: lead-outs, and the vehicles an episode starts on them at state 0."""

import numpy as np
import pytest

from safeopt.merge.data import load_merges
from safeopt.merge.sim import simulate
from safeopt.merge.world.dense import dense_track
from safeopt.merge.world.entry import LEAD_IN_CLOSING_FT
from safeopt.merge.world.idm import IDMParams
from safeopt.merge.world.limits import limit_violations
from safeopt.merge.world.past import ENDED_DROPPED, ENDED_LEFT, dropped_in_episode, lead_outs
from safeopt.merge.world.tracks import build_tracks
from safeopt.merge.world.traffic import (
    EXIT_Y_FT,
    LANE5_CENTRE_FT,
    START_CLEARANCE_FT,
    WorldConfig,
    episode_world,
    past_start_counts,
)
from tests.support.merge_worlds import constant, recorded_car
from tests.support.paths import DATA_DIR

S0 = IDMParams().min_gap_ft


def _closed(merges):
    tracks = build_tracks(merges)
    return tracks, episode_world(tracks, merges, WorldConfig(traffic="closed"), merge_index=[0])


def _column(world, tracks, merge):
    return int(np.flatnonzero(world.track[0] == tracks.merge_track[merge])[0])


def test_a_car_past_its_records_starts_where_its_last_speed_carries_it_and_follows_its_lead_out():
    # car 2's rows end at frame 149 (y = 796 ft, 4 ft/frame, on the lane line at x = 56): the episode
    # of car 1 starts at frame 200, when car 2 has driven on 51 frames and kept to lane 5's centre; with
    # nothing near it, it keeps following its lead-out (its plan)
    ego = recorded_car("syn:1", 1, T=60, x0=80.0, y0=500.0, frame0=200)
    gone = recorded_car("syn:2", 2, T=50, x0=56.0, y0=600.0, frame0=100)
    tracks, world = _closed([ego, gone])
    c = _column(world, tracks, 1)
    assert world.start_past[0, c] and world.entry[0, c] == 0 and not world.boundary_entry[0, c]
    p = world.planned(0)
    assert p["present"][0, c] and p["in_plan"][0, c]
    np.testing.assert_allclose(p["y"][0, c], 796.0 + 4.0 * 51)
    assert p["x"][0, c] == pytest.approx(LANE5_CENTRE_FT)  # 0.2 ft/frame towards the centre: 3.3 ft in 17 frames
    assert past_start_counts(world) == {"placed": 1, "dropped": 0, "dropped_ego": 0}
    ro = simulate(world, constant(0.0, 4.0))
    k = list(ro.world_track[0]).index(tracks.merge_track[1])
    assert not ro.driven[0, k]  # its lead-out, not IDM
    j = np.flatnonzero(ro.near["track"][0, :, 0] == tracks.merge_track[1])
    assert j.size == 0 or ro.near["present"][0, j[0], 0]


def test_a_lead_out_keeps_at_least_s0_behind_a_slower_car_ahead():
    # car 2 (4 ft/frame) runs out of rows 188 ft behind car 3 (1 ft/frame): its lead-out closes in and
    # slows to car 3's speed, never closer than s0, never backwards
    ego = recorded_car("syn:1", 1, T=60, x0=80.0, y0=300.0, frame0=400)
    fast = recorded_car("syn:2", 2, T=50, x0=54.0, y0=600.0, frame0=100)
    slow = recorded_car("syn:3", 3, T=300, x0=54.0, y0=949.0, step_y=1.0, frame0=100)
    merges = [ego, fast, slow]
    tracks = build_tracks(merges)
    out = lead_outs(tracks)
    t2, t3 = tracks.merge_track[1], tracks.merge_track[2]
    y2 = out.y[out.offset[t2]: out.offset[t2] + out.length[t2]]
    f2 = 150 + np.arange(y2.size)
    y3 = np.where(f2 < 400, 949.0 + (f2 - 100), np.nan)
    q = out.offset[t3]
    y3 = np.where(f2 >= 400, out.y[np.clip(q + f2 - 400, q, q + max(out.length[t3] - 1, 0))], y3)
    y3 = np.where(f2 - 400 >= out.length[t3], np.nan, y3)  # car 3 has left
    gap = y3 - 15.0 - y2
    assert np.all(gap[np.isfinite(gap)] >= S0 - 1e-9)
    assert np.nanmin(gap) < 2.0 * S0 + 1.6 * 10.0  # it did close in (to about s0 + T v)
    steps = np.diff(np.concatenate([[796.0], y2]))
    assert np.all(steps >= 0.0) and np.all(steps <= 4.0 + 1e-9)
    assert steps[399 - 150] == pytest.approx(1.0, abs=0.01)  # at car 3's speed behind it
    # within the vehicle limits from its last record's 4 ft/frame on, so back towards 4 ft/frame once car 3 has left
    pf = IDMParams().limits.per_frame()
    dv = np.diff(np.concatenate([[4.0], steps]))
    assert dv.min() >= -pf["brake"] - 1e-9 and dv.max() <= pf["accel"] + 1e-9
    assert steps[-1] > steps[399 - 150] + 1.0 and dv[-1] > 0.0
    assert out.end[t2] in (ENDED_LEFT, 0) and out.end[t3] in (ENDED_LEFT, 0)


def _squeeze(with_car_ahead: bool, behind_step: float = 4.5):
    # car 2's rows end at frame 149 (front 796 ft, 4 ft/frame); car 4 is recorded behind it at
    # ``behind_step`` ft/frame (front 770 ft at frame 149) and pushes its lead-out on; car 3 ahead drives
    # 2 ft/frame
    ego = recorded_car("syn:1", 1, T=60, x0=80.0, y0=300.0, frame0=600)
    gone = recorded_car("syn:2", 2, T=50, x0=52.7, y0=600.0, frame0=100)
    behind = recorded_car("syn:4", 4, T=200, x0=52.7, y0=770.0 - behind_step * 49, step_y=behind_step, frame0=100)
    merges = [ego, gone, behind]
    if with_car_ahead:
        merges.append(recorded_car("syn:3", 3, T=300, x0=52.7, y0=900.0, step_y=2.0, frame0=100))
    tracks = build_tracks(merges)
    out = lead_outs(tracks)
    t = tracks.merge_track[1]
    return out, t, out.y[out.offset[t]: out.offset[t] + out.length[t]]


def test_a_lead_out_squeezed_between_recorded_cars_is_dropped():
    # pushed on at 4.5 ft/frame into a car at 2 ft/frame: the recording leaves no room for it at any
    # spacing the model keeps; it is dropped (it left the lane), never packed at s0
    out, t, y = _squeeze(True)
    assert out.end[t] == ENDED_DROPPED
    f = 150 + np.arange(y.size)
    gap = (900.0 + 2.0 * (f - 100)) - 15.0 - y
    speed = np.diff(np.concatenate([[796.0], y]))
    assert np.all(gap >= S0 + IDMParams().time_headway_s * 10.0 * speed - LEAD_IN_CLOSING_FT - 1e-6)


def test_a_lead_out_pushed_with_room_ahead_drives_on_within_the_limits():
    # pushed at 4.1 ft/frame (an acceleration of 1 ft/s^2 from 4 ft/frame): it is pushed on and drives on
    out, t, y = _squeeze(False, behind_step=4.1)
    assert out.end[t] == ENDED_LEFT
    steps = np.diff(np.concatenate([[796.0], y]))
    assert steps.max() == pytest.approx(4.1, abs=1e-6)  # pushed on by the car behind
    # pushed at 4.5 ft/frame, which it reaches only by accelerating beyond the limits when the car behind
    # reaches it: no admissible place, dropped (it left the lane), never overlapped
    out, t, y = _squeeze(False)
    assert out.end[t] == ENDED_DROPPED
    f = 150 + np.arange(y.size)
    assert np.all((y - 15.0) - (770.0 + 4.5 * (f - 149)) >= 0.0)
    assert np.all(np.diff(np.concatenate([[796.0], y])) <= 4.0 + 1e-5)  # to the 1e-6 ft of clearance


def test_a_car_past_its_records_is_never_started_on_the_ego():
    # car 2's last speed carries it to (54, 1000) at frame 200, 1.5 ft beside the ego of car 1 (which
    # starts on the ramp lane line, so car 2's lead-out has no reason to yield to it)
    ego = recorded_car("syn:1", 1, T=60, x0=61.5, y0=1004.0, frame0=200)
    gone = recorded_car("syn:2", 2, T=50, x0=54.0, y0=600.0, frame0=100)
    tracks, world = _closed([ego, gone])
    c = _column(world, tracks, 1)
    assert not world.start_past[0, c] and world.entry[0, c] == -1
    assert not world.planned(0)["present"][0, c]
    assert past_start_counts(world) == {"placed": 0, "dropped": 0, "dropped_ego": 1}


def test_replay_starts_no_car_past_its_records():
    ego = recorded_car("syn:1", 1, T=60, x0=80.0, y0=500.0, frame0=200)
    gone = recorded_car("syn:2", 2, T=50, x0=56.0, y0=600.0, frame0=100)
    merges = [ego, gone]
    world = episode_world(build_tracks(merges), merges, WorldConfig(traffic="replay"), merge_index=[0])
    assert not world.start_past.any() and past_start_counts(world)["placed"] == 0


@pytest.fixture(scope="module")
def real():
    merges = load_merges(DATA_DIR)
    tracks = build_tracks(merges)
    return merges, tracks, episode_world(tracks, merges, WorldConfig(traffic="closed"))


def test_real_cars_past_their_records_start_clear_of_everyone(real):
    merges, tracks, world = real
    counts = past_start_counts(world)
    assert counts["placed"] > 1000 and counts["dropped_ego"] <= 5
    p = world.planned(0)
    x, y, L, W, P = p["x"], p["y"], world.length, world.width, p["present"]
    sp = world.start_past
    # none within the start clearance of the ego
    lat = np.maximum(0.0, np.abs(x - world.ego_x0[:, None]) - 0.5 * (W + world.ego_width[:, None]))
    lon = np.maximum(0.0, np.maximum((world.ego_y0 - world.ego_length)[:, None] - y, (y - L) - world.ego_y0[:, None]))
    assert np.all(np.hypot(lat, lon)[sp] >= START_CLEARANCE_FT)
    # none overlaps another vehicle of the world at state 0
    latp = np.abs(x[:, :, None] - x[:, None, :]) < 0.5 * (W[:, :, None] + W[:, None, :])
    lonp = (y[:, :, None] - L[:, :, None] < y[:, None, :]) & (y[:, None, :] - L[:, None, :] < y[:, :, None])
    ov = latp & lonp & P[:, :, None] & P[:, None, :]
    k = np.arange(world.k)
    ov[:, k, k] = False
    assert not np.any(ov & (sp[:, :, None] | sp[:, None, :]))
    assert np.all(y[sp] - L[sp] < EXIT_Y_FT)


def test_real_lead_outs_are_within_the_speed_limits_and_counted(real):
    merges, tracks, world = real
    out = lead_outs(tracks)
    vmax = IDMParams().limits.max_speed * 0.1
    assert out.vy[:-1].min() >= 0.0 and out.vy[:-1].max() <= vmax + 1e-9
    # every step within the vehicle limits from the one before it (the first: from the last record's)
    lim = IDMParams().limits
    rec = np.flatnonzero(out.length > 1)
    i = np.concatenate([out.offset[t] + np.arange(1, out.length[t]) for t in rec])
    prev, step = np.stack([out.vx[i - 1], out.vy[i - 1]], axis=1), np.stack([out.vx[i], out.vy[i]], axis=1)
    assert not np.any(list(limit_violations(prev, step, lim, tol=1e-9).values()))
    first = out.offset[rec]
    dense_last = [dense_track(tracks, t) for t in rec]
    last = np.array([[d[2][-1] - d[2][-2], d[4][-1]] if d[1].size > 1 else [0.0, d[4][-1]] for d in dense_last])
    step0 = np.stack([out.vx[first], out.vy[first]], axis=1)
    assert not np.any(list(limit_violations(last, step0, lim, tol=1e-9).values()))
    ends = np.bincount(out.end, minlength=3)
    # 648 left, 311 dropped (139 before squeezed lead-outs were dropped too)
    assert ends[ENDED_LEFT] > 600 and ends[ENDED_DROPPED] < 0.35 * tracks.n
    # a dropped lead-out never starts an episode's car; one that left is no drop
    t0 = np.maximum(world.track, 0)
    assert not np.any(world.start_past & (out.end[t0] == ENDED_DROPPED)
                      & (world.frame0[:, None] - (world.dense_first + world.dense_len) >= out.length[t0]))
    assert world.past_dropped.sum() > 0


def test_a_lead_out_yields_to_the_recorded_car_it_would_run_into():
    # car 1's rows start at (54, 1004) at frame 200, where car 2's last speed would carry it: car 2's
    # lead-out has no admissible place and is dropped (counted), never started on the ego
    ego = recorded_car("syn:1", 1, T=60, x0=54.0, y0=1004.0, frame0=200)
    gone = recorded_car("syn:2", 2, T=50, x0=54.0, y0=600.0, frame0=100)
    tracks, world = _closed([ego, gone])
    assert lead_outs(tracks).end[tracks.merge_track[1]] == ENDED_DROPPED
    assert past_start_counts(world) == {"placed": 0, "dropped": 1, "dropped_ego": 0}
    assert not world.planned(0)["present"][0, _column(world, tracks, 1)]


def test_a_car_whose_lead_out_is_dropped_leaves_the_episode_there():
    # car 2's lead-out is squeezed between recorded car 4 behind and car 3 ahead (as above) and dropped; in an
    # episode that starts at frame 140 the car follows its records and lead-out and then leaves, never driven
    ego = recorded_car("syn:1", 1, T=60, x0=80.0, y0=740.0, frame0=140)  # beside it, far to the right
    gone = recorded_car("syn:2", 2, T=50, x0=52.7, y0=600.0, frame0=100)
    behind = recorded_car("syn:4", 4, T=200, x0=52.7, y0=770.0 - 4.5 * 49, step_y=4.5, frame0=100)
    ahead = recorded_car("syn:3", 3, T=300, x0=52.7, y0=900.0, step_y=2.0, frame0=100)
    merges = [ego, gone, behind, ahead]
    tracks = build_tracks(merges)
    world = episode_world(tracks, merges, WorldConfig(traffic="closed", fill="none"), merge_index=[0])
    c = _column(world, tracks, 1)
    assert world.out_end[0, c] == ENDED_DROPPED and dropped_in_episode(world) == 1
    gone_at = int(world.plan_end[0, c] + world.out_len[0, c] + 1)  # the first state without its lead-out
    assert 0 < gone_at <= world.last[0]
    ro = simulate(world, constant(0.0, 4.0))
    k = list(ro.world_track[0]).index(tracks.merge_track[1])
    assert not ro.driven[0, k]
    seen = (ro.near["track"][0] == tracks.merge_track[1]) & ro.near["present"][0]
    states = np.flatnonzero(seen.any(axis=0))
    assert states.size and states.max() < gone_at <= ro.steps[0]
