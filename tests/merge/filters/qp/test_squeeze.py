"""The QP filter where two vehicles' longitudinal faces squeeze the ego: the rows of the vehicles the ego
is laterally clear of take their lateral face (docs/qp_filter.md, "The last collision and close merges
of the plain QP, traced"). Scenes built after the closed-traffic merges df3:537 (the ego waiting beside
a lane-5 gap that closes on it), df2:1087 and df3:1211."""

from __future__ import annotations

import numpy as np
import pytest

import safeopt.merge.filters.qp.constraints as constraints
from safeopt.merge.filters.qp import MODE_CORRECTED, MODE_PASSED, MODE_SOFT, QPSafetyFilter, build_constraints
from safeopt.merge.filters.qp.config import QPFilterConfig
from safeopt.merge.geometry import box_distance
from safeopt.merge.scene import Scene, VehicleBatch
from safeopt.merge.world.limits import VehicleLimits, admissible_step

LEFT, RIGHT, BEHIND, AHEAD = range(4)

#: The filter parameters these scenarios were traced with (the defaults before examples/sweep_qp.toml).
TRACED = QPFilterConfig(d_safe=4.0, gamma=0.05, seek_margin=3.0)


def car(x, y, vx=0.0, vy=0.0, length=15.0, width=6.4):
    return VehicleBatch(*(np.array([float(v)]) for v in (x, y, vx, vy, length, width)), present=np.ones(1, bool))


def scene_at(ego, front, back, leader=None, others=None, frame=10, lane=6):
    return Scene.from_roles(ego=ego, front=front, back=back, leader=leader or VehicleBatch.absent(1),
                            others=others or (), lane=np.array([lane]), frame=np.array([frame]))


def old_faces(monkeypatch):
    """The face selection before the fix: a_bc's best face for every row."""
    monkeypatch.setattr(constraints, "_lateral_where_squeezed", lambda s, *a: (s, np.zeros(s.shape, bool)))


# the ego (15.5 x 6.9 ft) waits 2.2 ft right of two lane-5 cars, 4 ft behind one and 4 ft ahead of the other
# (a gap of exactly its length and two distances) while the car behind closes on the one ahead at 0.4 ft/frame
EGO = dict(length=15.5, width=6.9)
EGO_X = 55.9 + 2.2 + 3.45
FRONT = dict(x=52.7, y=1000.0 + 4.0 + 12.5, vy=0.8, length=12.5)
BACK = dict(x=52.7, y=1000.0 - 15.5 - 4.0, vy=1.2)
A_BC = np.array([[-0.10, 1.0]])  # BC still edges left, towards the lane line


def squeeze_loop(frames=30):
    """The filter in closed loop on the squeeze scene, the two lane-5 cars at constant velocity; returns
    the smallest box distance to either, ft, and the applied actions (frames, 2)."""
    flt = QPSafetyFilter(TRACED)
    flt.reset(1)
    ex, ey, prev = EGO_X, 1000.0, np.array([0.0, 1.0])
    closest, actions = np.inf, []
    for t in range(frames):
        ego = car(ex, ey, *prev, **EGO)
        front = car(FRONT["x"], FRONT["y"] + FRONT["vy"] * t, 0.0, FRONT["vy"], length=FRONT["length"])
        back = car(BACK["x"], BACK["y"] + BACK["vy"] * t, 0.0, BACK["vy"])
        closest = min(closest, float(box_distance(ego, front)[0]), float(box_distance(ego, back)[0]))
        a = flt(scene_at(ego, front, back, frame=t + 1), A_BC).action[0]
        assert not admissible_step(prev[None], a[None], VehicleLimits())[1][0]  # every action within the limits
        actions.append(a)
        ex, ey, prev = ex + a[0], ey + a[1], a
    return closest, np.array(actions)


def test_a_gap_closing_on_the_waiting_ego_is_met_by_the_lateral_faces():
    ego = car(EGO_X, 1000.0, 0.0, 1.0, **EGO)
    # 3 ft from each (2 ft short of room for 4 ft on both sides); a_bc's best faces are the longitudinal ones
    front = car(FRONT["x"], FRONT["y"] - 1.0, 0.0, FRONT["vy"], length=FRONT["length"])
    back = car(BACK["x"], BACK["y"] + 1.0, 0.0, BACK["vy"])
    cons = build_constraints(scene_at(ego, front, back), A_BC, TRACED)
    # row 0 the front car, row 1 the back car: the ego stays behind the one and keeps right of the other (not
    # ahead of it: both lateral gaps are 2.2 ft, and on a tie the car behind gives way)
    np.testing.assert_array_equal(cons.side[0, :2], [BEHIND, RIGHT])
    np.testing.assert_array_equal(cons.lateral[0, :2], [False, True])
    out = QPSafetyFilter(TRACED)(scene_at(ego, front, back), A_BC)
    assert out.action[0, 0] == pytest.approx(VehicleLimits().lateral_accel * 0.01)  # away from lane 5 at the limit


def test_a_car_moving_into_the_ego_lane_keeps_its_longitudinal_face():
    # as above, but the front car changes lanes towards the ego at 0.2 ft/frame (faster than the ego can open
    # the lateral gap, 0.16 ft/frame^2): only the back car may give way
    ego = car(EGO_X, 1000.0, 0.0, 1.0, **EGO)
    front = car(FRONT["x"], FRONT["y"] - 1.0, 0.2, FRONT["vy"], length=FRONT["length"])
    back = car(BACK["x"], BACK["y"] + 1.0, 0.0, BACK["vy"])
    cons = build_constraints(scene_at(ego, front, back), A_BC, TRACED)
    np.testing.assert_array_equal(cons.side[0, :2], [BEHIND, RIGHT])
    # and where the back car changes lanes towards the ego too, neither gives way: the QP stays as it was
    back = car(BACK["x"], BACK["y"] + 1.0, 0.2, BACK["vy"])
    cons = build_constraints(scene_at(ego, front, back), A_BC, TRACED)
    np.testing.assert_array_equal(cons.side[0, :2], [BEHIND, AHEAD])
    assert not cons.lateral.any()


def test_the_squeezed_ego_keeps_its_distance_where_the_longitudinal_faces_did_not(monkeypatch):
    closest, actions = squeeze_loop()
    assert closest > 3.3  # the unsafe distance of the metrics
    assert actions[:5, 0].min() > 0.0  # it moves right at once
    old_faces(monkeypatch)
    closest_old, _ = squeeze_loop()
    assert closest_old < 3.3  # the two longitudinal rows eroded together in the soft QP


def test_a_lateral_face_already_met_resolves_a_conflict_of_rates(monkeypatch):
    # after df2:1087 at state 40: the leader 24 ft ahead at 3.7 ft/frame, a lane-5 car 8.8 ft behind and 8.25 ft
    # to the left at 4.6 ft/frame; a_bc (4.6) meets that car's "ahead" face best, whose rate asks a_y >= 4.475,
    # the leader's asks a_y <= 4.451: room enough for 4 ft from both, but not at both rates
    ego = car(65.8, 756.4, 0.0, 4.43, length=12.5, width=5.5)
    leader = car(65.8, 756.4 + 24.0 + 14.0, 0.0, 3.7, length=14.0)
    beside = car(51.6, 735.1, 0.0, 4.6, length=12.5)
    far = VehicleBatch.absent(1)
    a_bc = np.array([[0.0, 4.6]])
    scene = scene_at(ego, far, far, leader=leader, others=[beside])
    cons = build_constraints(scene, a_bc, TRACED)
    assert cons.side[0, 2] == BEHIND and cons.side[0, 3] == RIGHT and cons.lateral[0, 3]
    out = QPSafetyFilter(TRACED)(scene, a_bc)
    assert out.info["mode"][0] == MODE_CORRECTED and out.info["slack"][0].max() == 0.0  # the exact QP, certified
    old_faces(monkeypatch)
    old = QPSafetyFilter(TRACED)(scene, a_bc)
    assert old.info["mode"][0] == MODE_SOFT and old.info["slack"][0, 2] > 0.01  # it closed on the leader
    assert old.action[0, 1] > out.action[0, 1]


def test_a_conflict_of_rates_with_room_keeps_a_lateral_face_the_ego_is_short_of():
    # df3:1211 at state 43 before the world's fix: a car passing 1.7 ft to the right at 4.42 ft/frame, the leader
    # ahead at 1.36; 48 ft of room between them: the rows stay and the soft QP decides (a lateral face 2.3 ft
    # short would abort merges into gaps that close but are open, df2:1031)
    ego = car(67.6, 678.1, 0.0, 1.80, length=16.5, width=7.4)
    leader = car(64.7, 710.4, 0.0, 1.36, length=14.5, width=5.9)
    passing = car(76.7, 630.6, 0.0, 4.42, length=21.5, width=7.4)
    far = VehicleBatch.absent(1)
    cons = build_constraints(scene_at(ego, far, far, leader=leader, others=[passing]), np.array([[0.0, 1.91]]),
                             TRACED)
    np.testing.assert_array_equal(cons.side[0, 2:4], [BEHIND, AHEAD])
    assert not cons.lateral.any()


def test_a_safe_action_and_a_car_in_the_ego_lane_keep_their_faces():
    # a gap with room: a_bc meets every row and is kept
    ego = car(EGO_X, 1000.0, 0.0, 1.0, **EGO)
    front = car(FRONT["x"], FRONT["y"] + 20.0, 0.0, 1.0, length=FRONT["length"])
    back = car(BACK["x"], BACK["y"] - 20.0, 0.0, 1.0)
    out = QPSafetyFilter(TRACED)(scene_at(ego, front, back), np.array([[0.0, 1.0]]))
    assert out.info["mode"][0] == MODE_PASSED and not build_constraints(
        scene_at(ego, front, back), np.array([[0.0, 1.0]]), TRACED).lateral.any()
    # a leader and a follower in the ego's own lane squeeze it: no lateral face exists, the rows stay
    ego = car(64.7, 700.0, 0.0, 2.0, length=15.0, width=6.4)
    leader = car(64.7, 700.0 + 5.0 + 15.0, 0.0, 1.5)
    follower = car(64.7, 700.0 - 15.0 - 5.0, 0.0, 2.5)
    far = VehicleBatch.absent(1)
    cons = build_constraints(scene_at(ego, far, far, leader=leader, others=[follower]), np.array([[0.0, 2.0]]),
                             TRACED)
    np.testing.assert_array_equal(cons.side[0, 2:4], [BEHIND, AHEAD])
    assert not cons.lateral.any()
