"""Continuous collision checking: swept boxes over one frame against endpoint and dense checks."""

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeopt.errors import ModelError
from safeopt.merge.geometry import _contact_interval, boxes_overlap, swept_overlap
from safeopt.merge.scene import VehicleBatch


def boxes(x, y, length=15.0, width=6.0, present=True):
    """A box batch of arrays broadcast to one shape ((n,) or (n, k))."""
    x, y, length, width = np.broadcast_arrays(*(np.asarray(v, float) for v in (x, y, length, width)))
    return SimpleNamespace(x=x, y=y, length=length, width=width, present=np.broadcast_to(present, x.shape))


def vb(x, y, length=15.0, width=6.0, present=True):
    arrs = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, float)) for v in (x, y, length, width)))
    z = np.zeros_like(arrs[0])
    return VehicleBatch(arrs[0], arrs[1], z, z, arrs[2], arrs[3], np.broadcast_to(present, arrs[0].shape).copy())


def at(b0, b1, tau):
    """The box of a linearly moving vehicle at fraction tau of the frame."""
    return boxes(b0.x + tau * (b1.x - b0.x), b0.y + tau * (b1.y - b0.y), b0.length, b0.width, b0.present)


def dense_overlap(a0, a1, b0, b1, k=2001):
    """Brute force: the static overlap at k evenly spaced instants of the frame (endpoints included)."""
    shape = np.broadcast(a0.x, b0.x).shape
    tau = np.linspace(0.0, 1.0, k)[:, None]
    A = [np.broadcast_to(np.asarray(v, float), shape).ravel()[None, :] for v in (a0.x, a0.y, a1.x, a1.y)]
    B = [np.broadcast_to(np.asarray(v, float), shape).ravel()[None, :] for v in (b0.x, b0.y, b1.x, b1.y)]
    la, wa, lb, wb = (np.broadcast_to(np.asarray(v, float), shape).ravel() for v in
                      (a0.length, a0.width, b0.length, b0.width))
    ax, ay = (A[0] + tau * (A[2] - A[0])).ravel(), (A[1] + tau * (A[3] - A[1])).ravel()
    bx, by = (B[0] + tau * (B[2] - B[0])).ravel(), (B[1] + tau * (B[3] - B[1])).ravel()
    hit = boxes_overlap(vb(ax, ay, np.tile(la, k), np.tile(wa, k)), vb(bx, by, np.tile(lb, k), np.tile(wb, k)))
    return hit.reshape(k, -1).any(axis=0).reshape(shape)


def test_a_between_frame_overlap_that_both_endpoint_checks_miss():
    # a 6 ft wide car crossing, laterally at 12 ft/frame, the path of a car level with it: clear at t
    # (6 ft to the left) and at t + 1 (6 ft to the right, edges 0 ft apart is touching) but overlapping mid-frame
    a0, a1 = boxes([50.0], [500.0]), boxes([62.0], [500.0])
    b0 = b1 = boxes([56.0], [500.0])
    assert not boxes_overlap(vb(a0.x, a0.y), vb(b0.x, b0.y))[0]
    assert not boxes_overlap(vb(a1.x, a1.y), vb(b1.x, b1.y))[0]
    assert swept_overlap(a0, a1, b0, b1)[0]
    assert dense_overlap(a0, a1, b0, b1)[0]


def test_a_diagonal_near_miss_is_not_an_overlap_and_a_diagonal_cut_is():
    # b passes a's front-left corner diagonally: x clears before y starts to overlap
    a = boxes([0.0], [0.0], 10.0, 4.0)
    b0, b1 = boxes([-8.0], [-4.0], 10.0, 4.0), boxes([0.0], [12.0], 10.0, 4.0)
    # x overlap for tau in (0.5, 1], y overlap (dy in (-10, 10)) for tau in [0, 14/16): they meet
    assert swept_overlap(a, a, b0, b1)[0]
    b1_far = boxes([0.0], [36.0], 10.0, 4.0)  # y overlap only for tau < 14/40 < 0.5: a miss
    assert not swept_overlap(a, a, b0, b1_far)[0]
    assert not dense_overlap(a, a, b0, b1_far)[0]


def test_touching_boxes_do_not_overlap_static_or_sliding():
    a = boxes([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 10.0, 4.0)
    # side by side (edges at x = 2), nose to tail (b's rear at a's front), corner to corner
    b = boxes([4.0, 0.0, 4.0], [0.0, 10.0, 10.0], 10.0, 4.0)
    assert not swept_overlap(a, a, b, b).any()
    # sliding along the shared edge for the whole frame
    b_slide = boxes([4.0, 8.0, 4.0], [20.0, 10.0, 10.0], 10.0, 4.0)
    assert not swept_overlap(a, a, b, b_slide).any()
    # moving into contact exactly at the end of the frame
    b_in = boxes([4.0], [0.0], 10.0, 4.0)
    assert not swept_overlap(boxes([0.0], [0.0], 10.0, 4.0), boxes([0.0], [0.0], 10.0, 4.0),
                             boxes([8.0], [0.0], 10.0, 4.0), b_in)[0]


def test_zero_relative_motion_equals_the_static_check():
    rng = np.random.default_rng(3)
    n = 400
    ax, ay = rng.uniform(-10, 10, n), rng.uniform(-20, 20, n)
    shift = rng.uniform(-30, 30, (n, 2))
    la, lb, wa, wb = rng.uniform(8, 25, n), rng.uniform(8, 25, n), rng.uniform(4, 8, n), rng.uniform(4, 8, n)
    a0, b0 = boxes(ax, ay, la, wa), boxes(0.0 * ax, 0.0 * ay, lb, wb)
    a1, b1 = boxes(ax + shift[:, 0], ay + shift[:, 1], la, wa), boxes(shift[:, 0], shift[:, 1], lb, wb)
    static = boxes_overlap(vb(ax, ay, la, wa), vb(0.0 * ax, 0.0 * ay, lb, wb))
    assert static.any() and (~static).any()
    np.testing.assert_array_equal(swept_overlap(a0, a1, b0, b1), static)
    np.testing.assert_array_equal(swept_overlap(a0, a0, b0, b0), static)


def test_an_n_by_k_batch_and_absent_vehicles():
    # merge 0: the crossing car of the first test among k = 3 cars; merge 1: nothing near
    a0 = boxes(np.array([[50.0], [10.0]]), np.array([[500.0], [0.0]]))
    a1 = boxes(np.array([[62.0], [10.0]]), np.array([[500.0], [0.0]]))
    bx = np.array([[56.0, 56.0, 80.0], [40.0, 10.0, 10.0]])
    by = np.array([[500.0, 900.0, 500.0], [0.0, 100.0, 5.0]])
    present = np.array([[True, True, True], [True, True, False]])
    b = boxes(bx, by, present=present)
    got = swept_overlap(a0, a1, b, b)
    assert got.shape == (2, 3)
    np.testing.assert_array_equal(got, [[True, False, False], [False, False, False]])
    b_all = boxes(bx, by)
    assert swept_overlap(a0, a1, b_all, b_all)[1, 2]  # the absent car would have overlapped


def test_vehicle_batches_are_accepted():
    a0, a1 = vb([50.0, 0.0], [500.0, 0.0]), vb([62.0, 0.0], [500.0, 0.0])
    b = vb([56.0, 30.0], [500.0, 0.0], present=[True, True])
    np.testing.assert_array_equal(swept_overlap(a0, a1, b, b), [True, False])


def test_bad_input_is_a_model_error():
    a = boxes([0.0], [0.0])
    with pytest.raises(ModelError, match="must have arrays x, y, length, width"):
        swept_overlap(object(), a, a, a)
    with pytest.raises(ModelError, match="changes its length or width"):
        swept_overlap(a, boxes([0.0], [0.0], length=14.0), a, a)
    with pytest.raises(ModelError, match="do not broadcast"):
        swept_overlap(boxes([0.0, 1.0], [0.0, 1.0]), boxes([0.0, 1.0], [0.0, 1.0]), boxes([0.0] * 3, [0.0] * 3),
                      boxes([0.0] * 3, [0.0] * 3))
    with pytest.raises(ModelError, match="finite"):
        swept_overlap(boxes([np.nan], [0.0]), a, a, a)


coord = st.floats(-40.0, 40.0, allow_nan=False)
size = st.floats(3.0, 25.0, allow_nan=False)


@settings(max_examples=500, deadline=None)
@given(st.tuples(coord, coord, coord, coord, size, size), st.tuples(coord, coord, coord, coord, size, size))
def test_agrees_with_dense_substepping(av, bv):
    ax0, ay0, ax1, ay1, la, wa = av
    bx0, by0, bx1, by1, lb, wb = bv
    wa, wb = wa / 3.0, wb / 3.0
    a0, a1 = boxes([ax0], [ay0], la, wa), boxes([ax1], [ay1], la, wa)
    b0, b1 = boxes([bx0], [by0], lb, wb), boxes([bx1], [by1], lb, wb)
    swept = bool(swept_overlap(a0, a1, b0, b1)[0])
    dense = bool(dense_overlap(a0, a1, b0, b1)[0])
    if dense:  # an instant that overlaps is inside the swept interval
        assert swept
    if swept:  # the swept interval's middle is an instant at which the boxes overlap
        dx0, dy0 = bx0 - ax0, by0 - ay0
        dvx, dvy = (bx1 - ax1) - dx0, (by1 - ay1) - dy0
        half = 0.5 * (wa + wb)
        tx0, tx1 = _contact_interval(np.array(dx0), np.array(dvx), np.array(-half), np.array(half))
        ty0, ty1 = _contact_interval(np.array(dy0), np.array(dvy), np.array(-la), np.array(lb))
        lo, hi = max(tx0, ty0, 0.0), min(tx1, ty1, 1.0)
        assert lo <= hi
        tau = 0.5 * (lo + hi)
        A, B = at(a0, a1, tau), at(b0, b1, tau)
        assert boxes_overlap(vb(A.x, A.y, la, wa), vb(B.x, B.y, lb, wb))[0] or hi - lo < 1e-9
