"""The lane-change plan of ``qp-merge`` (docs/qp_filter.md, section 9b) and gap seeking's stall test on the
columns of the target-lane cars."""

from __future__ import annotations

import numpy as np
import pytest

from safeopt.errors import ModelError
from safeopt.merge.data import GORE_Y_FT, MERGE_X_FT
from safeopt.merge.filters.qp import (
    ASSIST_HOLD,
    MERGE_PLAN,
    SEEK_TARGETS,
    MergePlan,
    QPFilterConfig,
    QPSafetyFilter,
    nearest_gap,
    plan_reference,
    qp_filter_factory,
    qp_merge_filter_factory,
)
from safeopt.merge.filters.registry import make_filter
from safeopt.merge.geometry import box_distance
from safeopt.merge.scene import STATUS_PASSED, Scene, VehicleBatch
from safeopt.solvers.qp2 import ACCEPT_TOL


def car(x, y, vx=0.0, vy=4.0, present=True) -> VehicleBatch:
    """One vehicle per merge (a (1,) batch), 15 ft long and 6 ft wide."""
    one = lambda v: np.array([float(v)])  # noqa: E731
    return VehicleBatch(x=one(x), y=one(y), vx=one(vx), vy=one(vy), length=one(15.0), width=one(6.0),
                        present=np.array([present]))


def scene_of(ego: VehicleBatch, frame: int, **roles) -> Scene:
    lane = np.array([5 if ego.x[0] < MERGE_X_FT else 6])
    return Scene.from_roles(ego=ego, lane=lane, frame=np.array([frame]), **roles)


def drive(filt, a_bc, ego_xy=(66.0, 900.0), v=4.0, lane5_car=None, max_steps=400):
    """A closed loop of one merge: the ego moves by the filter's action (the filter's bounds lie within the
    vehicle limits), ``a_bc`` (2,) every step; ``lane5_car``: (x, y_offset) of a target-lane car moving at
    ``v`` beside the ego. Returns ``(merged, ys (steps,), distances (steps,), outputs)``."""
    x, y = ego_xy
    vx, vy = 0.0, v
    cy = None if lane5_car is None else y + lane5_car[1]
    filt.reset(1)
    dists, outs, ys = [], [], []
    for t in range(max_steps):
        if x < MERGE_X_FT:
            return True, np.array(ys), np.array(dists), outs
        if y >= GORE_Y_FT:
            return False, np.array(ys), np.array(dists), outs
        ego = car(x, y, vx, vy)
        roles = {} if cy is None else {"front": car(lane5_car[0], cy, 0.0, v)}
        out = filt(scene_of(ego, t, **roles), np.array([a_bc], float))
        outs.append(out)
        vx, vy = out.action[0]
        x, y = x + vx, y + vy
        ys.append(y)
        if cy is not None:
            cy += v
            dists.append(float(box_distance(car(x, y), car(lane5_car[0], cy))[0]))
    return False, np.array(ys), np.array(dists), outs


def test_plan_reference_asks_for_the_rate_the_time_to_the_gore_leaves():
    plan = MergePlan()
    # 13.3 ft to the centre of lane 5 (52.7 ft), 244.5 ft to the gore at 4 ft/frame: 61.1 frames, less
    # the reserve
    a_bc = np.array([[-0.1, 4.0]])
    ref, urgent, rate = plan_reference(scene_of(car(66.0, 1100.0), 5), a_bc, plan, MERGE_X_FT)
    dx = 66.0 - plan.target_x
    need = dx / ((GORE_Y_FT - 1100.0) / 4.0 - plan.reserve)
    assert urgent[0] and rate[0] == pytest.approx(need)
    assert ref[0] == pytest.approx([-min(plan.gain * need, plan.lateral_rate), 4.0])
    # far from the gore BC's own rate suffices: the reference is a_bc
    ref, urgent, rate = plan_reference(scene_of(car(66.0, 300.0), 5), a_bc, plan, MERGE_X_FT)
    assert not urgent[0] and rate[0] == pytest.approx(dx / ((GORE_Y_FT - 300.0) / 4.0 - plan.reserve))
    assert np.array_equal(ref, a_bc)
    # in lane 5, or past the gore: nothing to plan
    for ego in (car(56.0, 1200.0), car(66.0, GORE_Y_FT + 1.0)):
        assert not plan_reference(scene_of(ego, 5), a_bc, plan, MERGE_X_FT)[1][0]
    # the urgency grows as the time to the gore shrinks
    rates = [plan_reference(scene_of(car(66.0, y), 5), a_bc, plan, MERGE_X_FT)[2][0] for y in (600, 900, 1200)]
    assert rates[0] < rates[1] < rates[2]


def test_an_ego_that_bc_leaves_on_the_ramp_gets_across_before_the_gore():
    slow = (-0.02, 4.0)  # 12 ft at 0.02 ft/frame take 600 frames; the gore is 111 frames away
    merged_qp, *_ = drive(qp_filter_factory(), slow)
    assert not merged_qp  # the QP filter alone keeps BC's safe, slow action: the ego reaches the gore
    filt = qp_merge_filter_factory()
    merged, ys, _, outs = drive(filt, slow)
    assert merged and ys[-1] < GORE_Y_FT
    assert filt.counts["plan"] > 0
    for out in outs:  # every applied action is the certified optimum of the QP around its reference
        assert out.info["max_violation"][0] <= ACCEPT_TOL and out.info["mode"][0] in (0, 1)


def test_the_plan_never_steers_into_a_present_car():
    """A target-lane car beside the ego at the ego's speed all the way to the gore: the plan asks to move
    across, the QP rows bind, and the distance never drops below d_safe. (Whether the ego then gets past
    the car is not asserted: here it does not, docs/qp_filter.md section 9b, "What it gives up".)
    A plan of gain 3 (the earlier defaults) asks for a lateral rate that the time-to-collision
    check refuses here; the gentler default plan (gain 1.5) is taken up and cut by the rows."""
    filt = qp_merge_filter_factory(QPFilterConfig(plan=MergePlan(gain=3.0, reserve=40.0, lateral_rate=0.75)))
    _, _, dists, outs = drive(filt, (-0.02, 4.0), ego_xy=(64.5, 900.0), lane5_car=(54.0, 0.0))
    assert dists.min() >= filt.config.d_safe - 1e-6
    assert not any(o.info["planned"][0] for o in outs)
    filt = qp_merge_filter_factory()
    merged, ys, dists, outs = drive(filt, (-0.02, 4.0), ego_xy=(64.5, 900.0), lane5_car=(54.0, 0.0))
    assert dists.min() >= filt.config.d_safe - 1e-6
    planned = [o for o in outs if o.info["planned"][0]]
    assert planned and any(o.info["seek_target"][0] > 0 for o in outs)  # planned, blocked, then seeking a gap
    assert any(o.action[0, 0] > o.info["reference"][0, 0] + 1e-9 for o in planned)  # the rows cut the plan
    for o in outs:
        assert o.info["max_violation"][0] <= ACCEPT_TOL and o.info["mode"][0] in (0, 1)


def test_nearest_gap_is_the_closest_gap_the_ego_fits_into():
    # target-lane cars (15 ft long) with fronts at 700, 735 (a 20 ft gap behind it) and 810 (a 60 ft gap)
    ego = car(62.0, 720.0)
    cars = [car(54.0, 700.0), car(54.0, 735.0), car(54.0, 810.0), car(66.0, 760.0)]  # the last: not lane 5
    scene = Scene(ego=ego, nearby=VehicleBatch.stack(cars, 1), track=np.arange(4)[None, :],
                  front_index=np.array([1]), back_index=np.array([0]), leader_index=np.array([3]),
                  follower_index=np.array([-1]), lane=np.array([6]), frame=np.array([1]))
    found, shift, v = nearest_gap(scene, 7.0, 37.0, MERGE_X_FT)
    # the 20 ft gap is too short; in the 60 ft one the ego's front goes to 735 + 7 + 15 = 757 at the earliest
    assert found[0] and shift[0] == pytest.approx(757.0 - 720.0) and v[0] == pytest.approx(4.0)
    assert not nearest_gap(scene, 7.0, 70.0, MERGE_X_FT)[0][0]  # no gap of 70 ft: none (open ends not counted)


def test_a_safe_action_far_from_the_gore_is_unchanged():
    filt = qp_merge_filter_factory()
    filt.reset(1)
    a_bc = np.array([[-0.1, 4.0]])  # within the vehicle limits after the ego's last displacement (-0.1, 4)
    out = filt(scene_of(car(62.0, 400.0, -0.1, 4.0), 3, front=car(54.0, 500.0)), a_bc)
    assert out.status[0] == STATUS_PASSED and np.array_equal(out.action, a_bc)
    assert not out.info["planned"][0] and filt.counts["plan"] == 0


def test_gap_seeking_finds_the_target_lane_cars_in_any_column():
    """The stall test reads the rows of the front and back cars wherever they are in ``nearby`` (the world
    lists vehicles closest first, not by role)."""
    ego = car(62.0, 700.0)
    front, back = car(51.5, 712.0), car(51.5, 692.0)
    leader, follower = car(62.0, 760.0), car(62.0, 640.0)
    a_bc = np.array([[-0.3, 4.0]])
    targets = []
    for order in ((front, back, leader, follower), (leader, follower, front, back)):
        nearby = VehicleBatch.stack(list(order), 1)
        idx = {id(v): j for j, v in enumerate(order)}
        scene = Scene(ego=ego, nearby=nearby, track=np.arange(4)[None, :],
                      front_index=np.array([idx[id(front)]]), back_index=np.array([idx[id(back)]]),
                      leader_index=np.array([idx[id(leader)]]), follower_index=np.array([idx[id(follower)]]),
                      lane=np.array([6]), frame=np.array([3]))
        filt = QPSafetyFilter(QPFilterConfig(limits=None))
        filt.reset(1)
        targets.append(int(filt(scene, a_bc).info["seek_target"][0]))
    assert targets[0] > 0 and targets[1] == targets[0]


def test_the_merge_filter_is_registered_and_its_plan_validated():
    flt = make_filter("qp-merge")
    assert flt.config.plan == MERGE_PLAN and flt.config.seek_hold == 0
    assert qp_merge_filter_factory(QPFilterConfig(seek_hold=ASSIST_HOLD)).config.seek_hold == ASSIST_HOLD
    assert make_filter("qp").config.plan is None and make_filter("qp-assist").config.plan is None
    custom = MergePlan(gain=3.0)
    assert qp_merge_filter_factory(QPFilterConfig(plan=custom)).config.plan == custom
    with pytest.raises(ModelError, match=r"MergePlan.gain must be > 0"):
        MergePlan(gain=0.0)
    with pytest.raises(ModelError, match=r"MergePlan.reserve must be >= 0 frames"):
        MergePlan(reserve=-1.0)
    with pytest.raises(ModelError, match=r"MergePlan.target_x must be a finite number"):
        MergePlan(target_x=float("nan"))
    with pytest.raises(ModelError, match=r"QPFilterConfig.plan must be a MergePlan or None"):
        QPFilterConfig(plan={"gain": 2.0})


def _crawling_lane_scene(x, y, vx, vy, fronts, v_lane, t) -> Scene:
    """The ego (x, y, vx, vy) on the ramp beside target-lane cars (15 ft long, at x 52.7 ft) whose fronts are
    ``fronts`` (ft), all moving at ``v_lane`` ft/frame; the scene's 8 nearest of them, front and back cars
    the nearest ahead of and behind the ego's front."""
    ahead, behind = np.flatnonzero(fronts > y), np.flatnonzero(fronts <= y)
    fi = ahead[np.argmin(fronts[ahead])] if ahead.size else -1
    bi = behind[np.argmax(fronts[behind])] if behind.size else -1
    near = np.argsort(np.abs(fronts - y))[:8]
    col = {j: k for k, j in enumerate(near)}
    return Scene(ego=car(x, y, vx, vy), nearby=VehicleBatch.stack([car(52.7, fronts[j], 0.0, v_lane) for j in near], 1),
                 track=near[None, :], front_index=np.array([col.get(fi, -1)]), back_index=np.array([col.get(bi, -1)]),
                 leader_index=np.array([-1]), follower_index=np.array([-1]), lane=np.array([6]), frame=np.array([t]))


def test_an_ego_passing_a_crawling_lane_matches_its_speed_and_merges():
    """docs/qp_filter.md 9b, "The failures at the gore, traced": BC drives at 5 ft/frame beside a target lane
    crawling at 1 ft/frame (23 ft gaps past the gore, one 63 ft gap). The plan's lateral reference is refused by the
    time-to-collision check (the ego closes in on the cars it passes), so before the fix the reference
    stayed BC's and the ego drove past the lane into the gore; now it brakes to the lane's speed (within
    the seeking comfort limits), and merges into the gap, every step certified and d_safe kept. Run with
    the parameters it was traced with (the earlier defaults: gain 3, reserve 40 frames, lateral rate 0.75;
    d_safe 4, gamma 0.05, seek margin 3): the plan selected since (gain 1.5, reserve 20) matches
    the lane's speed too, but reaches the gore here (docs/qp_filter.md, section 12)."""
    traced = QPFilterConfig(d_safe=4.0, gamma=0.05, seek_margin=3.0,
                            plan=MergePlan(gain=3.0, reserve=40.0, lateral_rate=0.75))
    filt = qp_merge_filter_factory(traced)
    filt.reset(1)
    fronts = 700.0 + 38.0 * np.arange(25)
    fronts = np.where(fronts < 900.0, fronts, fronts + 40.0)
    x, y, vx, vy, v_lane = 64.5, 800.0, -0.02, 5.0, 1.0
    merged, dmin, matched = False, np.inf, 0
    for t in range(600):
        if x < MERGE_X_FT or y >= GORE_Y_FT:
            merged = x < MERGE_X_FT
            break
        out = filt(_crawling_lane_scene(x, y, vx, vy, fronts, v_lane, t), np.array([[-0.02, 5.0]]))
        assert out.info["max_violation"][0] <= ACCEPT_TOL
        matched += int(out.info["seek_target"][0] == SEEK_TARGETS.index("match_speed"))
        vx, vy = out.action[0]
        x, y, fronts = x + vx, y + vy, fronts + v_lane
        dmin = min(dmin, min(float(box_distance(car(x, y), car(52.7, c))[0]) for c in fronts))
    assert merged and y < GORE_Y_FT and matched > 0
    assert dmin >= filt.config.d_safe - 1e-6


def test_nearest_gap_ignores_lane_4_cars():
    """A lane-4 car (x 40.7 ft, left of lane 5's left line) beside a lane-5 gap does not split it."""
    ego = car(62.0, 720.0)
    cars = [car(52.7, 700.0), car(52.7, 810.0), car(40.7, 740.0)]
    scene = Scene(ego=ego, nearby=VehicleBatch.stack(cars, 1), track=np.arange(3)[None, :],
                  front_index=np.array([1]), back_index=np.array([0]), leader_index=np.array([-1]),
                  follower_index=np.array([-1]), lane=np.array([6]), frame=np.array([1]))
    found, shift, _ = nearest_gap(scene, 7.0, 37.0, MERGE_X_FT)
    # the 95 ft lane-5 gap 700-795: the ego's front goes to 700 + 7 + 15 = 722 (with the lane-4 car: 762)
    assert found[0] and shift[0] == pytest.approx(722.0 - 720.0)
