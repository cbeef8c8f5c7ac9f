"""The casadi predictive safety filter: verified plans, pass-through, fallbacks, bad input."""

from __future__ import annotations

import numpy as np
import pytest

import safeopt.merge.filters.predictive as pred
from safeopt.errors import ModelError
from safeopt.merge.filters.predictive import (
    PredictiveFilterConfig,
    PredictiveSafetyFilter,
    plan_distances,
    predictive_filter_factory,
)
from safeopt.merge.filters.qp import QPFilterConfig, QPSafetyFilter
from safeopt.merge.geometry import box_distance
from safeopt.merge.scene import STATUS_CORRECTED, STATUS_FALLBACK, STATUS_PASSED, SafetyFilter, VehicleBatch
from tests.merge.filters.qp.test_filter import make_scene

NONE = (0.0, 0.0, 0.0, False)
BASE = {"x": 62.0, "y": 700.0, "vy": 4.0, "lane": 6, "a_bc": (-0.3, 4.5), "zero_gap": False,
        "front": (-11.0, 10.0, 0.0, True), "back": (-11.0, -30.0, 1.0, True), "leader": (0.0, 30.0, -0.5, True)}
FREE = dict(BASE, front=NONE, back=NONE, leader=NONE)
SAFE = dict(BASE, a_bc=(-0.1, 4.0))
CLOSE_LEADER = dict(BASE, leader=(0.0, 19.5, -1.0, True))  # 4.5 ft gap, closing at 1 ft/frame


@pytest.fixture(scope="module")
def run():
    scene, a_bc = make_scene([BASE, SAFE, CLOSE_LEADER, FREE])
    filt = PredictiveSafetyFilter()
    filt.reset(scene.n)
    return scene, a_bc, filt, filt(scene, a_bc)


def test_plans_are_verified_and_safe_actions_pass(run):
    scene, a_bc, filt, out = run
    mode = out.info["mode"]
    assert mode.tolist() == [pred.MODE_PLANNED, pred.MODE_PASSED, pred.MODE_PLANNED, pred.MODE_PASSED]
    assert out.status.tolist() == [STATUS_CORRECTED, STATUS_PASSED, STATUS_CORRECTED, STATUS_PASSED]
    assert np.array_equal(out.action[[1, 3]], a_bc[[1, 3]])
    # the applied first actions: within the bounds, and the next frame at >= d_safe from every
    # vehicle's constant-velocity prediction (the geometry module's own distance)
    cfg = filt.config
    assert np.all(out.action[:, 0] >= cfg.ax_bounds[0]) and np.all(out.action[:, 0] <= cfg.ax_bounds[1])
    e = scene.ego
    moved = VehicleBatch(x=e.x + out.action[:, 0], y=e.y + out.action[:, 1], vx=e.vx, vy=e.vy, length=e.length,
                         width=e.width, present=e.present)
    for name in ("front", "back", "leader"):
        o = getattr(scene, name)
        nxt = VehicleBatch(x=o.x + o.vx, y=o.y + o.vy, vx=o.vx, vy=o.vy, length=o.length, width=o.width,
                           present=o.present)
        assert np.all(box_distance(moved, nxt) >= cfg.d_safe - cfg.verify_tol)
    assert np.all(out.info["min_plan_distance"][[0, 1, 2]] >= cfg.d_safe - cfg.verify_tol)
    # the close leader forces braking
    assert out.action[2, 1] < a_bc[2, 1]
    assert filt.counts["planned"] == 2 and filt.counts["nlp_calls"] >= 1


def test_plan_distances_match_the_geometry_module():
    scene, a_bc = make_scene([BASE, CLOSE_LEADER])
    N = 4
    V = np.repeat(a_bc[:, None, :], N, axis=1)
    d = plan_distances(np.stack([scene.ego.x, scene.ego.y], axis=1), V, pred._boxes(scene, N))
    e = scene.ego
    for k in range(1, N + 1):
        moved = VehicleBatch(x=e.x + k * a_bc[:, 0], y=e.y + k * a_bc[:, 1], vx=e.vx, vy=e.vy, length=e.length,
                             width=e.width, present=e.present)
        for r, name in enumerate(("front", "back", "leader")):
            o = getattr(scene, name)
            at = VehicleBatch(x=o.x + k * o.vx, y=o.y + k * o.vy, vx=o.vx, vy=o.vy, length=o.length,
                              width=o.width, present=o.present)
            assert np.allclose(d[:, r, k - 1], box_distance(moved, at), atol=1e-9)


def test_unverified_plans_fall_back_to_the_qp_filter(monkeypatch):
    scene, a_bc = make_scene([BASE, CLOSE_LEADER])

    def bad_solve(self, a, p0, boxes, dreq, V0):
        return np.full((a.shape[0], self.N, 2), 50.0), "Solve_Succeeded"  # a lie: out of bounds, unsafe

    monkeypatch.setattr(pred._StackedNLP, "solve", bad_solve)
    filt = PredictiveSafetyFilter()
    filt.reset(scene.n)
    out = filt(scene, a_bc)
    qp = QPSafetyFilter(filt.config.fallback)
    qp.reset(scene.n)
    ref = qp(scene, a_bc)
    assert out.info["mode"].tolist() == [pred.MODE_QP, pred.MODE_QP]
    assert np.all(out.status == STATUS_FALLBACK)
    assert np.array_equal(out.action, ref.action)
    assert filt.counts["qp"] == 2


def test_shifted_plan_is_the_first_fallback(monkeypatch):
    scene, a_bc = make_scene([CLOSE_LEADER])
    filt = PredictiveSafetyFilter()
    filt.reset(1)
    first = filt(scene, a_bc)
    assert first.info["mode"][0] == pred.MODE_PLANNED
    # the same scene one frame later, everything moved as planned/predicted; IPOPT now "fails"
    e = scene.ego
    a1 = first.action
    moved = VehicleBatch(x=e.x + a1[:, 0], y=e.y + a1[:, 1], vx=a1[:, 0], vy=a1[:, 1], length=e.length,
                         width=e.width, present=e.present)
    step = {name: VehicleBatch(x=o.x + o.vx, y=o.y + o.vy, vx=o.vx, vy=o.vy, length=o.length, width=o.width,
                               present=o.present)
            for name, o in ((nm, getattr(scene, nm)) for nm in ("front", "back", "leader"))}
    from safeopt.merge.scene import Scene

    scene2 = Scene.from_roles(ego=moved, **step, lane=scene.lane, frame=scene.frame + 1)
    monkeypatch.setattr(pred._StackedNLP, "solve",
                        lambda self, a, p0, boxes, dreq, V0: (np.full((a.shape[0], self.N, 2), np.nan), "Error"))
    out = filt(scene2, a_bc)
    assert out.info["mode"][0] == pred.MODE_SHIFTED and out.status[0] == STATUS_FALLBACK


def test_bad_input_and_config():
    scene, a_bc = make_scene([BASE])
    filt = predictive_filter_factory()
    assert isinstance(filt, SafetyFilter) and filt.name == "BC + predictive filter"
    with pytest.raises(ModelError, match="a_bc contains NaN"):
        filt(scene, np.array([[np.nan, 1.0]]))
    with pytest.raises(ModelError, match="horizon must be a positive integer"):
        PredictiveFilterConfig(horizon=0)
    with pytest.raises(ModelError, match="d_safe must be positive"):
        PredictiveFilterConfig(d_safe=-1.0)
    with pytest.raises(ModelError, match="u_y must be finite"):
        PredictiveFilterConfig(u_y=(0.1, -0.1))
    with pytest.raises(ModelError, match="recovery and verify_tol must be positive"):
        PredictiveFilterConfig(recovery=0.0)


def test_stacked_blocks_agree_with_one_nlp_per_merge(run):
    scene, a_bc, _, out1 = run
    filt = PredictiveSafetyFilter(PredictiveFilterConfig(block=4))  # the two planned merges share a padded block
    filt.reset(scene.n)
    out4 = filt(scene, a_bc)
    assert out4.info["mode"].tolist() == out1.info["mode"].tolist()
    assert filt.counts["nlp_calls"] == 1
    assert np.abs(out4.action - out1.action).max() <= 1e-4


def test_barrier_envelope_option():
    scene, a_bc = make_scene([SAFE])
    assert PredictiveSafetyFilter()(scene, a_bc).info["mode"][0] == pred.MODE_PASSED  # default: distance only
    gamma = 1.0 / 16.0
    filt = PredictiveSafetyFilter(PredictiveFilterConfig(gamma=gamma))
    filt.reset(1)
    out = filt(scene, a_bc)
    assert out.info["mode"][0] == pred.MODE_PLANNED
    # the first frame keeps every vehicle beyond d + (1 - gamma)(D - d), D its current distance
    e, a = scene.ego, out.action
    moved = VehicleBatch(x=e.x + a[:, 0], y=e.y + a[:, 1], vx=e.vx, vy=e.vy, length=e.length, width=e.width,
                         present=e.present)
    d = filt.config.d_safe
    for name in ("front", "back", "leader"):
        o = getattr(scene, name)
        nxt = VehicleBatch(x=o.x + o.vx, y=o.y + o.vy, vx=o.vx, vy=o.vy, length=o.length, width=o.width,
                           present=o.present)
        D = box_distance(e, o)
        assert np.all(box_distance(moved, nxt) >= d + (1 - gamma) * (D - d) - 1e-6)
    with pytest.raises(ModelError, match=r"gamma must lie in \(0, 1\]"):
        PredictiveFilterConfig(gamma=0.0)


def test_vehicles_in_scene_others_are_planned_around():
    from safeopt.merge.scene import Scene

    scene, a_bc = make_scene([FREE])
    # one more car 6 ft ahead of the ego's front, standing still: a_bc (4.5 ft/frame) drives into it
    car = VehicleBatch(x=[62.0], y=[721.0], vx=[0.0], vy=[0.0], length=[15.0], width=[6.0], present=[True])
    extra = Scene.from_roles(ego=scene.ego, front=scene.front, back=scene.back, leader=scene.leader, lane=scene.lane,
                             frame=scene.frame, others=(car,))
    # stopping 2 ft short of a standing car from 4 ft/frame is beyond the vehicle limits: the QP fallback here
    # is the one without them (tests/merge/filters/qp/test_limits.py tests the QP filter with them)
    filt = PredictiveSafetyFilter(PredictiveFilterConfig(fallback=QPFilterConfig(limits=None)))
    filt.reset(1)
    out = filt(extra, a_bc)
    assert out.info["mode"][0] != pred.MODE_PASSED and out.action[0, 1] < a_bc[0, 1]
    e = scene.ego
    moved = VehicleBatch(x=e.x + out.action[:, 0], y=e.y + out.action[:, 1], vx=e.vx, vy=e.vy, length=e.length,
                         width=e.width, present=e.present)
    assert box_distance(moved, car)[0] >= filt.config.d_safe - filt.config.verify_tol
    plain = PredictiveSafetyFilter()
    plain.reset(1)
    assert plain(scene, a_bc).info["mode"][0] == pred.MODE_PASSED  # without it a_bc is kept
