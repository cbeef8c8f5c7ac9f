"""The rows of the QP safety filter (docs/qp_filter.md, constraints 1-4): ``G a <= h`` for n merges.

Row order: the q distance rows (one per vehicle of ``scene.vehicles()``), then the hard rows: the gap
row and the four bounds. :func:`build_constraints` assembles them from one function per kind of row;
a new kind of hard row (for example kinematic limits) is one more function whose ``(G, h)`` block is
appended after the bounds: the soft QP keeps every row after the distance rows hard.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.merge.filters.base import check_step_inputs
from safeopt.merge.filters.qp.config import QPFilterConfig
from safeopt.merge.scene import Scene, VehicleBatch
from safeopt.merge.world.limits import step_bounds

__all__ = ["OTHERS", "ROW_NAMES", "SIDES", "QPConstraints", "build_constraints", "row_names"]

#: The vehicles with a distance row, in row order.
OTHERS = ("front", "back", "leader")
#: Names of the QP's rows, in slot order (a scene without ``others``).
ROW_NAMES = ("dist_front", "dist_back", "dist_leader", "gap", "ax_max", "ax_min", "ay_max", "ay_min")


def row_names(n_others: int = 0) -> tuple[str, ...]:
    """The row names for a scene with ``n_others`` further vehicles (``dist_other0``, ... after the leader)."""
    return ROW_NAMES[:3] + tuple(f"dist_other{j}" for j in range(n_others)) + ROW_NAMES[3:]
#: Separating sides of a distance row: the ego LEFT of (smaller x), RIGHT of, BEHIND or AHEAD of the box.
SIDES = ("left", "right", "behind", "ahead")
# outward unit direction sigma_s of each side: the margin grows by sigma_s . a
_SIGMA = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])


@dataclass(frozen=True)
class QPConstraints:
    """The rows of n filter QPs ``G a <= h`` and what each distance row means.

    ``G`` (n, m, 2), ``h`` (n, m): one distance row per column of ``scene.nearby`` (m = 5 + scene.k;
    for a scene of :meth:`~safeopt.merge.scene.Scene.from_roles` with front, back and leader the order
    of :func:`row_names`), then the gap row and the four bounds. Below, q = m - 5 is the number of
    distance rows. Distance row r (vehicle ``scene.vehicles()[r]``) reads
    ``normal . a >= required - offset``: ``normal`` (n, q, 2) the unit outward normal of the
    separating half-plane, ``offset`` (n, q) the separation it measures for a = 0 (ft), so that
    ``offset + normal . a`` is a lower bound on the closest-point distance at the next frame;
    ``side`` (n, q) the kind of half-plane: 0-3 an inflated box face (:data:`SIDES`), 4 the
    Euclidean tangent at a corner, -1 vehicle absent; ``distance_now`` (n, q) the current
    closest-point distance, ft; ``required`` (n, q) = ``d_safe + max(0, (1 - gamma)(distance_now -
    d_safe))`` (constraints 1 and 2 in one row); ``present`` (n, q); ``gap_active`` (n,) bool;
    ``lo``, ``hi`` (n, 2) the bounds on a; ``lateral`` (n, q) bool: the rows whose longitudinal face
    squeezed the ego and were given the lateral face instead (docs/qp_filter.md, section 8, "The last
    collision and close merges of the plain QP, traced").
    """

    G: np.ndarray
    h: np.ndarray
    normal: np.ndarray
    offset: np.ndarray
    side: np.ndarray
    distance_now: np.ndarray
    required: np.ndarray
    present: np.ndarray
    gap_active: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    lateral: np.ndarray

    def margins(self, a: np.ndarray) -> np.ndarray:
        """(n, q) the distance rows' separations at the next frame for actions a (n, 2), ft (inf if absent)."""
        m = self.offset + (self.normal * a[:, None, :]).sum(axis=2)
        return np.where(self.present, m, np.inf)

    def take(self, idx) -> QPConstraints:
        """The constraints of the merges at integer indices or a boolean mask."""
        return QPConstraints(*(getattr(self, f)[idx] for f in QPConstraints.__dataclass_fields__))


    @property
    def n_distance_rows(self) -> int:
        """q, the number of distance rows (the first q rows of ``G``; every later row is hard)."""
        return int(self.normal.shape[1])


def _minkowski_box(ego: VehicleBatch, o: VehicleBatch, dx, dy):
    """(..., 4) the box [x_lo, x_hi, y_lo, y_hi] of ego front-centre positions whose box meets o's box
    shifted by (dx, dy): the closest-point distance of the two boxes is the distance from the ego's
    front centre to this box (docs/qp_filter.md). ``ego`` (n,) or (n, 1) against ``o`` (n,) or (n, k)."""
    half = 0.5 * (o.width + ego.width)
    X, Y = o.x + dx, o.y + dy
    return np.stack([X - half, X + half, Y - o.length, Y + ego.length], axis=-1)


def _point_box_distance(px, py, B) -> np.ndarray:
    return np.hypot(np.maximum(0.0, np.maximum(B[..., 0] - px, px - B[..., 1])),
                    np.maximum(0.0, np.maximum(B[..., 2] - py, py - B[..., 3])))


def _distance_rows(scene: Scene, a_bc: np.ndarray, config: QPFilterConfig, lo: np.ndarray, hi: np.ndarray):
    """The q distance rows ``(G (n, q, 2), h (n, q))`` and what they mean (``normal``, ``offset``, ``side``,
    ``distance_now``, ``required``, ``present``, ``lateral``; see :class:`QPConstraints`); ``lo``, ``hi`` (n, 2)
    the bounds on a (for :func:`_lateral_where_squeezed`). Every vehicle of
    ``scene.nearby`` at once: the ego's arrays as (n, 1) columns against the (n, q) nearby ones."""
    o = scene.nearby
    ego = scene.ego.as_column()
    d, g = config.d_safe, config.gamma
    p = o.present
    px, py = ego.x, ego.y
    rx, ry = px + a_bc[:, :1], py + a_bc[:, 1:]  # p_ref, the ego's next position under a_bc
    B_now = _minkowski_box(ego, o, 0.0, 0.0)
    B = _minkowski_box(ego, o, o.vx, o.vy)  # at the predicted next position
    now = _point_box_distance(px, py, B_now)
    # face half-planes: separation of the ego's front centre from each face of B (now and next)
    face_now = np.stack([B_now[..., 0] - px, px - B_now[..., 1], B_now[..., 2] - py, py - B_now[..., 3]], axis=-1)
    face_nxt = np.stack([B[..., 0] - px, px - B[..., 1], B[..., 2] - py, py - B[..., 3]], axis=-1)
    face_req = d + np.maximum(0.0, (1.0 - g) * (face_now - d))
    s = np.argmax(face_nxt + (a_bc @ _SIGMA.T)[:, None, :] - face_req, axis=-1)  # the face a_bc meets best
    lateral = np.zeros(p.shape, bool)
    if config.halfplane == "face":
        s, lateral = _lateral_where_squeezed(s, face_now, face_nxt, face_req, p, lo, hi, config)
    nx, ny = _SIGMA[s, 0], _SIGMA[s, 1]
    off = np.take_along_axis(face_nxt, s[..., None], axis=-1)[..., 0]
    required = np.take_along_axis(face_req, s[..., None], axis=-1)[..., 0]
    kind = s
    if config.halfplane == "tangent":  # Euclidean tangent at the projection of p_ref onto B, p_ref outside B
        qx, qy = np.clip(rx, B[..., 0], B[..., 1]), np.clip(ry, B[..., 2], B[..., 3])
        dxr, dyr = rx - qx, ry - qy
        dref = np.hypot(dxr, dyr)
        outside = dref > 1e-9
        safe_d = np.where(outside, dref, 1.0)
        tx, ty = dxr / safe_d, dyr / safe_d
        nx, ny = np.where(outside, tx, nx), np.where(outside, ty, ny)
        off = np.where(outside, tx * (px - qx) + ty * (py - qy), off)
        required = np.where(outside, d + np.maximum(0.0, (1.0 - g) * (now - d)), required)
        corner = outside & (np.abs(tx) > 1e-12) & (np.abs(ty) > 1e-12)
        axis_side = np.select([tx < -0.5, tx > 0.5, ty < -0.5], [0, 1, 2], 3)
        kind = np.where(corner, 4, np.where(outside, axis_side, kind))
    m_lat, m_lon = _robust_margin(nx, ny, config)
    off = off - m_lat - m_lon  # the worst case over the others' admissible motions (0: constant velocity)
    # the worst case keeps d_safe and, per axis, the share robust_rate of the barrier's rate (1: the
    # whole rate, which holds the ego d_safe + margin / gamma away from a car at its speed)
    rho_lat, rho_lon = config.robust_rates
    required = np.maximum(d, required - (1.0 - rho_lat) * m_lat - (1.0 - rho_lon) * m_lon)
    normal = np.where(p[..., None], np.stack([nx, ny], axis=-1), 0.0)
    offset = np.where(p, off, np.inf)
    side = np.where(p, kind, -1)
    dist_now = np.where(p, now, np.inf)
    req = np.where(p, required, d)
    # normal . a >= required - off   <=>   -normal . a <= off - required
    G = -normal
    h = np.where(p, off - required, 1.0)
    return G, h, normal, offset, side, dist_now, req, p.copy(), lateral


def _lateral_where_squeezed(s, face_now, face_nxt, face_req, present, lo, hi, config: QPFilterConfig):
    """The faces ``s`` (n, q) with the longitudinal faces that squeeze the ego replaced by lateral ones.

    The "behind" face of a vehicle bounds a_y above, the "ahead" face of another below. Where the largest
    lower bound exceeds the smallest upper bound, no a_y keeps the ego both behind the one and ahead of
    the other at the barrier's rate: the QP is infeasible whatever the limits, and a_bc, which is then
    unsafe, is changed anyway. The conflict ends when either side gives way: (A) every "ahead" row whose
    lower bound exceeds the smallest upper bound, or (B) every "behind" row whose upper bound is below the
    largest lower bound, takes the lateral face on the ego's side instead, the separation that the two
    cars' speeds cannot take away. A side can give way only if the ego is laterally clear of each of its
    vehicles (the boxes do not overlap laterally now), each closes that lateral gap more slowly than the
    ego can open it (its lateral speed towards the ego below the lateral acceleration limit's step, 0.160
    ft/frame: not a car moving into the ego's lane), and either its lateral faces are met at the ego's
    best admissible lateral step (within ``lo``, ``hi`` (n, 2)) or the two vehicles leave no room for
    ``d_safe`` on both sides of the ego even without the rate (a gap shorter than the ego and two distances
    at the next frame): where there is room, the conflict is one of rates, which the soft QP resolves by
    small slacks, and a lateral face the ego is short of would abort a merge into a gap that is closing
    but open. Of two sides that can, the one whose lateral faces that step leaves less short of their
    requirement (A on a tie: the vehicle behind).
    ``face_now``, ``face_nxt``, ``face_req`` (n, q, 4): the separations now and next and the barrier's
    requirement per face (:data:`SIDES` order), ft. Returns ``(s (n, q), lateral (n, q) bool: the rows
    replaced)``."""
    d, (rho_lat, rho_lon) = config.d_safe, config.robust_rates
    m_lat, m_behind = _robust_margin(np.ones(1), -np.ones(1), config)
    _, m_ahead = _robust_margin(np.zeros(1), np.ones(1), config)
    upper = face_nxt[..., 2] - m_behind - np.maximum(d, face_req[..., 2] - (1.0 - rho_lon) * m_behind)
    lower = np.maximum(d, face_req[..., 3] - (1.0 - rho_lon) * m_ahead) - (face_nxt[..., 3] - m_ahead)
    behind, ahead = present & (s == 2), present & (s == 3)

    def tightest(up, low):  # (n, 1) the smallest upper and the largest lower bound on a_y
        return (np.where(behind, up, np.inf).min(axis=1, initial=np.inf)[:, None],
                np.where(ahead, low, -np.inf).max(axis=1, initial=-np.inf)[:, None])

    u, lb = tightest(upper, lower)
    give_a, give_b = (lb > u) & ahead & (lower > u), (lb > u) & behind & (upper < lb)
    # without the barrier's rate: the two leave no room for d_safe on both sides of the ego
    u_d, lb_d = tightest(face_nxt[..., 2] - m_behind - d, d - (face_nxt[..., 3] - m_ahead))
    no_room = (lb_d > u_d)[:, 0]
    side = np.where(face_now[..., 0] > 0.0, 0, 1)  # the lateral face on the ego's side
    sep_now = np.take_along_axis(face_now, side[..., None], axis=-1)[..., 0]
    sep_nxt = np.take_along_axis(face_nxt, side[..., None], axis=-1)[..., 0]
    best = np.where(side == 0, -lo[:, :1], hi[:, :1])  # the ego's best admissible lateral step away
    lim = config.limits
    gain = lim.lateral_accel * lim.frame_s**2 if lim is not None else np.where(side == 0, -config.ax_bounds[0],
                                                                              config.ax_bounds[1])
    can = (sep_now > 0.0) & (sep_now - sep_nxt < gain)  # clear of it, and it closes slower than the ego can open
    req_lat = np.maximum(d, np.take_along_axis(face_req, side[..., None], axis=-1)[..., 0] - (1.0 - rho_lat) * m_lat)
    short = np.maximum(0.0, req_lat - (sep_nxt - m_lat + best))

    def option(give):  # (n,) whether that side can give way, and how far its lateral faces fall short
        cost = np.where(give, short, 0.0).sum(axis=1)
        return np.all(~give | can, axis=1) & give.any(axis=1) & (no_room | (cost == 0.0)), cost

    (ok_a, cost_a), (ok_b, cost_b) = option(give_a), option(give_b)
    use_a = ok_a & (~ok_b | (cost_a <= cost_b))
    lateral = np.where(use_a[:, None], give_a, np.where(ok_b[:, None], give_b, False))
    return np.where(lateral, side, s), lateral


def _robust_margin(nx: np.ndarray, ny: np.ndarray, config: QPFilterConfig):
    """The most a vehicle can close on the row's half-plane (unit normal (nx, ny), outward from the
    vehicle's box towards the ego) in one frame beyond its constant-velocity prediction, when it
    changes its displacement within the vehicle limits: laterally by +-lateral_accel dt^2, longitudinally
    by -brake dt^2 to +accel dt^2: ``(lateral part, longitudinal part)``, ft, each (n,) (their sum is the
    margin). (0, 0) with ``robust_others`` off or without limits."""
    lim = config.limits
    if not config.robust_others or lim is None:
        return 0.0, 0.0
    dt2 = lim.frame_s ** 2
    lat = lim.lateral_accel * dt2
    return np.abs(nx) * lat, np.maximum(ny * lim.accel * dt2, -ny * lim.brake * dt2)


def _gap_active(scene: Scene, config: QPFilterConfig) -> np.ndarray:
    """(n,) where the gap rule applies: the target-lane gap is shorter than ``gap_min`` and the ego is
    within ``gap_zone`` of the lane line, not yet in lane 5."""
    ego, front, back = scene.ego, scene.front, scene.back
    gap = np.where(front.present & back.present, front.rear - back.y, np.inf)
    near = (ego.x - 0.5 * ego.width) - config.lane_line_x < config.gap_zone
    return (gap < config.gap_min) & near & (scene.lane != 5)


def _gap_row(gap_active: np.ndarray, hi_x: np.ndarray):
    """The gap row (constraint 3): no lateral progress, ``a_x >= min(0, hi_x)`` where the rule applies
    (``hi_x`` (n,) the upper bound on a_x: below 0 only where the vehicle limits cannot stop a lateral
    move within one frame, and then the row asks for the largest lateral deceleration, so that the hard
    rows stay consistent). ``(G (n, 1, 2), h (n, 1))``."""
    G = np.zeros((gap_active.shape[0], 1, 2))
    G[:, 0, 0] = np.where(gap_active, -1.0, 0.0)
    return G, np.where(gap_active, np.maximum(0.0, -hi_x), 1.0)[:, None]


def _bound_rows(n: int, config: QPFilterConfig, gap_active: np.ndarray, prev_action: np.ndarray | None,
                prev_step: np.ndarray):
    """The bounds (constraint 4), optionally intersected with rate limits around the previous action, then
    clipped into the box of the vehicle limits after ``prev_step`` (n, 2), the ego's previous displacement
    (``config.limits``; ``lo = clip(lo, L, U)``, ``hi = clip(hi, L, U)`` with ``[L, U]`` that box, so the
    bounds are never empty and always admissible):
    ``(G (n, 4, 2), h (n, 4), lo (n, 2), hi (n, 2))`` for a_x <= hi_x, -a_x <= -lo_x, a_y <= hi_y, -a_y <= -lo_y."""
    lo = np.broadcast_to(np.array([config.ax_bounds[0], config.ay_bounds[0]]), (n, 2)).copy()
    hi = np.broadcast_to(np.array([config.ax_bounds[1], config.ay_bounds[1]]), (n, 2)).copy()
    if config.rate_limit is not None and prev_action is not None:
        prev = np.clip(np.asarray(prev_action, float), lo, hi)
        rate = np.asarray(config.rate_limit, float)
        known = np.isfinite(prev).all(axis=1)
        lo = np.where(known[:, None], np.maximum(lo, prev - rate), lo)
        hi = np.where(known[:, None], np.minimum(hi, prev + rate), hi)
    # keep a_x = 0 admissible under the gap rule (a rate limit never forces lateral progress)
    hi[:, 0] = np.where(gap_active, np.maximum(hi[:, 0], 0.0), hi[:, 0])
    lo[:, 0] = np.minimum(lo[:, 0], hi[:, 0])
    if config.limits is not None:
        lim_lo, lim_hi = step_bounds(prev_step, config.limits)
        lo, hi = np.clip(lo, lim_lo, lim_hi), np.clip(hi, lim_lo, lim_hi)
    G = np.broadcast_to(np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]), (n, 4, 2))
    h = np.stack([hi[:, 0], -lo[:, 0], hi[:, 1], -lo[:, 1]], axis=1)
    return G, h, lo, hi


def build_constraints(scene: Scene, a_bc: np.ndarray, config: QPFilterConfig,
                      prev_action: np.ndarray | None = None) -> QPConstraints:
    """The rows of the filter QP for the n merges of ``scene`` (docs/qp_filter.md, constraints 1-4).

    Distance rows (``config.halfplane``): with B the Minkowski box of the vehicle at its predicted
    next position (constant velocity), either the face of B inflated by d on which a_bc's next
    position meets its requirement best, or the tangent of the d-inflated B at the projection of
    p_ref = ego + a_bc onto B (a face again when p_ref lies inside B). Either half-plane excludes
    every point closer than d to B, so meeting it guarantees the distance, and a safe a_bc meets
    the selected one (it is never changed). The barrier condition h(x + a) >= (1 - gamma) h(x)
    raises the right-hand side to ``d + max(0, (1 - gamma)(h_now))`` with h_now the current face
    separation (face) or closest-point distance (tangent) minus d. Then the gap row and the bounds
    (:func:`_gap_row`, :func:`_bound_rows`), the bounds within the vehicle limits after the ego's
    previous displacement ``(scene.ego.vx, scene.ego.vy)``. ``a_bc`` (n, 2) ft/frame; ``prev_action``
    (n, 2) or None feeds the optional rate limits.
    """
    a_bc = check_step_inputs(scene, a_bc)
    gap_active = _gap_active(scene, config)
    prev_step = np.stack([scene.ego.vx, scene.ego.vy], axis=1)
    G_b, h_b, lo, hi = _bound_rows(scene.n, config, gap_active, prev_action, prev_step)
    G_d, h_d, normal, offset, side, dist_now, req, present, lateral = _distance_rows(scene, a_bc, config, lo, hi)
    G_g, h_g = _gap_row(gap_active, hi[:, 0])
    G = np.concatenate([G_d, G_g, G_b], axis=1)
    h = np.concatenate([h_d, h_g, h_b], axis=1)
    return QPConstraints(G, h, normal, offset, side, dist_now, req, present, gap_active, lo, hi, lateral)
