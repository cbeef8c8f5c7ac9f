"""The closed world's synthetic lane-5 traffic: measured inflow, recorded tracks first, seeded."""


import numpy as np
import pytest

from safeopt.errors import ModelError
from safeopt.merge.data import DEFAULT_OTHER_LENGTH_FT, load_merges
from safeopt.merge.report import trajectories_frame
from safeopt.merge.sim import simulate
from safeopt.merge.world.fill import (
    KIND_SYNTHETIC,
    density_figure,
    density_table,
    fill_tracks,
    is_synthetic,
    lane5_density,
    world_tracks,
)
from safeopt.merge.world.tracks import build_tracks
from safeopt.merge.world.traffic import ENTRY_Y_FT, WorldConfig, episode_world
from tests.support.merge_worlds import constant, recorded_car
from tests.support.paths import DATA_DIR


@pytest.fixture(scope="module")
def real():
    merges = load_merges(DATA_DIR)
    tracks = build_tracks(merges)
    return merges, tracks, fill_tracks(tracks, merges, "measured", seed=0)


def _syn_merges():
    """Three merging cars, each with a recorded yielding and front car 70 ft apart in lane 5."""
    return [recorded_car(f"syn:{i}", i, T=80, x0=66.0, y0=150.0 + 5 * i, step_x=-0.05, frame0=100 + 40 * i,
                         back=(54.0, 120.0 + 5 * i, 4.0), front=(54.0, 190.0 + 5 * i, 4.0)) for i in range(3)]


def test_fill_adds_synthetic_tracks_after_the_recorded_ones(real):
    merges, tracks, filled = real
    assert filled.n > tracks.n
    assert not is_synthetic(filled.kind[: tracks.n]).any() and is_synthetic(filled.kind[tracks.n:]).all()
    np.testing.assert_array_equal(filled.offsets[: tracks.n + 1], tracks.offsets)
    first = filled.offsets[tracks.n:-1]
    assert np.all(filled.y[first] == ENTRY_Y_FT)  # every synthetic vehicle enters at the upstream edge
    assert np.all(np.diff(filled.frame[filled.offsets[tracks.n]:]) != 0)


def test_no_synthetic_vehicle_overlaps_a_recorded_track(real):
    merges, tracks, filled = real
    L = DEFAULT_OTHER_LENGTH_FT
    syn = np.flatnonzero(is_synthetic(filled.kind))
    for t in np.flatnonzero((tracks.kind == 1) | (tracks.x[tracks.offsets[:-1]] < 60.0)):
        s = slice(tracks.offsets[t], tracks.offsets[t + 1])
        lane = tracks.x[s] < 60.0
        f, y, rl = tracks.frame[s][lane], tracks.y[s][lane], tracks.length[t]
        if f.size == 0:
            continue
        for u in syn[filled.source[syn] == tracks.source[t]]:
            su = slice(filled.offsets[u], filled.offsets[u + 1])
            common, i, j = np.intersect1d(filled.frame[su], f, return_indices=True)
            if common.size:
                a, b = filled.y[su][i], y[j]
                assert not np.any((a - L < b) & (b - rl < a)), (t, u)


def test_synthetic_vehicles_never_overlap_each_other(real):
    merges, tracks, filled = real
    syn = is_synthetic(filled.kind[filled.track_of_record])
    src, fr, y = filled.source[filled.track_of_record][syn], filled.frame[syn], filled.y[syn]
    order = np.lexsort((y, fr, src))
    same = (src[order][1:] == src[order][:-1]) & (fr[order][1:] == fr[order][:-1])
    gaps = np.diff(y[order]) - DEFAULT_OTHER_LENGTH_FT
    assert same.any() and np.all(gaps[same] > 0.0)


def test_density_of_the_filled_lane(real):
    merges, tracks, filled = real
    table = density_table(tracks, filled, merges).set_index("file")
    # the records alone hold a fraction of the implied density; the fill never leaves it below -15 %
    assert np.all(table.records_median < 0.5 * table.implied)
    assert np.all(table.filled_median >= 0.85 * table.implied)
    assert np.all(table.filled_median >= table.recorded_median)
    # where the recorded tracks as placed leave room, the fill brings the lane within +-15 % of it
    room = table.recorded_median < table.implied
    assert room.any() and np.all(np.abs(table.filled_vs_implied[room]) <= 0.15)


def test_same_seed_same_world_other_seed_other_world(real):
    merges = [m for m in real[0] if m.source == "df1.csv"]
    tracks = build_tracks(merges)
    filled = fill_tracks(tracks, merges, "measured", seed=5)
    again = fill_tracks(tracks, merges, "measured", seed=5)
    for name in ("frame", "y", "speed", "offsets", "source"):
        np.testing.assert_array_equal(getattr(again, name), getattr(filled, name))
    other = fill_tracks(tracks, merges, "measured", seed=6)
    assert other.n != filled.n or not np.array_equal(other.y, filled.y)


def test_fill_off_is_the_recorded_only_world():
    merges = _syn_merges()
    tracks = build_tracks(merges)
    assert world_tracks(tracks, merges, WorldConfig(traffic="closed", fill="none")) is tracks
    assert world_tracks(tracks, merges, WorldConfig(traffic="replay", fill="measured")) is tracks
    off = episode_world(tracks, merges, WorldConfig(traffic="closed", fill="none"))
    plain = episode_world(tracks, merges, WorldConfig(traffic="closed"))
    for name in ("track", "kind", "entry", "dx", "dy", "dvy", "length"):
        np.testing.assert_array_equal(getattr(off, name), getattr(plain, name))
    on = episode_world(tracks, merges, WorldConfig(traffic="closed", fill="measured", fill_seed=3))
    assert is_synthetic(on.kind).any()
    for i in range(off.n):  # the recorded vehicles are the same ones, entering at the same state
        rec = on.track[i][(on.track[i] >= 0) & ~is_synthetic(on.kind[i])]
        np.testing.assert_array_equal(np.sort(rec), np.sort(off.track[i][off.track[i] >= 0]))
        ent_on = dict(zip(on.track[i], on.entry[i]))
        assert all(ent_on[t] == e for t, e in zip(off.track[i], off.entry[i]) if t >= 0)


def test_synthetic_vehicles_are_flagged_in_the_trajectories():
    merges = _syn_merges()
    world = episode_world(build_tracks(merges), merges, WorldConfig(traffic="closed", fill="measured"))
    ro = simulate(world, constant(-0.02, 3.0))
    traj = trajectories_frame(ro)
    flags = traj[[c for c in traj.columns if c.endswith("_synthetic")]]
    assert flags.shape[1] > 0 and flags.to_numpy().any()
    tracks_flagged = np.unique(np.concatenate([traj[c.replace("_synthetic", "_track")][traj[c]] for c in flags]))
    kinds = {int(t): int(k) for t, k in zip(world.track.ravel(), world.kind.ravel())}
    assert all(kinds[int(t)] == KIND_SYNTHETIC for t in tracks_flagged)


def test_bad_fill_options_are_errors():
    merges = _syn_merges()
    tracks = build_tracks(merges)
    with pytest.raises(ModelError, match="fill"):
        fill_tracks(tracks, merges, "dense")
    with pytest.raises(ModelError, match="seed"):
        fill_tracks(tracks, merges, "measured", seed=-1)
    with pytest.raises(ModelError, match="WorldConfig.fill"):
        episode_world(tracks, merges, WorldConfig(traffic="closed", fill="more"))


def test_density_per_frame_and_figure(real, tmp_path):
    merges, tracks, filled = real
    frames, count, speed = lane5_density(filled, "df1.csv")
    assert frames.shape == count.shape == speed.shape and np.all(count >= 0)
    assert np.all(np.isnan(speed) == (count == 0))
    fig = density_figure(tracks, filled, merges)
    path = tmp_path / "lane5_density.png"
    fig.savefig(path, dpi=60)
    assert path.stat().st_size > 5000
