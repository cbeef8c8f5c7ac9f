"""Box distances, overlap and TTC against brute-force references."""

import numpy as np
import pytest

from safeopt.errors import ModelError
from safeopt.merge.geometry import (
    FRAME_S,
    box_distance,
    boxes_overlap,
    drac,
    rule_distances,
    time_to_collision,
)
from safeopt.merge.scene import (
    STATUS_PASSED,
    FilterOutput,
    SafetyFilter,
    Scene,
    VehicleBatch,
    passthrough_output,
)


def batch(x, y, vx=0.0, vy=0.0, length=15.0, width=6.0, present=True):
    arrs = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, float)) for v in (x, y, vx, vy, length, width)))
    n = arrs[0].shape[0]
    return VehicleBatch(*arrs, present=np.broadcast_to(np.asarray(present, bool), (n,)).copy())


def corners_distance(a, b, i, k=200):
    """Brute force: min distance between points sampled on the two box outlines."""

    def outline(v):
        x0, x1 = v.x[i] - v.width[i] / 2, v.x[i] + v.width[i] / 2
        y0, y1 = v.y[i] - v.length[i], v.y[i]
        t = np.linspace(0, 1, k)
        xs = np.concatenate([x0 + (x1 - x0) * t, x0 + (x1 - x0) * t, np.full(k, x0), np.full(k, x1)])
        ys = np.concatenate([np.full(k, y0), np.full(k, y1), y0 + (y1 - y0) * t, y0 + (y1 - y0) * t])
        return np.stack([xs, ys], 1)

    p, q = outline(a), outline(b)
    return np.min(np.linalg.norm(p[:, None, :] - q[None, :, :], axis=2))


def test_box_distance_matches_brute_force_outside_overlap():
    rng = np.random.default_rng(0)
    n = 40
    a = batch(rng.uniform(50, 70, n), rng.uniform(500, 600, n), length=rng.uniform(10, 20, n),
              width=rng.uniform(5, 7, n))
    b = batch(rng.uniform(50, 70, n), rng.uniform(500, 600, n), length=rng.uniform(10, 20, n),
              width=rng.uniform(5, 7, n))
    d = box_distance(a, b)
    ov = boxes_overlap(a, b)
    for i in range(n):
        if ov[i]:
            assert d[i] == 0.0
        else:
            assert d[i] == pytest.approx(corners_distance(a, b, i), abs=0.15)


def test_absent_vehicle_is_far_and_never_overlaps():
    a = batch([60.0, 60.0], [500.0, 500.0])
    b = batch([60.0, 60.0], [500.0, 500.0], present=[True, False])
    assert box_distance(a, b).tolist() == [0.0, np.inf]
    assert boxes_overlap(a, b).tolist() == [True, False]
    assert np.isinf(time_to_collision(a, b)[1])


def test_ttc_matches_fine_time_stepping():
    rng = np.random.default_rng(1)
    n = 60
    u = rng.uniform
    a = batch(u(55, 65, n), u(500, 520, n), u(-0.3, 0.3, n), u(2, 5, n))
    b = batch(u(50, 70, n), u(490, 560, n), u(-0.3, 0.3, n), u(2, 5, n))
    ttc = time_to_collision(a, b, horizon_s=10.0)
    dt = 0.01  # frames
    steps = np.arange(0, 100.0 / dt + 1) * dt  # 100 frames = 10 s
    for i in range(n):
        xa = a.x[i] + a.vx[i] * steps
        ya = a.y[i] + a.vy[i] * steps
        xb = b.x[i] + b.vx[i] * steps
        yb = b.y[i] + b.vy[i] * steps
        lateral = np.abs(xa - xb) < 0.5 * (a.width[i] + b.width[i])
        hit = lateral & (ya - a.length[i] < yb) & (yb - b.length[i] < ya)
        expected = steps[np.argmax(hit)] * FRAME_S if hit.any() else np.inf
        if np.isinf(expected):
            assert np.isinf(ttc[i]) or ttc[i] > 10.0 - 1e-3
        else:
            assert ttc[i] == pytest.approx(expected, abs=2e-3)


def test_laterally_clear_vehicle_has_no_ttc_even_when_close_behind():
    ego = batch([66.0], [500.0], vx=[0.0], vy=[5.0])
    front = batch([54.0], [510.0], vx=[0.0], vy=[3.0])  # one lane over, slower: not a conflict
    assert np.isinf(time_to_collision(ego, front)[0])
    assert drac(ego, front)[0] == 0.0


def test_same_lane_closing_ttc_and_drac():
    ego = batch([60.0], [500.0], vy=[5.0])  # 50 ft/s
    lead = batch([60.0], [530.0], vy=[3.0])  # 30 ft/s, rear at 515 -> gap 15 ft, closing 20 ft/s
    assert time_to_collision(ego, lead)[0] == pytest.approx(15.0 / 20.0)
    assert drac(ego, lead)[0] == pytest.approx(20.0**2 / (2 * 15.0))


def test_rule_distances_gap_and_min():
    ego = batch([62.0], [500.0], length=[16.0], width=[6.0])
    front = batch([55.0], [530.0], length=[15.0], width=[6.0])
    back = batch([55.0], [480.0], length=[15.0], width=[6.0])
    absent = VehicleBatch.absent(1)
    scene = Scene.from_roles(ego=ego, front=front, back=back, leader=absent, lane=[6], frame=[0])
    d = rule_distances(scene)
    assert d["d_gap"][0] == pytest.approx(515.0 - 480.0)
    assert d["d_front"][0] == pytest.approx(np.hypot(1.0, 15.0))
    assert d["d_back"][0] == pytest.approx(np.hypot(1.0, 4.0))
    assert d["d_min"][0] == d["d_back"][0]
    assert np.isinf(d["d_leader"][0])


def test_scene_validation_and_take():
    with pytest.raises(ModelError, match=r"VehicleBatch.y has shape \(2,\), expected \(1,\)"):
        VehicleBatch(x=[1.0], y=[1.0, 2.0], vx=[0.0], vy=[0.0], length=[1.0], width=[1.0], present=[True])
    with pytest.raises(ModelError, match=r"must be an \(n,\) or \(n, k\) array"):
        VehicleBatch(x=[[[1.0]]], y=[1.0], vx=[0.0], vy=[0.0], length=[1.0], width=[1.0], present=[True])
    with pytest.raises(ModelError, match="present must have shape"):
        VehicleBatch(x=[1.0], y=[1.0], vx=[0.0], vy=[0.0], length=[1.0], width=[1.0], present=[True, False])
    v = batch([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
    with pytest.raises(ModelError, match=r"from_roles: front has shape \(1,\), expected \(3,\)"):
        Scene.from_roles(ego=v, front=VehicleBatch.absent(1), back=v, leader=v, lane=[7, 7, 7], frame=[0, 0, 0])
    with pytest.raises(ModelError, match="Scene.lane must have shape"):
        Scene.from_roles(ego=v, front=v, back=v, leader=v, lane=[7, 7], frame=[0, 0, 0])
    s = Scene.from_roles(ego=v, front=v, back=v, leader=v, lane=[7, 6, 5], frame=[0, 1, 2])
    sub = s.take(np.array([True, False, True]))
    assert sub.n == 2 and sub.lane.tolist() == [7, 5] and sub.ego.x.tolist() == [1.0, 3.0]
    assert s.k == 3 and s.nearby.x.shape == (3, 3) and sub.back.x.tolist() == [1.0, 3.0]
    assert not s.follower.present.any() and len(s.vehicles()) == 3
    with pytest.raises(ModelError, match=r"Scene.nearby must be an \(3, k\) batch"):
        Scene(ego=v, nearby=v, track=np.zeros((3, 1)), front_index=[0] * 3, back_index=[0] * 3,
              leader_index=[0] * 3, follower_index=[0] * 3, lane=[7] * 3, frame=[0] * 3)
    with pytest.raises(ModelError, match="Scene.front_index must be -1 or a column of nearby"):
        Scene(ego=v, nearby=s.nearby, track=s.track, front_index=[3, 0, 0], back_index=[0] * 3,
              leader_index=[0] * 3, follower_index=[0] * 3, lane=[7] * 3, frame=[0] * 3)


def test_filter_output_validation_and_passthrough():
    out = passthrough_output(np.ones((3, 2)))
    assert out.status.tolist() == [STATUS_PASSED] * 3 and not out.modified.any() and out.correction.sum() == 0
    with pytest.raises(ModelError, match="must be finite"):
        FilterOutput(action=np.array([[np.nan, 0.0]]), modified=[True], status=[1], correction=[0.0])
    with pytest.raises(ModelError, match=r"action must have shape \(n, 2\)"):
        FilterOutput(action=np.zeros((2, 3)), modified=[True, True], status=[1, 1], correction=[0.0, 0.0])
    with pytest.raises(ModelError, match=r"modified must have shape \(2,\)"):
        FilterOutput(action=np.zeros((2, 2)), modified=[True], status=[1, 1], correction=[0.0, 0.0])

    class Identity:
        name = "identity"

        def __call__(self, scene, a_bc):
            return passthrough_output(a_bc)

        def reset(self, n):
            pass

    assert isinstance(Identity(), SafetyFilter)
