"""Track building: identity from the files (own rows, chains, pairs, the ego's own car after its rows)."""


import numpy as np
import pytest

from safeopt.errors import DataError
from safeopt.merge.data import Merge
from safeopt.merge.world.tracks import KIND_LANE5, KIND_MERGING, build_tracks


def _merge(mid, vid, frames, x, y, vel, *, back=None, front=None, length=15.0):
    T = frames.shape[0]
    none = np.zeros(T, bool)

    def car(spec, default):
        if spec is None:
            return np.full(T, 55.0), np.full(T, default), np.full(T, 40.0), none
        return spec[0], spec[1], spec[2], ~none

    bx, by, bv, bp = car(back, 200.0)
    fx, fy, fv, fp = car(front, 1383.0)
    return Merge(
        merge_id=mid, source="syn.csv", vehicle_id=vid, frame=frames, x=x, y=y, vel=vel, acc=np.zeros(T),
        lane=np.full(T, 6), length=length, width=6.0, v_class=2, front_x=fx, front_rear_y=fy, front_vel=fv,
        front_length=np.full(T, 15.0), front_width=np.full(T, 6.0), front_present=fp, back_x=bx, back_y=by,
        back_vel=bv, back_length=np.full(T, 15.0), back_width=np.full(T, 6.0), back_present=bp,
        front_acc=np.zeros(T), back_acc=np.zeros(T), leader_id=np.zeros(T, np.int64), leader_y=y,
        leader_present=none, follower_id=np.zeros(T, np.int64),
    )


def _two_merges():
    """Car 1 merges over frames 100-129 and stops being recorded; car 2, 60 ft behind it, records it
    as its front car on frames 100-159 (the first 30 are car 1's own rows, the rest its ghost), and a
    lane-5 car 30 ft behind car 2 as its back car (yielding and, 18 ft long, nobody's front)."""
    f1, f2 = np.arange(100, 130), np.arange(100, 160)
    y1 = 700.0 + 4.0 * np.arange(30)
    x1 = np.linspace(60.0, 57.2, 30)
    m1 = _merge("syn:1", 1, f1, x1, y1, np.full(30, 40.0), length=16.0)
    y1_all = 700.0 + 4.0 * np.arange(60)
    x1_all = np.r_[x1, np.full(30, 57.0)]
    y2 = 640.0 + 4.0 * np.arange(60)
    m2 = _merge("syn:2", 2, f2, np.full(60, 62.0), y2, np.full(60, 40.0),
                front=(x1_all, y1_all - 16.0, np.full(60, 40.0)),
                back=(np.full(60, 54.0), y2 - 30.0, np.full(60, 40.0)))
    return m1, m2


def test_merging_cars_own_rows_and_their_continuation_are_one_track():
    m1, m2 = _two_merges()
    tr = build_tracks([m1, m2])
    assert tr.n == 3 and list(tr.kind) == [KIND_MERGING, KIND_MERGING, KIND_LANE5]
    t1 = tr.merge_track[0]
    rows = slice(tr.offsets[t1], tr.offsets[t1 + 1])
    np.testing.assert_array_equal(tr.frame[rows], np.arange(100, 160))  # own rows, then the ghost frames
    assert tr.own_row[rows].sum() == 30
    np.testing.assert_allclose(tr.y[rows], 700.0 + 4.0 * np.arange(60))  # rear + its own length = its front
    a = tr.audit
    assert a.own_row_records == 30 and a.ghost_links == 1 and a.ghost_records == 30 and a.lane5_tracks == 1


def test_lane5_car_gets_the_default_length_without_a_front_back_pair():
    tr = build_tracks(list(_two_merges()))
    lane5 = np.flatnonzero(tr.kind == KIND_LANE5)[0]
    assert tr.length[lane5] == 15.0 and not tr.length_measured[lane5]


def test_no_merge_is_an_error():
    with pytest.raises(DataError, match="at least one merge"):
        build_tracks([])


def test_real_tracks_have_one_size_and_increasing_frames(real):
    merges, tr = real
    assert (tr.kind == KIND_MERGING).sum() == len(merges) == 280
    rt = tr.track_of_record
    same = rt[1:] == rt[:-1]
    assert np.all(np.diff(tr.frame)[same] > 0)
    assert np.all((tr.length >= 8.0) & (tr.length <= 30.0))
    assert tr.audit.conflict_frames == 0


def test_real_ghost_of_df1_407_is_its_own_car(real):
    # vehicle 402's yielding record at frame 1107 is car 407 one frame after its rows end
    merges, tr = real
    i = [m.merge_id for m in merges].index("df1:407")
    rows = slice(tr.offsets[tr.merge_track[i]], tr.offsets[tr.merge_track[i] + 1])
    k = np.flatnonzero(tr.frame[rows] == 1107)
    assert k.size == 1 and not tr.own_row[rows][k[0]]
    np.testing.assert_allclose([tr.x[rows][k[0]], tr.y[rows][k[0]]], [56.994, 582.493])


def test_real_no_lane5_track_sits_on_a_merging_car(real):
    """No lane-5 track is, at any frame, within 3 ft (x and y) of a merging car's position."""
    merges, tr = real
    rt = tr.track_of_record
    lane5 = tr.kind[rt] == KIND_LANE5
    for src in np.unique(tr.source):
        mine = tr.source[rt] == src
        a = np.flatnonzero(mine & ~lane5)
        b = np.flatnonzero(mine & lane5)
        key_a = tr.frame[a] * 8192.0 + tr.y[a]
        order = np.argsort(key_a)
        j = np.searchsorted(key_a[order], tr.frame[b] * 8192.0 + tr.y[b])
        for c in (np.clip(j - 1, 0, a.size - 1), np.clip(j, 0, a.size - 1)):
            k = a[order[c]]
            near = (tr.frame[k] == tr.frame[b]) & (np.abs(tr.y[k] - tr.y[b]) < 3.0) & (np.abs(tr.x[k] - tr.x[b]) < 3.0)
            assert not near.any()


def test_real_leader_and_follower_counts_add_up(real):
    a = real[1].audit
    assert a.leaders_merging + a.leaders_lane5 + a.leaders_dropped == a.leader_frames > 0
    assert a.followers_merging + a.followers_lane5 + a.followers_dropped == a.follower_frames > 0
