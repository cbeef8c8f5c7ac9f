"""Target-lane cars whose lead-in cannot stay in lane 5 come from lane 4 (``world.entry``)."""

import numpy as np
import pytest

from safeopt.merge.world.entry import LANE_CHANGE_FRAMES, lead_ins
from safeopt.merge.world.limits import VehicleLimits, limit_violations
from safeopt.merge.world.tracks import KIND_LANE5, build_tracks
from safeopt.merge.world.traffic import LANE5_CENTRE_FT, LANE_WIDTH_FT
from tests.support.merge_worlds import recorded_car

C5 = LANE5_CENTRE_FT


def _lane5_track(tracks):
    return int(np.flatnonzero(tracks.kind == KIND_LANE5)[0])


def _lead_in(li, t):
    o, n = li.offset[t], li.length[t]
    return li.x[o:o + n], li.y[o:o + n], li.vx[o:o + n], li.vy[o:o + n]


def _behind_car_s(*, y0, step_y):
    """The lead-ins and the lane-5 car L's track: L first recorded at frame 200 at 4 ft/frame (the yielding
    car of the ramp car M, front at 970 ft), behind car S, which drives lane 5 from ``y0`` at ``step_y``
    ft/frame over frames 100-200."""
    s = recorded_car("syn:2", 2, T=101, x0=C5, y0=y0, step_y=step_y, frame0=100)
    m = recorded_car("syn:1", 1, T=60, x0=70.0, y0=990.0, frame0=200, back=(C5, 970.0, 4.0))
    tracks = build_tracks([m, s])
    return lead_ins(tracks), _lane5_track(tracks)


def test_a_car_first_recorded_just_behind_a_faster_one_came_from_lane_4():
    # car S drives lane 5 at 8 ft/frame up to frame 200 (front at 1000 ft); the lane-5 car L is first
    # recorded at frame 200, 15 ft behind S's rear, at 4 ft/frame (the yielding car of the ramp car M).
    # Backwards in lane 5 L would have to have followed S at 8 ft/frame and then braked to 4 in one
    # frame: it came into lane 5 from lane 4
    li, t = _behind_car_s(y0=200.0, step_y=8.0)
    assert li.from_left[t]
    x, y, vx, vy = _lead_in(li, t)
    assert x[0] == pytest.approx(C5 - LANE_WIDTH_FT) and y[0] < 10.0  # from the edge, in lane 4
    assert np.all(x[:-LANE_CHANGE_FRAMES] == pytest.approx(C5 - LANE_WIDTH_FT))
    assert x[-1] == pytest.approx(C5, abs=0.05)  # the lane change ends at its first record
    steps = np.stack([vx, vy], axis=1)
    bad = limit_violations(steps[:-1], steps[1:], VehicleLimits())
    assert not any(v.any() for v in bad.values())  # within every limit, lateral and longitudinal
    assert vy[0] == pytest.approx(4.0)  # from the edge in lane 4 at its own speed, not S's 8 ft/frame


def test_a_car_with_room_behind_a_slower_one_stays_in_lane_5():
    # the same with S slower than L: backwards L falls back from S, the lane-5 lead-in is feasible
    li, t = _behind_car_s(y0=900.0, step_y=1.0)
    assert not li.from_left[t]
    x, y, _, vy = _lead_in(li, t)
    np.testing.assert_allclose(x, C5)
    assert vy.max() <= 4.0 + 1e-9


def test_merging_cars_never_come_from_lane_4():
    # a ramp car recorded just behind a faster ramp car keeps its own lane's lead-in
    ahead = recorded_car("syn:2", 2, T=101, x0=70.0, y0=200.0, step_y=8.0, frame0=100)
    car = recorded_car("syn:1", 1, T=60, x0=70.0, y0=970.0, frame0=200)
    tracks = build_tracks([car, ahead])
    li = lead_ins(tracks)
    assert not li.from_left.any()
    o, n = li.offset[tracks.merge_track[0]], li.length[tracks.merge_track[0]]
    np.testing.assert_allclose(li.x[o:o + n], 70.0)
