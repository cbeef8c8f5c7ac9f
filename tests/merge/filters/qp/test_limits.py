"""The QP filter under the vehicle limits: every action admissible, the fallback within the limits."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeopt.errors import ModelError
from safeopt.merge.filters.qp import (
    MODE_CORRECTED,
    MODE_EMERGENCY,
    MODE_PASSED,
    MODE_SOFT,
    QPFilterConfig,
    QPSafetyFilter,
    build_constraints,
)
from safeopt.merge.geometry import box_distance
from safeopt.merge.scene import Scene, VehicleBatch
from safeopt.merge.world.limits import G_FT_S2, VehicleLimits, admissible_step, limit_violations, step_bounds
from safeopt.solvers.qp2 import ACCEPT_TOL

LIMITS = VehicleLimits()


def vb(x, y, vx=0.0, vy=0.0, present=True, length=15.0, width=6.0):
    arrs = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, float)) for v in (x, y, vx, vy, length, width)))
    n = arrs[0].shape[0]
    return VehicleBatch(*arrs, present=np.broadcast_to(np.asarray(present, bool), (n,)).copy())


def scene_of(ego, front, back=None, leader=None, lane=6):
    n = ego.n
    absent = VehicleBatch.absent(n)
    return Scene.from_roles(ego=ego, front=front, back=back or absent, leader=leader or absent,
                            lane=np.full(n, lane), frame=np.full(n, 10))


def prev_of(scene):
    return np.stack([scene.ego.vx, scene.ego.vy], axis=1)


def test_a_sudden_stop_ahead_is_met_by_the_braking_limit_not_by_a_13_g_stop():
    # the ego at 5.51 ft/frame in lane 5, its leader stopped 6 ft ahead: no admissible action keeps 4 ft
    ego = vb([56.0], [500.0], vy=5.51)
    front = vb([56.0], [500.0 + 6.0 + 15.0], vy=0.0)
    scene = scene_of(ego, front, lane=5)
    a_bc = np.array([[0.0, 5.51]])
    out = QPSafetyFilter()(scene, a_bc)
    assert out.info["mode"][0] == MODE_SOFT  # the hard QP is infeasible under the limits
    assert out.action[0, 1] == pytest.approx(5.51 - LIMITS.brake * 0.01)  # full braking, 0.774 g
    assert not admissible_step(prev_of(scene), out.action, LIMITS)[1][0]
    # without the limits the same QP stops the car at once
    free = QPSafetyFilter(QPFilterConfig(limits=None))(scene, a_bc)
    assert (5.51 - free.action[0, 1]) / 0.01 / G_FT_S2 > 3.0


def test_a_safe_admissible_action_is_never_changed():
    ego = vb([70.0, 70.0], [500.0, 500.0], vx=[-0.2, 0.0], vy=[4.0, 4.0])
    far = vb([56.0, 56.0], [700.0, 700.0], vy=4.0)
    scene = scene_of(ego, far, lane=7)
    a_bc = np.array([[-0.25, 4.05], [0.1, 3.9]])
    out = QPSafetyFilter()(scene, a_bc)
    np.testing.assert_array_equal(out.action, a_bc)
    assert np.all(out.info["mode"] == MODE_PASSED)


def test_an_inadmissible_safe_action_is_moved_to_the_nearest_admissible_one():
    ego = vb([70.0], [500.0], vx=0.0, vy=4.0)
    scene = scene_of(ego, vb([56.0], [900.0], vy=4.0), lane=7)
    a_bc = np.array([[-0.9, 6.0]])  # 9 ft/s lateral from rest, 2 ft/frame^2 = 6 g of acceleration
    out = QPSafetyFilter()(scene, a_bc)
    expect = admissible_step(prev_of(scene), a_bc, LIMITS)[0]
    np.testing.assert_allclose(out.action, expect, atol=1e-12)
    assert out.info["mode"][0] == MODE_CORRECTED


def test_the_gap_rule_stops_lateral_progress_as_fast_as_the_limits_allow():
    # moving left at 0.5 ft/frame next to the lane line, the target-lane gap too short: a_x = 0 is out of
    # reach in one frame (0.16 ft/frame^2), so the hard rows ask for the largest lateral deceleration
    ego = vb([61.5], [600.0], vx=-0.5, vy=4.0)
    front = vb([54.0], [600.0 + 30.0], vy=4.0)
    back = vb([54.0], [600.0 - 20.0], vy=4.0)
    scene = scene_of(ego, front, back=back, lane=6)
    a_bc = np.array([[-0.5, 4.0]])
    cons = build_constraints(scene, a_bc, QPFilterConfig(), None)
    assert cons.gap_active[0]
    out = QPSafetyFilter()(scene, a_bc)
    lo, hi = step_bounds(prev_of(scene), LIMITS)
    assert out.action[0, 0] == pytest.approx(hi[0, 0]) and hi[0, 0] < 0.0
    assert out.info["mode"][0] != MODE_EMERGENCY


def test_limits_must_be_vehicle_limits():
    with pytest.raises(ModelError, match="QPFilterConfig.limits must be a VehicleLimits or None"):
        QPFilterConfig(limits={"brake": 25.0})


offset = st.tuples(st.floats(-20.0, 20.0), st.floats(-60.0, 60.0), st.floats(-2.0, 2.0), st.booleans())
state = st.fixed_dictionaries({
    "x": st.floats(52.0, 75.0), "y": st.floats(200.0, 1300.0),
    "vx": st.floats(-1.2, 0.6), "vy": st.floats(0.0, 9.0),
    "lane": st.sampled_from([5, 6, 7]), "front": offset, "back": offset, "leader": offset,
    "a_bc": st.tuples(st.floats(-1.5, 1.0), st.floats(-1.0, 11.0)),
})


def random_scene(states):
    col = lambda k: np.array([s[k] for s in states], float)  # noqa: E731
    ego = vb(col("x"), col("y"), vx=col("vx"), vy=col("vy"))
    cars = {}
    for name in ("front", "back", "leader"):
        off = np.array([s[name][:3] for s in states], float)
        cars[name] = vb(ego.x + off[:, 0], ego.y + off[:, 1], vy=ego.vy + off[:, 2],
                        present=[s[name][3] for s in states])
    scene = Scene.from_roles(ego=ego, **cars, lane=np.array([s["lane"] for s in states]),
                             frame=np.arange(len(states)) + 1)
    return scene, np.array([s["a_bc"] for s in states], float)


@settings(max_examples=150, deadline=None)
@given(st.lists(state, min_size=1, max_size=8), st.booleans())
def test_every_action_is_within_the_limits_and_certified(states, assist):
    scene, a_bc = random_scene(states)
    cfg = QPFilterConfig(seek_hold=40) if assist else QPFilterConfig()
    out = QPSafetyFilter(cfg)(scene, a_bc)
    prev = prev_of(scene)
    fixed, sat = admissible_step(prev, out.action, LIMITS)
    assert not sat.any()  # the simulator's saturation is a no-op on the filter's actions
    ok_prev = (np.abs(prev[:, 0]) <= LIMITS.per_frame()["lateral_speed"]) & (prev[:, 1] <= 9.5)
    viol = limit_violations(prev, out.action, LIMITS)
    assert not any(v[ok_prev].any() for v in viol.values())
    certified = out.info["mode"] != MODE_EMERGENCY
    assert np.all(out.info["max_violation"][certified] <= ACCEPT_TOL)
    # where the QP proper kept its rows, the next distance keeps the bound of its distance rows
    exact = (out.info["mode"] == MODE_PASSED) | (out.info["mode"] == MODE_CORRECTED)
    margins = out.info["margins"]
    assert np.all(margins[exact] >= out.info["required"][exact] - 1e-6)


def test_the_limits_follow_the_config():
    soft = VehicleLimits(brake=0.3 * G_FT_S2)
    ego = vb([56.0], [500.0], vy=5.51)
    scene = scene_of(ego, vb([56.0], [521.0], vy=0.0), lane=5)
    out = QPSafetyFilter(replace(QPFilterConfig(), limits=soft))(scene, np.array([[0.0, 5.51]]))
    assert out.action[0, 1] == pytest.approx(5.51 - soft.brake * 0.01)
    assert box_distance(vb(56.0, 500.0 + out.action[0, 1]), vb(56.0, 521.0))[0] < 4.0  # no admissible escape


@pytest.mark.parametrize("robust", [True, False])
def test_the_distance_rows_hold_when_the_others_brake_or_accelerate_at_their_limits(robust):
    # merge 0: its front car (4 ft/frame, 4.3 ft ahead) brakes at the limit; merge 1: its back car
    # (4.3 ft behind) accelerates at the limit; BC keeps the ego's (and the others') 4 ft/frame
    ego = vb([56.0, 56.0], [500.0, 500.0], vy=4.0)
    front = vb([56.0, 56.0], [500.0 + 4.3 + 15.0, 900.0], vy=4.0, present=[True, False])
    back = vb([56.0, 56.0], [0.0, 500.0 - 15.0 - 4.3], vy=4.0, present=[False, True])
    scene = scene_of(ego, front, back=back, lane=5)
    a_bc = np.array([[0.0, 4.0], [0.0, 4.0]])
    cfg = QPFilterConfig(robust_others=robust)
    out = QPSafetyFilter(cfg)(scene, a_bc)
    cons = build_constraints(scene, a_bc, cfg)
    dt2 = LIMITS.frame_s ** 2
    ego_next = vb([56.0, 56.0], 500.0 + out.action[:, 1])
    front_next = vb(56.0, 500.0 + 4.3 + 15.0 + 4.0 - LIMITS.brake * dt2)  # braking at the limit
    back_next = vb(56.0, 500.0 - 15.0 - 4.3 + 4.0 + LIMITS.accel * dt2)  # accelerating at the limit
    worst = np.array([box_distance(ego_next.take([0]), front_next)[0],
                      box_distance(ego_next.take([1]), back_next)[0]])
    required = np.array([cons.required[0, 0], cons.required[1, 1]])
    if robust:  # the guarantee: the distance at the next frame is at least the required one
        assert np.all(worst >= required - 1e-6) and np.all(worst >= cfg.d_safe)
    else:  # the constant-velocity rows leave both short of it
        assert np.all(out.action == a_bc) and np.all(worst < required - 0.05)


def test_robust_others_must_be_a_bool():
    with pytest.raises(ModelError, match="robust_others"):
        QPFilterConfig(robust_others="yes")


@pytest.mark.parametrize("rate, moved", [((0.0, 1.0), False), (0.0, False), (1.0, True)])
def test_the_robust_rate_sets_how_far_beside_a_car_the_ego_is_held(rate, moved):
    # a target-lane car beside the ego at its speed, 5 ft of lateral clearance, BC keeping both: the worst
    # case (the car accelerating laterally at its limit) keeps more than d_safe = 4 ft, so the default
    # (no lateral robust rate) leaves a_bc alone; a robust rate on the lateral axis as well holds the ego
    # d_safe + margin / gamma = 7.2 ft away and pushes it right
    ego = vb([63.0], [500.0], vy=4.0)
    beside = vb([63.0 - 6.0 - 5.0], [505.0], vy=4.0)
    scene = scene_of(ego, beside, lane=6)
    a_bc = np.array([[0.0, 4.0]])
    cfg = QPFilterConfig(robust_rate=rate)
    out = QPSafetyFilter(cfg)(scene, a_bc)
    assert bool(out.modified[0]) == moved
    if moved:
        assert out.action[0, 0] > 0.0  # away from the car
    dt2 = LIMITS.frame_s ** 2
    worst = vb([63.0 - 6.0 - 5.0 + LIMITS.lateral_accel * dt2], [509.0])
    assert box_distance(vb([63.0 + out.action[0, 0]], [500.0 + out.action[0, 1]]), worst)[0] >= cfg.d_safe


def test_the_default_robust_rate_keeps_the_whole_rate_behind_a_braking_car():
    cons = build_constraints(scene_of(vb([56.0], [500.0], vy=4.0), vb([56.0], [500.0 + 9.0 + 15.0], vy=4.0), lane=5),
                             np.array([[0.0, 4.0]]), QPFilterConfig())
    # ego behind the car: the longitudinal face's row asks the worst case (the car braking at 0.249 ft/frame^2)
    # for the constant-velocity barrier's whole requirement
    d, gamma = QPFilterConfig().d_safe, QPFilterConfig().gamma
    assert cons.required[0, 0] == pytest.approx(d + (1.0 - gamma) * (9.0 - d))
    assert cons.offset[0, 0] == pytest.approx(9.0 + 4.0 - LIMITS.brake * 0.01)  # for a = 0: the ego stays


@pytest.mark.parametrize("bad", ["yes", True, -0.1, 1.5, (0.0,), (0.0, 2.0), (0.0, 0.5, 1.0)])
def test_robust_rate_must_be_in_the_unit_interval(bad):
    with pytest.raises(ModelError, match="robust_rate"):
        QPFilterConfig(robust_rate=bad)
