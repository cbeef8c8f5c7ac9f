"""Who is in whose lane: IDM leaders and the ego's own-lane roles by lane occupancy
(``world.nearby.same_lane``): a vehicle straddling the lane line is in both lanes it occupies."""

import numpy as np
import pytest

from safeopt.merge.scene import VehicleBatch
from safeopt.merge.sim import simulate
from safeopt.merge.world.motion import advance, initial_state
from safeopt.merge.world.nearby import LANE_INTRUSION_FT, ego_roles, leaders, same_lane
from safeopt.merge.world.tracks import build_tracks
from safeopt.merge.world.traffic import WorldConfig, episode_world
from tests.support.merge_worlds import constant, recorded_car


def _row(*cars):
    """One episode's (1, M) arrays from cars (x, y, width); every car 15 ft long and present."""
    x, y, w = (np.array([[c[k] for c in cars]], float) for k in range(3))
    return x, y, np.full(x.shape, 15.0), w, np.ones(x.shape, bool)


def test_a_straddling_car_is_the_leader_of_the_lane5_car_behind_it():
    # lane-5 car at its lane centre, 6 ft wide (49.7-55.7 ft); the ego 30 ft ahead straddles the lane line
    # at 59.55 ft, 6.4 ft wide (56.35-62.75 ft): no lateral box overlap, 2.35 ft inside lane 5's strip
    lead, gap = leaders(*_row((52.7, 100.0, 6.0), (59.55, 130.0, 6.4)))
    assert lead[0, 0] == 1 and gap[0, 0] == pytest.approx(130.0 - 15.0 - 100.0)
    # the old rule (box overlap only) did not see it: 6.85 ft apart, boxes 6.2 ft wide together
    assert abs(59.55 - 52.7) >= 0.5 * (6.0 + 6.4)


def test_a_car_fully_in_the_next_lane_is_no_leader():
    for x_next in (61.9, 64.7, 40.7, 43.6):  # boxes 58.9-64.9 / 61.7-67.7 / 37.7-43.7 / 40.6-46.6 ft: outside 46.7-58.7
        lead, gap = leaders(*_row((52.7, 100.0, 6.0), (x_next, 130.0, 6.0)))
        assert lead[0, 0] == -1 and np.isinf(gap[0, 0]), x_next


def test_the_intrusion_margin_separates_jitter_from_occupancy():
    # a car 6 ft wide whose box reaches just under / just over the margin into lane 5 (right edge 58.7 ft)
    inside = 58.7 + 3.0 - LANE_INTRUSION_FT
    assert not same_lane(np.array(52.7), np.array(6.0), np.array(inside + 0.01), np.array(6.0))
    assert same_lane(np.array(52.7), np.array(6.0), np.array(inside - 0.01), np.array(6.0))
    # and boxes that overlap laterally are always in the same lane, whatever the lanes
    assert same_lane(np.array(57.7), np.array(6.0), np.array(62.7), np.array(6.0))


def test_the_relation_is_the_lane_of_the_follower():
    # the straddling car's own leader: a lane-5 car ahead (its box 49.7-55.7 ft) does not occupy lane 6,
    # the straddler's lane (its centre 59.55 is in 58.7-70.7), and the boxes are apart: no leader
    lead, _ = leaders(*_row((59.55, 100.0, 6.4), (52.7, 130.0, 6.0)))
    assert lead[0, 0] == -1
    # a car ahead in lane 6 is its leader
    lead, _ = leaders(*_row((59.55, 100.0, 6.4), (64.7, 130.0, 6.0)))
    assert lead[0, 0] == 1


def test_ego_roles_follow_the_same_relation():
    def batch(x, y, w):
        a = np.array([x], float)
        return VehicleBatch(x=a, y=np.array([y], float), vx=np.zeros((1, len(x))), vy=np.zeros((1, len(x))),
                            length=np.full((1, len(x)), 15.0), width=np.array([w], float),
                            present=np.ones((1, len(x)), bool))
    ego = VehicleBatch(x=np.array([59.55]), y=np.array([130.0]), vx=np.zeros(1), vy=np.zeros(1),
                       length=np.array([15.0]), width=np.array([6.4]), present=np.ones(1, bool))
    # column 0: the lane-5 car behind (the ego occupies its lane); 1: a lane-4 car behind; 2: lane 6 ahead
    veh = batch([52.7, 40.7, 64.7], [100.0, 110.0, 160.0], [6.0, 6.0, 6.0])
    roles = ego_roles(ego, veh)
    assert roles["follower"][0] == 0 and roles["leader"][0] == 2
    assert roles["back"][0] == 0 and roles["front"][0] == -1


def test_closed_world_lane5_car_yields_to_a_straddling_ego():
    # a lane-5 car recorded as the yielding car of a ramp car that stops on the lane line (59.55 ft, 0.85 ft past it):
    # the lane-5 car, 40 ft behind and 2 ft/frame faster, must react to the ego and not run into it
    m = recorded_car("syn:1", 1, T=120, x0=59.55, y0=600.0, step_y=4.0, width=6.4, back=(52.7, 545.0, 6.0))
    merges = [m]
    world = episode_world(build_tracks(merges), merges, WorldConfig(traffic="closed"))
    state = initial_state(world)
    n = world.n
    for t in range(60):
        ego = VehicleBatch(x=np.full(n, 59.55), y=world.ego_y0 + 4.0 * t, vx=np.zeros(n), vy=np.full(n, 4.0),
                           length=world.ego_length, width=world.ego_width, present=np.ones(n, bool))
        state = advance(world, t, state, ego, world.config.idm)
    col = np.flatnonzero(world.track[0] >= 0)
    assert state["driven"][0, col].any()  # it reacted to the ego and drives by IDM
    ro = simulate(world, constant(0.0, 4.0))
    assert ro.outcome[0] != "collided" and ro.collided_track[0] == -1


def test_a_recorded_car_keeps_its_records_while_a_reacting_leader_is_no_closer_than_recorded():
    # lane 5: a front car A (rear at 620 ft) and a yielding car B (front at 590 ft) of a ramp car in the
    # auxiliary lane, both at 4 ft/frame: B's recorded gap is 30 ft, below IDM's desired gap (about 70 ft)
    m = recorded_car("syn:1", 1, T=80, x0=64.7, y0=600.0, step_y=4.0, back=(52.7, 590.0, 4.0),
                     front=(52.7, 620.0, 4.0))
    world = episode_world(build_tracks([m]), [m], WorldConfig(traffic="closed"))
    state = initial_state(world)
    lane5 = np.flatnonzero(state["present"][0] & (np.abs(state["x"][0] - 52.7) < 1.0))
    a, b = lane5[np.argmax(state["y"][0, lane5])], lane5[np.argmin(state["y"][0, lane5])]
    assert state["y"][0, a] - world.length[0, a] - state["y"][0, b] == pytest.approx(30.0)
    ego = VehicleBatch(x=np.full(1, 64.7), y=np.full(1, 600.0), vx=np.zeros(1), vy=np.full(1, 4.0),
                       length=world.ego_length, width=world.ego_width, present=np.ones(1, bool))
    for shift, reacts in ((10.0, False), (0.0, False), (-5.0, True)):
        s = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in state.items()}
        s["driven"][0, a] = True  # A reacted (to something ahead) and drives by IDM, still on its records
        s["y"][0, a] += shift     # ahead of its records, on them, or behind them
        nxt = advance(world, 0, s, ego, world.config.idm)
        assert bool(nxt["driven"][0, b]) is reacts, shift


def test_a_recorded_car_behind_the_ego_keeps_its_records_while_the_ego_is_no_closer_than_its_human():
    # the ego's human drives the auxiliary lane at 4 ft/frame; a ramp car recorded 30 ft behind it (below
    # IDM's desired gap) at the same speed: while the ego is where its human was, or ahead, the car keeps
    # its records; an ego 5 ft behind its human is closer than the recording put it, and the car reacts
    ego_car = recorded_car("syn:1", 1, T=80, x0=64.7, y0=600.0, step_y=4.0)
    behind = recorded_car("syn:2", 2, T=80, x0=64.7, y0=555.0, step_y=4.0)
    merges = [ego_car, behind]
    tracks = build_tracks(merges)
    world = episode_world(tracks, merges, WorldConfig(traffic="closed"), merge_index=[0])
    state = initial_state(world)
    c = int(np.flatnonzero(world.track[0] == tracks.merge_track[1])[0])
    gap = world.human_y[0, 0] - world.ego_length[0] - state["y"][0, c]
    assert state["present"][0, c] and gap == pytest.approx(30.0)
    for shift, reacts in ((10.0, False), (0.0, False), (-5.0, True)):
        ego = VehicleBatch(x=np.full(1, 64.7), y=np.full(1, 600.0 + shift), vx=np.zeros(1), vy=np.full(1, 4.0),
                           length=world.ego_length, width=world.ego_width, present=np.ones(1, bool))
        s = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in state.items()}
        nxt = advance(world, 0, s, ego, world.config.idm)
        assert bool(nxt["driven"][0, c]) is reacts, shift
