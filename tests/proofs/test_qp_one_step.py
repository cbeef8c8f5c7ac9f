"""The QP filter's one-step guarantee (proofs/qp_one_step.md, proofs/QPOneStep.v), on random instances.

Only the mathematical rows are used, not the filter's code (which is being restructured): the
closest-point distance of two boxes is computed from its definition (docs/qp_filter.md section 2:
ego box [x - w_e/2, x + w_e/2] x [y - L_e, y], other box [X - w_o/2, X + w_o/2] x [Y - L_o, Y], both from
the front centre), and a distance row is a unit normal n with the support function of the next frame's
Minkowski box, c = n . o + |n_x| h_x + |n_y| h_y, the row reading n . (p + a) - c >= d.
"""

from __future__ import annotations

import numpy as np


def box_distance(p, we, le, q, wo, lo) -> float:
    """Closest-point distance of the ego box (front centre p) and the other box (front centre q)."""
    ex = (p[0] - we / 2, p[0] + we / 2)
    ey = (p[1] - le, p[1])
    ox = (q[0] - wo / 2, q[0] + wo / 2)
    oy = (q[1] - lo, q[1])
    gx = max(0.0, ox[0] - ex[1], ex[0] - ox[1])
    gy = max(0.0, oy[0] - ey[1], ey[0] - oy[1])
    return float(np.hypot(gx, gy))


def minkowski_box(q, we, le, wo, lo):
    """Centre and half-widths of B = [X - (w_e + w_o)/2, X + (w_e + w_o)/2] x [Y - L_o, Y + L_e]."""
    return np.array([q[0], q[1] + (le - lo) / 2]), np.array([(we + wo) / 2, (le + lo) / 2])


def support(n, centre, half) -> float:
    return float(n @ centre + np.abs(n) @ half)


def random_scene(rng):
    p = rng.uniform(-20, 20, size=2)
    q = p + rng.uniform(-40, 40, size=2)
    we, wo = rng.uniform(4, 8, size=2)
    le, lo = rng.uniform(10, 20, size=2)
    v = rng.uniform(-3, 3, size=2)  # the other's constant-velocity displacement over a frame
    d = rng.uniform(0, 5)
    return p, q, we, le, wo, lo, v, d


def normals(rng, p, a_bc, centre, half):
    """The rows' normals: the four faces and the tangent at the projection of p + a_bc (and a random
    direction, for which the support function is the tightest bound)."""
    out = [np.array(n, float) for n in ((1, 0), (-1, 0), (0, 1), (0, -1))]
    r = p + a_bc
    proj = np.clip(r, centre - half, centre + half)
    if np.linalg.norm(r - proj) > 1e-9:
        n = (r - proj) / np.linalg.norm(r - proj)
        # the tangent row's offset n . proj is the support function (the projection property)
        assert abs(n @ proj - support(n, centre, half)) <= 1e-9 * (1 + abs(n @ proj))
        out.append(n)
    theta = rng.uniform(0, 2 * np.pi)
    out.append(np.array([np.cos(theta), np.sin(theta)]))
    return out


def test_one_step_guarantee_on_random_instances():
    """Every action that meets a row leaves the boxes >= d apart at the next frame, when the other moves
    as modelled (constant velocity) and, for the tightened row, for every motion within its limits; and
    the row is tight: the support point, on the row's boundary, is at distance exactly d."""
    rng = np.random.default_rng(61)
    checked = tight = 0
    for _ in range(400):
        p, q, we, le, wo, lo, v, d = random_scene(rng)
        limits = rng.uniform(0, 1.5, size=2)  # the other's kinematic limits: |u - v| <= limits
        centre, half = minkowski_box(q + v, we, le, wo, lo)
        a_bc = rng.uniform(-10, 10, size=2)
        for n in normals(rng, p, a_bc, centre, half):
            c_nominal = support(n, centre, half)
            c_limits = support(n, centre, half + limits)
            for a in rng.uniform(-12, 12, size=(40, 2)):
                margin = n @ (p + a)
                if margin - c_nominal >= d:  # the row on the constant-velocity prediction
                    checked += 1
                    assert box_distance(p + a, we, le, q + v, wo, lo) >= d - 1e-9
                if margin - c_limits >= d:  # the row tightened by the other's limits
                    for u in v + rng.uniform(-1, 1, size=(5, 2)) * limits:
                        assert box_distance(p + a, we, le, q + u, wo, lo) >= d - 1e-9
            # tightness: an action on the row's boundary whose next point is the support point pushed out
            # by d along n is at distance exactly d (only where that point's projection is a face or corner
            # point with normal n, which holds for the face normals)
            if np.count_nonzero(n) == 1:
                corner = centre + np.sign(n) * half
                a = corner + d * n - p
                assert abs(n @ (p + a) - c_nominal - d) <= 1e-9
                assert abs(box_distance(p + a, we, le, q + v, wo, lo) - d) <= 1e-9
                tight += 1
    assert checked > 10_000 and tight >= 1600, (checked, tight)


def test_the_minkowski_box_distance_is_the_box_distance():
    """The reduction the rows rely on: the closest-point distance of the two boxes is the distance from
    the ego's reference point to the Minkowski box."""
    rng = np.random.default_rng(62)
    for _ in range(2000):
        p, q, we, le, wo, lo, _, _ = random_scene(rng)
        centre, half = minkowski_box(q, we, le, wo, lo)
        to_box = float(np.linalg.norm(p - np.clip(p, centre - half, centre + half)))
        assert abs(box_distance(p, we, le, q, wo, lo) - to_box) <= 1e-9
