"""The lane grid ends at the auxiliary lane: no closed-world vehicle keeps to a lane right of it
(docs/qp_filter.md, "The last collision and close merges of the plain QP, traced": a driven ramp car
kept to 76.7 ft, a lane the road does not have, and passed the ego 1.7 ft to its right)."""

from __future__ import annotations

import numpy as np
import pytest

from safeopt.merge.sim import simulate
from safeopt.merge.world.nearby import same_lane
from safeopt.merge.world.tracks import build_tracks
from safeopt.merge.world.traffic import (
    LANE5_CENTRE_FT,
    LANE5_RIGHT_LINE_FT,
    LANE_KEEP_STEP_FT,
    WorldConfig,
    episode_world,
    lane_centre,
    lane_keeping,
)
from tests.support.merge_worlds import constant, recorded_car

AUX_CENTRE = LANE5_CENTRE_FT + 12.0
AUX_RIGHT_LINE = LANE5_RIGHT_LINE_FT + 12.0


def test_a_position_right_of_the_auxiliary_lane_is_in_it():
    x = np.array([AUX_RIGHT_LINE - 0.5, AUX_RIGHT_LINE + 0.5, 76.7, 90.0])
    np.testing.assert_allclose(lane_centre(x), AUX_CENTRE)
    # lane keeping takes a ramp car recorded right of the line back into the auxiliary lane, never further out,
    # and a car drifting right in the auxiliary lane does not change into a lane that is not there
    np.testing.assert_allclose(lane_keeping(np.array([71.86, 66.0]), np.array([0.0, 0.3])),
                               [-LANE_KEEP_STEP_FT, -LANE_KEEP_STEP_FT])
    # the mainline lanes are as before: lane 5 and lane 4
    assert lane_centre(np.array([50.0]))[0] == pytest.approx(LANE5_CENTRE_FT)
    assert lane_centre(np.array([40.0]))[0] == pytest.approx(LANE5_CENTRE_FT - 12.0)
    # a car at 71.9 ft shares the auxiliary lane with a car at 66 ft (it is its leader or follower)
    assert same_lane(np.array([71.9]), np.array([6.0]), np.array([66.0]), np.array([6.0]))[0]


def test_a_driven_ramp_car_behind_the_ego_follows_it_in_the_auxiliary_lane():
    # the ego at 2.5 ft/frame in the auxiliary lane (its human drove 3 ft/frame, so the ego is closer than
    # the recording put it); a ramp car recorded 60 ft behind at 71.9 ft, 5 ft/frame: it sees the ego as
    # its leader and is driven; before the fix lane keeping took it to 76.7 ft, out of the ego's lane,
    # and it passed the ego
    ego = recorded_car("syn:1", 1, T=60, x0=66.0, y0=700.0, step_y=3.0)
    ramp = recorded_car("syn:2", 2, T=60, x0=71.9, y0=640.0, step_y=5.0)
    merges = [ego, ramp]
    tracks = build_tracks(merges)
    world = episode_world(tracks, merges, WorldConfig(traffic="closed", fill="none"), merge_index=[0])
    ro = simulate(world, constant(0.0, 2.5))
    j = list(ro.world_track[0]).index(tracks.merge_track[1])
    assert ro.driven[0, j]
    seen = ro.near["present"][0] & (ro.near["track"][0] == tracks.merge_track[1])
    x, y = ro.near["x"][0][seen], ro.near["y"][0][seen]
    ego_y = np.broadcast_to(ro.ego_y[0], seen.shape)[seen]
    assert x.max() <= 71.9 + 1e-9 and x[-1] < AUX_RIGHT_LINE  # back towards the auxiliary lane's centre
    assert np.all(y < ego_y)  # it never passes the ego
    assert ro.outcome[0] != "collided"
