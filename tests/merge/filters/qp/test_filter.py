"""The QP safety filter on hypothesis-generated scenes, degenerate geometry and bad input (issue 6, Tests)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeopt.errors import ModelError
from safeopt.merge.filters.qp import (
    ASSIST_HOLD,
    MODE_CORRECTED,
    MODE_EMERGENCY,
    MODE_PASSED,
    MODE_SOFT,
    OTHERS,
    SEEK_TARGETS,
    QPFilterConfig,
    QPSafetyFilter,
    build_constraints,
    qp_assist_filter_factory,
    qp_filter_factory,
    soft_qp,
)
from safeopt.merge.geometry import box_distance
from safeopt.merge.scene import STATUS_CORRECTED, STATUS_FALLBACK, STATUS_PASSED, SafetyFilter, Scene, VehicleBatch
from safeopt.solvers.qp2 import ACCEPT_TOL, qp2_residuals, solve_qp2_batch

CFG = QPFilterConfig()
#: The rows' geometry without the vehicle limits: these scenes give the ego no previous motion, so the
#: limits would bound a_bc near (0, vy); tests/merge/filters/qp/test_limits.py tests the filter with them.
FREE = QPFilterConfig(limits=None)

# one vehicle relative to the ego: (dx, dy, vy_rel, present); includes overlaps (|dx| < 6, |dy| < 15),
# a car exactly beside the ego (dy = 0), and exact contact
offset = st.tuples(
    st.one_of(st.floats(-20.0, 20.0), st.sampled_from([0.0, 6.1, -6.1, 12.0, -12.0])),
    st.one_of(st.floats(-60.0, 60.0), st.sampled_from([0.0, 15.0, -15.0, 19.0, -19.5])),
    st.floats(-2.0, 2.0),
    st.booleans(),
)
merge_state = st.fixed_dictionaries({
    "x": st.floats(52.0, 75.0),
    "y": st.floats(200.0, 1300.0),
    "vy": st.floats(0.0, 8.0),
    "lane": st.sampled_from([5, 6, 7]),
    "front": offset,
    "back": offset,
    "leader": offset,
    "a_bc": st.tuples(st.floats(-1.5, 1.0), st.floats(-1.0, 11.0)),
    "zero_gap": st.booleans(),
})


def make_scene(states: list[dict]) -> tuple[Scene, np.ndarray]:
    n = len(states)
    col = lambda key: np.array([s[key] for s in states], float)  # noqa: E731
    ego = VehicleBatch(x=col("x"), y=col("y"), vx=np.zeros(n), vy=col("vy"), length=np.full(n, 15.0),
                       width=np.full(n, 6.0), present=np.ones(n, bool))
    others = {}
    for name in OTHERS:
        off = np.array([s[name][:3] for s in states], float).reshape(n, 3)
        pres = np.array([s[name][3] for s in states], bool)
        others[name] = VehicleBatch(x=ego.x + off[:, 0], y=ego.y + off[:, 1], vx=np.zeros(n),
                                    vy=ego.vy + off[:, 2], length=np.full(n, 15.0), width=np.full(n, 6.0),
                                    present=pres)
    # zero gap: the back car's front exactly at the front car's rear
    zg = np.array([s["zero_gap"] for s in states]) & others["front"].present & others["back"].present
    b = others["back"]
    others["back"] = VehicleBatch(x=b.x, y=np.where(zg, others["front"].rear, b.y), vx=b.vx, vy=b.vy,
                                  length=b.length, width=b.width, present=b.present)
    scene = Scene.from_roles(ego=ego, **others, lane=np.array([s["lane"] for s in states]), frame=np.arange(n))
    return scene, np.array([s["a_bc"] for s in states], float)


def next_boxes(scene: Scene, a: np.ndarray):
    e = scene.ego
    moved = VehicleBatch(x=e.x + a[:, 0], y=e.y + a[:, 1], vx=e.vx, vy=e.vy, length=e.length,
                         width=e.width, present=e.present)
    pred = {name: VehicleBatch(x=o.x + o.vx, y=o.y + o.vy, vx=o.vx, vy=o.vy, length=o.length, width=o.width,
                               present=o.present)
            for name, o in ((nm, getattr(scene, nm)) for nm in OTHERS)}
    return moved, pred


@settings(max_examples=120, deadline=None)
@given(st.lists(merge_state, min_size=1, max_size=6), st.sampled_from(["face", "tangent"]))
def test_filter_properties(states, halfplane):
    """The minimal filter (the QP around a_bc itself; gap seeking off, see test_gap_seek_properties)."""
    scene, a_bc = make_scene(states)
    cfg = QPFilterConfig(halfplane=halfplane, gap_seek=False)
    filt = QPSafetyFilter(cfg)
    filt.reset(scene.n)
    out = filt(scene, a_bc)
    a, mode, info = out.action, out.info["mode"], out.info
    assert a.shape == (scene.n, 2) and np.all(np.isfinite(a))
    cons = build_constraints(scene, a_bc, cfg)
    # bounds (hard in every mode)
    tol_b = ACCEPT_TOL * np.maximum(1.0, np.abs(cons.lo))
    assert np.all(a >= cons.lo - tol_b) and np.all(a <= cons.hi + ACCEPT_TOL * np.maximum(1.0, np.abs(cons.hi)))
    ok = (mode == MODE_PASSED) | (mode == MODE_CORRECTED)
    # accepted actions: every row to 1e-9 (scaled) and the KKT conditions of the certificate
    W = np.broadcast_to(filt.W, (scene.n, 2, 2))
    mv, stn, co = qp2_residuals(a_bc, cons.G, cons.h, W, a, info["multipliers"])
    assert np.all(mv[ok] <= ACCEPT_TOL) and np.all(stn[ok] <= ACCEPT_TOL) and np.all(co[ok] <= ACCEPT_TOL)
    assert np.all(info["multipliers"] >= 0.0)
    # ... which keep the true closest-point distance to every present vehicle at its predicted position
    moved, pred = next_boxes(scene, a)
    for name in OTHERS:
        d = box_distance(moved, pred[name])
        assert np.all(d[ok] >= CFG.d_safe - 1e-9)
    # a_bc already feasible comes back unchanged
    feasible_bc = np.all(np.einsum("nmd,nd->nm", cons.G, a_bc) <= cons.h, axis=1)
    assert np.all(mode[feasible_bc] == MODE_PASSED)
    assert np.array_equal(a[feasible_bc], a_bc[feasible_bc])
    assert np.all(out.status[mode == MODE_PASSED] == STATUS_PASSED)
    assert np.all(out.status[mode == MODE_CORRECTED] == STATUS_CORRECTED)
    assert np.all(out.status[mode >= MODE_SOFT] == STATUS_FALLBACK)
    assert np.array_equal(out.modified, np.any(a != a_bc, axis=1))
    assert np.allclose(out.correction, np.linalg.norm(a - a_bc, axis=1))
    # no margin smaller after filtering than with a_bc unless the certificate says why:
    # for accepted steps another row is active with a positive multiplier, and the margin still
    # meets its requirement; fallback steps say FALLBACK (and the soft QP reports its slack)
    m_bc, m_a = info["margins_bc"], info["margins"]
    shrunk = np.isfinite(m_bc) & (m_a < m_bc - 1e-9)
    for k, r in zip(*np.nonzero(shrunk)):
        if ok[k]:
            others_active = [j for j in range(8) if j != r and info["multipliers"][k, j] > 0.0]
            assert others_active, (k, r)
            assert m_a[k, r] >= info["required"][k, r] - 1e-9 * max(1.0, abs(info["required"][k, r]))
        else:
            assert out.status[k] == STATUS_FALLBACK
    soft = mode == MODE_SOFT
    assert np.all(info["slack"] >= 0.0)
    assert np.all(info["slack"][~soft] == 0.0)
    # the soft QP relaxes only the distance rows: its action meets them up to the reported slack
    viol = np.einsum("nmd,nd->nm", cons.G[:, :3], a) - cons.h[:, :3]
    assert np.all(viol[soft] <= info["slack"][soft] + 1e-6)
    counts = filt.counts
    assert counts["steps"] == scene.n
    assert counts["passed"] + counts["corrected"] + counts["soft"] + counts["emergency"] == scene.n


@settings(max_examples=60, deadline=None)
@given(st.lists(merge_state, min_size=1, max_size=6), st.sampled_from(["face", "tangent"]))
def test_gap_seek_properties(states, halfplane):
    """The default filter: where a merge stalls the QP is solved around a modified reference; its
    certificate is checked against THAT QP, and every other property of the minimal filter holds."""
    scene, a_bc = make_scene(states)
    cfg = QPFilterConfig(halfplane=halfplane)
    filt = QPSafetyFilter(cfg)
    filt.reset(scene.n)
    out = filt(scene, a_bc)
    a, mode, info = out.action, out.info["mode"], out.info
    ref, target = info["reference"], info["seek_target"]
    assert np.all(np.isfinite(a)) and ref.shape == (scene.n, 2)
    seek = target > 0
    assert np.array_equal(ref[~seek], a_bc[~seek])
    # a_x of the reference: BC's, or the lateral reference min(a_bc_x, -seek_lateral) (never less left)
    lateral = np.minimum(a_bc[seek, 0], -cfg.seek_lateral)
    assert np.all((ref[seek, 0] == a_bc[seek, 0]) | (ref[seek, 0] == lateral))
    assert not np.any(target == SEEK_TARGETS.index("lateral_hold"))  # a first call has no stall to hold
    assert np.all(a_bc[seek, 0] < 0.0) and np.all(scene.lane[seek] != 5)
    assert filt.counts["seek"] == seek.sum()
    cons_bc = build_constraints(scene, a_bc, cfg)
    feasible_bc = np.all(np.einsum("nmd,nd->nm", cons_bc.G, a_bc) <= cons_bc.h, axis=1)
    assert not np.any(seek & feasible_bc)  # a safe a_bc is never changed
    assert np.all(mode[feasible_bc] == MODE_PASSED) and np.array_equal(a[feasible_bc], a_bc[feasible_bc])
    cons = build_constraints(scene, ref, cfg)
    ok = (mode == MODE_PASSED) | (mode == MODE_CORRECTED)
    W = np.broadcast_to(filt.W, (scene.n, 2, 2))
    mv, stn, co = qp2_residuals(ref, cons.G, cons.h, W, a, info["multipliers"])
    assert np.all(mv[ok] <= ACCEPT_TOL) and np.all(stn[ok] <= ACCEPT_TOL) and np.all(co[ok] <= ACCEPT_TOL)
    moved, pred = next_boxes(scene, a)
    for name in OTHERS:
        assert np.all(box_distance(moved, pred[name])[ok] >= CFG.d_safe - 1e-9)
    # the reference's change of a_y stays within the comfort limits it was given
    dv = ref[seek, 1] - scene.ego.vy[seek]
    clipped = (ref[seek, 1] <= cfg.ay_bounds[0]) | (ref[seek, 1] >= cfg.ay_bounds[1])
    assert np.all(((dv >= -cfg.seek_decel - 1e-12) & (dv <= cfg.seek_accel + 1e-12)) | clipped)
    assert np.all(out.status[mode >= MODE_SOFT] == STATUS_FALLBACK)


def test_a_merge_blocked_by_a_short_gap_seeks_the_nearest_gap():
    # the ego at the lane line, beside a 20 ft gap between two cars: BC pushes left at its own speed
    base = {"x": 62.0, "y": 700.0, "vy": 4.0, "lane": 6, "a_bc": (-0.3, 4.0), "zero_gap": False,
            "front": (0.0, 0.0, 0.0, False), "back": (0.0, 0.0, 0.0, False), "leader": (0.0, 0.0, 0.0, False)}
    st_ = dict(base, front=(-10.5, 12.0, 0.0, True), back=(-10.5, -8.0, 0.0, True))
    scene, a_bc = make_scene([st_])
    minimal = QPSafetyFilter(QPFilterConfig(gap_seek=False))
    minimal.reset(1)
    m_out = minimal(scene, a_bc)
    assert m_out.action[0, 0] >= 0.0 and m_out.action[0, 1] == pytest.approx(4.0)  # stalls at BC's speed
    seek = QPSafetyFilter()
    seek.reset(1)
    out = seek(scene, a_bc)
    assert out.info["seek_target"][0] > 0 and out.action[0, 0] >= 0.0
    assert out.action[0, 1] != pytest.approx(4.0)  # moves towards a gap, within the comfort limits
    assert abs(out.action[0, 1] - 4.0) <= max(QPFilterConfig().seek_accel, QPFilterConfig().seek_decel) + 1e-12


NO_CAR = (0.0, 0.0, 0.0, False)
HOLD = SEEK_TARGETS.index("lateral_hold")


def _at_frame(scene: Scene, frame: int) -> Scene:
    return dataclasses.replace(scene, frame=np.full(scene.n, frame))


def test_lateral_hold_after_a_stall_and_only_then():
    """After a stalled step the merge keeps the lateral reference (-seek_lateral, a_bc_y) for seek_hold
    frames; a merge that never stalled passes the same safe a_bc unchanged."""
    base = {"x": 62.0, "y": 700.0, "vy": 4.0, "lane": 6, "a_bc": (-0.3, 4.0), "zero_gap": False,
            "front": NO_CAR, "back": NO_CAR, "leader": NO_CAR}
    stall, _ = make_scene([dict(base, front=(-10.5, 12.0, 0.0, True), back=(-10.5, -8.0, 0.0, True))])
    free, _ = make_scene([base])
    slow = np.array([[-0.1, 4.0]])  # safe, but BC's lateral rate is slow
    cfg = qp_assist_filter_factory(FREE).config
    assert QPFilterConfig().seek_hold == 0  # the default filter never changes a safe a_bc

    def run(filt, steps):
        filt.reset(1)
        return [filt(_at_frame(sc, t), a) for t, (sc, a) in steps]

    held = QPSafetyFilter(cfg)
    s0, s1, s_end, s_after = run(held, [(0, (stall, np.array([[-0.3, 4.0]]))), (1, (free, slow)),
                                        (cfg.seek_hold, (free, slow)), (cfg.seek_hold + 1, (free, slow))])
    assert s0.info["seek_target"][0] not in (0, HOLD)
    for out in (s1, s_end):  # within seek_hold frames of the stall: the certified optimum around the hold
        assert out.info["seek_target"][0] == HOLD and out.status[0] == STATUS_CORRECTED
        assert np.array_equal(out.info["reference"][0], [-cfg.seek_lateral, 4.0])
        assert out.action[0] == pytest.approx([-cfg.seek_lateral, 4.0]) and out.info["max_violation"][0] <= ACCEPT_TOL
    assert s_after.status[0] == STATUS_PASSED and np.array_equal(s_after.action, slow)  # the hold has expired
    assert held.counts["hold"] == 2
    never = QPSafetyFilter(cfg)  # the same safe steps without the stall before them: unchanged
    for out in run(never, [(1, (free, slow)), (2, (free, slow))]):
        assert out.status[0] == STATUS_PASSED and np.array_equal(out.action, slow)
    off = QPSafetyFilter(QPFilterConfig(seek_hold=0, limits=None))
    assert run(off, [(0, (stall, np.array([[-0.3, 4.0]]))), (1, (free, slow))])[1].status[0] == STATUS_PASSED
    # BC already faster laterally than the hold, or a new episode (frame 0): nothing to hold
    fast = np.array([[-0.5, 4.0]])
    assert run(QPSafetyFilter(cfg), [(0, (stall, np.array([[-0.3, 4.0]]))), (1, (free, fast))])[1].status[0] \
        == STATUS_PASSED
    assert run(QPSafetyFilter(cfg), [(0, (stall, np.array([[-0.3, 4.0]]))), (0, (free, slow))])[1].status[0] \
        == STATUS_PASSED


def test_lateral_hold_is_dropped_where_it_would_shorten_the_time_to_collision():
    # after a stall, a target-lane car 22 ft ahead and 3 ft to the left, 0.8 ft/frame slower: moving left
    # at 0.3 ft/frame meets it after 2.75 s (BC's 0.1 ft/frame: 3.0 s), under seek_ttc = 3 s
    base = {"x": 62.0, "y": 700.0, "vy": 4.0, "lane": 6, "a_bc": (-0.3, 4.0), "zero_gap": False,
            "front": NO_CAR, "back": NO_CAR, "leader": NO_CAR}
    stall, _ = make_scene([dict(base, front=(-10.5, 12.0, 0.0, True), back=(-10.5, -8.0, 0.0, True))])
    ahead, _ = make_scene([dict(base, front=(-9.0, 37.0, -0.8, True))])
    slow = np.array([[-0.1, 4.0]])
    # the others at constant velocity: with robust rows, a car closing at 0.8 ft/frame plus its braking
    # limit (0.25 ft/frame) from 22 ft exceeds the barrier's 0.05 (22 - 4) ft and BC's step is corrected
    for ttc, expect in ((3.0, STATUS_PASSED), (0.0, STATUS_CORRECTED)):
        filt = QPSafetyFilter(QPFilterConfig(seek_ttc=ttc, seek_hold=ASSIST_HOLD, robust_others=False, d_safe=4.0,
                                             gamma=0.05, seek_margin=3.0))  # the parameters it was built with
        filt.reset(1)
        filt(_at_frame(stall, 0), np.array([[-0.3, 4.0]]))
        out = filt(_at_frame(ahead, 1), slow)
        assert out.status[0] == expect
        assert (out.info["seek_target"][0] == HOLD) == (expect == STATUS_CORRECTED)
    # a target-lane car 3 ft/frame slower than the ego: no lateral reference (seek_dv = 2.5 ft/frame)
    crawl, _ = make_scene([dict(base, front=(-9.0, 95.0, -3.0, True))])
    filt = QPSafetyFilter(QPFilterConfig(seek_ttc=0.0, seek_hold=ASSIST_HOLD, d_safe=4.0, gamma=0.05, seek_margin=3.0))
    filt.reset(1)
    filt(_at_frame(stall, 0), np.array([[-0.3, 4.0]]))
    assert filt(_at_frame(crawl, 1), slow).status[0] == STATUS_PASSED


def test_seek_margin_moves_the_target_past_the_boundary():
    base = {"x": 62.0, "y": 700.0, "vy": 4.0, "lane": 6, "a_bc": (-0.3, 4.0), "zero_gap": False,
            "front": (-10.5, 12.0, 0.0, True), "back": (-10.5, -8.0, 0.0, True), "leader": NO_CAR}
    scene, a_bc = make_scene([base])
    shifts = {}
    for margin in (0.0, 3.0):
        filt = QPSafetyFilter(QPFilterConfig(seek_margin=margin))
        filt.reset(1)
        out = filt(scene, a_bc)
        assert out.info["seek_target"][0] > 0
        shifts[margin] = out.info["seek_shift"][0]
    # the chosen shift is 3 ft longer in the same direction
    assert abs(shifts[3.0]) == pytest.approx(abs(shifts[0.0]) + 3.0) and np.sign(shifts[3.0]) == np.sign(shifts[0.0])


def test_vehicles_in_scene_others_get_distance_rows():
    # nothing in the front/back/leader slots; one more car 5 ft ahead in the ego's path, standing still
    base = {"x": 62.0, "y": 700.0, "vy": 4.0, "lane": 6, "a_bc": (0.0, 4.0), "zero_gap": False,
            "front": (0.0, 0.0, 0.0, False), "back": (0.0, 0.0, 0.0, False), "leader": (0.0, 0.0, 0.0, False)}
    scene, a_bc = make_scene([base])
    car = VehicleBatch(x=[62.0], y=[720.0], vx=[0.0], vy=[0.0], length=[15.0], width=[6.0], present=[True])
    extra = Scene.from_roles(ego=scene.ego, front=scene.front, back=scene.back, leader=scene.leader, lane=scene.lane,
                             frame=scene.frame, others=(car,))
    filt = QPSafetyFilter(FREE)  # stopping within 1 ft of a standing car from 4 ft/frame: beyond the limits
    filt.reset(1)
    out = filt(extra, a_bc)
    assert out.info["multipliers"].shape == (1, 9) and out.info["side"].shape == (1, 4)
    assert out.status[0] == STATUS_CORRECTED and out.action[0, 1] < 4.0
    moved = VehicleBatch(x=[62.0 + out.action[0, 0]], y=[700.0 + out.action[0, 1]], vx=[0.0], vy=[0.0],
                         length=[15.0], width=[6.0], present=[True])
    assert box_distance(moved, car)[0] >= CFG.d_safe - 1e-9
    plain = filt(scene, a_bc)  # without it the step passes
    assert plain.status[0] == STATUS_PASSED
    with pytest.raises(ModelError, match=r"from_roles: others\[0\] has shape \(2,\), expected \(1,\)"):
        Scene.from_roles(ego=scene.ego, front=scene.front, back=scene.back, leader=scene.leader, lane=scene.lane,
                         frame=scene.frame, others=(VehicleBatch.absent(2),))
    nan_car = VehicleBatch(x=[np.nan], y=[720.0], vx=[0.0], vy=[0.0], length=[15.0], width=[6.0], present=[True])
    with pytest.raises(ModelError, match=r"scene.nearby\[3\].x contains NaN"):
        filt(Scene.from_roles(ego=scene.ego, front=scene.front, back=scene.back, leader=scene.leader,
                              lane=scene.lane, frame=scene.frame, others=(nan_car,)), a_bc)


def test_degenerate_cases_by_hand():
    base = {"x": 62.0, "y": 700.0, "vy": 4.0, "lane": 6, "a_bc": (-0.3, 4.0), "zero_gap": False,
            "front": (0.0, 0.0, 0.0, False), "back": (0.0, 0.0, 0.0, False), "leader": (0.0, 0.0, 0.0, False)}
    overlapping = dict(base, front=(-2.0, 3.0, 0.0, True))  # boxes overlap: nothing is feasible
    beside = dict(base, front=(-6.5, 0.0, 0.0, True))  # a car right beside, 0.5 ft clear
    zero_gap = dict(base, front=(-6.0, 40.0, 0.0, True), back=(-6.0, -40.0, 0.0, True), zero_gap=True, x=59.5)
    free = dict(base)
    scene, a_bc = make_scene([overlapping, beside, zero_gap, free])
    filt = QPSafetyFilter(FREE)
    out = filt(scene, a_bc)
    mode = out.info["mode"]
    assert mode[0] == MODE_SOFT and out.info["slack"][0].max() > 0.0 and out.info["infeasibility"][0] > 0.0
    assert mode[1] in (MODE_SOFT, MODE_CORRECTED) and out.action[1, 0] >= a_bc[1, 0]  # pushed away, rightwards
    assert mode[2] == MODE_CORRECTED and out.action[2, 0] == 0.0  # gap rule: no lateral progress
    assert out.info["multipliers"][2, 3] > 0.0
    assert mode[3] == MODE_PASSED and np.array_equal(out.action[3], a_bc[3])
    assert filt.counts["soft"] >= 1
    assert filt.calls == 1 and filt.seconds > 0.0 and np.all(out.info["solve_time"] > 0.0)
    filt.reset(scene.n)  # a new run: the counters restart
    assert filt.calls == 0 and filt.seconds == 0.0 and sum(filt.counts.values()) == 0


def test_emergency_action_when_the_soft_qp_cannot_be_certified(monkeypatch):
    import safeopt.merge.filters.qp.filter as qp_filter

    def failing(*args, **kwargs):
        res = orig(*args, **kwargs)
        return qp_filter.SoftQPResult(res.a, res.slack, res.multipliers, res.max_violation, res.stationarity,
                                      res.complementarity, np.zeros_like(res.accepted))

    orig = qp_filter.soft_qp
    monkeypatch.setattr(qp_filter, "soft_qp", failing)
    scene, a_bc = make_scene([{"x": 62.0, "y": 700.0, "vy": 4.0, "lane": 6, "a_bc": (-0.3, 4.0),
                               "zero_gap": False, "front": (-2.0, 3.0, 0.0, True),
                               "back": (0.0, 0.0, 0.0, False), "leader": (0.0, 0.0, 0.0, False)}])
    filt = QPSafetyFilter()
    out = filt(scene, a_bc)
    assert out.info["mode"][0] == MODE_EMERGENCY and out.status[0] == STATUS_FALLBACK
    # lane keeping, and full braking within the vehicle limits (0.25 ft/frame asked, 0.249 allowed)
    brake = min(CFG.emergency_brake, CFG.limits.per_frame()["brake"])
    assert out.action[0, 0] == 0.0 and out.action[0, 1] == pytest.approx(4.0 - brake)
    free = QPSafetyFilter(FREE)(scene, a_bc)
    assert free.action[0, 1] == pytest.approx(4.0 - CFG.emergency_brake)
    assert filt.counts["emergency"] == 1


def test_rate_limits_hold_between_steps():
    cfg = QPFilterConfig(rate_limit=(0.05, 0.1), limits=None)
    state = {"x": 70.0, "y": 500.0, "vy": 4.0, "lane": 7, "a_bc": (-0.8, 6.0), "zero_gap": False,
             "front": (0.0, 0.0, 0.0, False), "back": (0.0, 0.0, 0.0, False), "leader": (0.0, 0.0, 0.0, False)}
    scene, a_bc = make_scene([state])
    filt = QPSafetyFilter(cfg)
    filt.reset(1)
    first = filt(scene, a_bc).action[0]
    assert np.array_equal(first, a_bc[0])  # no previous action on the first frame
    scene2 = Scene.from_roles(ego=scene.ego, front=scene.front, back=scene.back, leader=scene.leader,
                              lane=scene.lane, frame=np.array([1]))
    second = filt(scene2, np.array([[0.2, 3.0]])).action[0]
    assert np.all(np.abs(second - first) <= np.array([0.05, 0.1]) + 1e-12)
    filt.reset(1)
    assert np.array_equal(filt(scene2, np.array([[0.2, 3.0]])).action[0], [0.2, 3.0])


def test_bad_input_raises():
    state = {"x": 62.0, "y": 700.0, "vy": 4.0, "lane": 6, "a_bc": (-0.3, 4.0), "zero_gap": False,
             "front": (-8.0, 30.0, 0.0, True), "back": (0.0, 0.0, 0.0, False), "leader": (0.0, 0.0, 0.0, False)}
    scene, a_bc = make_scene([state])
    filt = QPSafetyFilter(FREE)
    with pytest.raises(ModelError, match="a_bc contains NaN"):
        filt(scene, np.array([[np.nan, 4.0]]))
    with pytest.raises(ModelError, match=r"a_bc must have shape \(n, 2\)"):
        filt(scene, np.zeros((2, 2)))
    f = scene.front
    nan_front = VehicleBatch(x=np.array([np.nan]), y=f.y, vx=f.vx, vy=f.vy, length=f.length, width=f.width,
                             present=f.present)
    with pytest.raises(ModelError, match=r"scene.nearby\[0\].x contains NaN"):
        filt(Scene.from_roles(ego=scene.ego, front=nan_front, back=scene.back, leader=scene.leader, lane=scene.lane,
                              frame=scene.frame), a_bc)
    # an ABSENT vehicle's fields are ignored, NaN or not
    absent = VehicleBatch(x=np.array([np.nan]), y=f.y, vx=f.vx, vy=f.vy, length=f.length, width=f.width,
                          present=np.array([False]))
    out = filt(Scene.from_roles(ego=scene.ego, front=absent, back=scene.back, leader=scene.leader, lane=scene.lane,
                                frame=scene.frame), a_bc)
    assert out.info["mode"][0] == MODE_PASSED
    neg = VehicleBatch(x=f.x, y=f.y, vx=f.vx, vy=f.vy, length=np.array([-1.0]), width=f.width, present=f.present)
    with pytest.raises(ModelError, match=r"scene.nearby\[0\].length must be >= 0"):
        filt(Scene.from_roles(ego=scene.ego, front=neg, back=scene.back, leader=scene.leader, lane=scene.lane,
                              frame=scene.frame), a_bc)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"d_safe": 0.0}, "d_safe must be a positive"),
    ({"gamma": 1.5}, r"gamma must lie in \(0, 1\]"),
    ({"gap_min": np.nan}, "gap_min must be a positive"),
    ({"lane_line_x": np.inf}, "lane_line_x must be finite"),
    ({"ax_bounds": (1.0, -1.0)}, "ax_bounds must be finite"),
    ({"rate_limit": (0.1, -0.1)}, "rate_limit must be a positive"),
    ({"weight": (1.0, 0.0)}, "weight must be a positive"),
    ({"halfplane": "round"}, "halfplane must be 'face' or 'tangent'"),
    ({"seek_margin": -1.0}, "seek_margin must be a finite number >= 0"),
    ({"seek_lateral": np.nan}, "seek_lateral must be a finite number >= 0"),
    ({"seek_dv": -0.5}, "seek_dv must be a finite number >= 0"),
    ({"seek_hold": 2.5}, "seek_hold must be an integer >= 0"),
    ({"seek_hold": -1}, "seek_hold must be an integer >= 0"),
])
def test_config_validation(kwargs, match):
    with pytest.raises(ModelError, match=match):
        QPFilterConfig(**kwargs)


def test_factory_implements_the_protocol():
    filt = qp_filter_factory(QPFilterConfig(d_safe=5.0))
    assert isinstance(filt, SafetyFilter) and filt.config.d_safe == 5.0 and filt.name == "BC + QP filter"


def _clarabel_soft(a_bc, G, h, W, rho, q):
    """The soft QP of one merge in its (a, s) formulation, solved by Clarabel: ``(a (2,), implied slack (q,))``."""
    import qpsolvers
    import scipy.sparse as sp

    keep = np.concatenate([np.ones(q, bool), np.abs(G[q:]).sum(axis=1) > 0.0])  # no void hard row 0 <= h
    G, h = G[keep], h[keep]
    m = G.shape[0]
    P = np.zeros((2 + q, 2 + q))
    P[:2, :2], P[2:, 2:] = 2 * W, 2 * rho * np.eye(q)
    c = np.concatenate([-2 * W @ a_bc, np.zeros(q)])
    A = np.zeros((m + q, 2 + q))
    A[:q, :2], A[:q, 2:], A[q:2 * q, 2:], A[2 * q:, :2] = G[:q], -np.eye(q), -np.eye(q), G[q:]
    b = np.concatenate([h[:q], np.zeros(q), h[q:]])
    prob = qpsolvers.Problem(sp.csc_matrix(P), c, sp.csc_matrix(A), b)
    r = qpsolvers.solve_problem(prob, solver="clarabel", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10,
                                tol_ktratio=1e-8, max_iter=300)
    assert r.found
    return r.x[:2], np.maximum(0.0, G[:q] @ r.x[:2] - h[:q])  # Clarabel's s stays interior where 0


def test_soft_qp_agrees_with_clarabel_on_the_slack_formulation():
    """The exact soft QP (pattern enumeration) against the (a, s) formulation solved by Clarabel."""
    rng = np.random.default_rng(11)
    k = 200
    ang = rng.uniform(0, 2 * np.pi, (k, 3))
    Gd = -np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    hd = rng.normal(-1.0, 1.0, (k, 3))
    hard_G = np.broadcast_to(np.array([[-1.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]), (k, 5, 2))
    hard_h = np.broadcast_to(np.array([1.0, 0.5, 1.0, 10.0, 0.0]), (k, 5))
    G = np.concatenate([Gd, hard_G], axis=1)
    h = np.concatenate([hd, hard_h], axis=1)
    a_bc = np.stack([rng.uniform(-1.0, 0.5, k), rng.uniform(0.0, 10.0, k)], axis=1)
    W = np.diag([1.0, 2.0])
    rho = 1e3
    res = soft_qp(a_bc, G, h, W, rho)
    assert np.all(res.accepted)
    for i in range(k):
        a, slack = _clarabel_soft(a_bc[i], G[i], h[i], W, rho, 3)
        assert np.abs(a - res.a[i]).max() <= 1e-7
        assert np.abs(slack - res.slack[i]).max() <= 1e-7


def test_soft_qp_drops_only_patterns_whose_region_is_empty():
    """The patterns that reverse a distance row which the box of the bounds satisfies everywhere are
    never solved: each such pattern's QP is certified infeasible (Farkas), and the answer still agrees
    with Clarabel; where a coordinate has no bound (the box is unbounded) no row that moves with it is
    dropped."""
    from safeopt.merge.filters.qp.soft import _patterns, _violable
    from safeopt.solvers.status import Status

    rng = np.random.default_rng(3)
    k, q = 120, 4
    ang = rng.uniform(0, 2 * np.pi, (k, q))
    Gd = -np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    hd = rng.normal(4.0, 4.0, (k, q))  # many rows hold on the whole box [-1, 0.5] x [0, 10]
    bounds = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    hard_G = np.broadcast_to(bounds, (k, 4, 2)).copy()
    hard_h = np.broadcast_to(np.array([0.5, 1.0, 10.0, 0.0]), (k, 4)).copy()
    free_y = np.arange(k) % 4 == 0  # no bound on a_y: the box is unbounded in y
    hard_G[free_y, 2:], hard_h[free_y, 2:] = 0.0, 1.0
    G, h = np.concatenate([Gd, hard_G], axis=1), np.concatenate([hd, hard_h], axis=1)
    a_bc = np.stack([rng.uniform(-1.0, 0.5, k), rng.uniform(0.0, 10.0, k)], axis=1)
    W, rho = np.diag([1.0, 2.0]), 1e3

    violable = _violable(G, h, q)
    assert 0.2 < violable.mean() < 0.8
    assert np.all(violable[free_y] | (np.abs(Gd[free_y, :, 1]) == 0.0))
    pats = _patterns(q)
    dropped = np.any(pats[None] & ~violable[:, None, :], axis=2)  # (k, P)
    kk, pp = np.nonzero(dropped)
    sign = np.where(pats[pp], -1.0, 1.0)
    sol = solve_qp2_batch(a_bc[kk], np.concatenate([Gd[kk] * sign[..., None], hard_G[kk]], axis=1),
                          np.concatenate([hd[kk] * sign, hard_h[kk]], axis=1))
    assert kk.size > 500 and np.all(sol.status == Status.INFEASIBLE.code)

    res = soft_qp(a_bc, G, h, W, rho, n_soft=q)
    assert np.all(res.accepted)
    for i in range(0, k, 3):
        a, slack = _clarabel_soft(a_bc[i], G[i], h[i], W, rho, q)
        assert np.abs(a - res.a[i]).max() <= 1e-7
        assert np.abs(slack - res.slack[i]).max() <= 1e-7
