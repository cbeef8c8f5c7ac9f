"""Gap seeking: the modified reference of a stalled merge (docs/qp_filter.md, section 9).

Where the QP blocks BC's lateral move beside a car or at a short gap, the filter solves the same QP
around a reference that moves towards the nearest admissible gap (:func:`gap_seek_reference`); the
merge assist also keeps a lateral reference for a while after a stall (:func:`lateral_hold`).
"""

from __future__ import annotations

import numpy as np

from safeopt.merge.filters.qp.config import QPFilterConfig
from safeopt.merge.filters.qp.constraints import QPConstraints
from safeopt.merge.filters.qp.plan import nearest_gap, plan_reference
from safeopt.merge.geometry import time_to_collision
from safeopt.merge.scene import Scene, VehicleBatch

__all__ = ["SEEK_TARGETS", "gap_seek_reference", "lateral_hold"]


def _lateral_ok(scene: Scene, config: QPFilterConfig) -> np.ndarray:
    """(n,) True where a lateral reference may be used: the target-lane gap is at least ``gap_min``
    long (or open: a car absent) and the ego's speed is within ``seek_dv`` of the present front and
    back cars' (a merge into a lane it passes at high relative speed is left to BC's own rate)."""
    e, F, B = scene.ego, scene.front, scene.back
    gap = np.where(F.present & B.present, F.rear - B.y, np.inf)
    dv = config.seek_dv
    return ((gap >= config.gap_min) & (~F.present | (np.abs(F.vy - e.vy) <= dv))
            & (~B.present | (np.abs(B.vy - e.vy) <= dv)))


def _ttc_ok(scene: Scene, a_ref: np.ndarray, a_bc: np.ndarray, ttc_min: float, where: np.ndarray) -> np.ndarray:
    """(n,) bool: ``where`` and, there, moving at ``a_ref`` keeps every present vehicle's
    constant-velocity time to collision at least ``ttc_min`` s or no shorter than moving at ``a_bc``
    (``ttc_min`` = 0: no check). Only the merges in ``where`` (n,) bool are evaluated."""
    idx = np.flatnonzero(where)
    ok = np.asarray(where, bool).copy()
    if ttc_min <= 0.0 or idx.size == 0:
        return ok
    sub = scene.take(idx)
    e = sub.ego

    def moving(a: np.ndarray) -> VehicleBatch:
        return VehicleBatch(x=e.x, y=e.y, vx=a[:, 0], vy=a[:, 1], length=e.length, width=e.width, present=e.present)

    # every nearby vehicle at once: the ego as an (m, 1) column against the (m, k) nearby batch
    ref, bc = moving(a_ref[idx]).as_column(), moving(a_bc[idx]).as_column()
    with np.errstate(over="ignore"):  # a tiny relative speed overflows a contact time to inf: no contact
        t_ref = time_to_collision(ref, sub.nearby)
        good = ((t_ref >= ttc_min) | (t_ref >= time_to_collision(bc, sub.nearby))).all(axis=1)
    ok[idx] = good
    return ok


#: ``info["seek_target"]`` codes of :func:`gap_seek_reference` (0: no modification).
SEEK_TARGETS = ("none", "behind_back", "ahead_of_front", "behind_front", "ahead_of_back", "lateral_hold",
                "planned_gap", "match_speed")


def _mismatched(scene: Scene, a_bc: np.ndarray, config: QPFilterConfig, stalled: np.ndarray) -> np.ndarray:
    """(n,) bool: the planned merges (``config.plan``) whose plan is refused and that match the target
    lane's speed meanwhile.

    A merge that is not stalled, whose time to the gore asks for a faster lateral move than ``a_bc``
    (``plan_reference``'s ``urgent``), but whose planned reference fails the time-to-collision check
    (``seek_ttc``, :func:`_ttc_ok`: the ego closes in on a target-lane car, most often one it passes at
    a much higher speed), with a target-lane front or back car present. Without a change of speed such
    an ego drove past a crawling target lane until the gore (docs/qp_filter.md, 9b, "The failures at
    the gore, traced")."""
    if config.plan is None:
        return np.zeros(scene.n, bool)
    a_plan, urgent, _ = plan_reference(scene, a_bc, config.plan, config.lane_line_x)
    refused = urgent & ~_ttc_ok(scene, a_plan, a_bc, config.seek_ttc, urgent)
    return refused & ~stalled & (scene.front.present | scene.back.present)


def gap_seek_reference(scene: Scene, a_bc: np.ndarray, cons: QPConstraints, a_qp: np.ndarray,
                       config: QPFilterConfig, acc_prev: np.ndarray | None = None):
    """The modified reference of stalled merges (docs/qp_filter.md, section 9).

    A merge is **stalled** when BC moves left (``a_bc_x < 0``), the QP's action ``a_qp`` moves left
    less, the ego is not yet in lane 5, and the reason is the gap rule or a binding lateral ("right")
    face row of the target-lane front or back car. For it the candidate longitudinal shifts of the
    ego's front (ft, now) that would make the lateral move admissible are, with
    ``d = d_safe + seek_margin``: behind the back car (``back.rear - d - y``), ahead of the front car
    (``front.y + d + L_e - y``) and, when the gap is at least ``gap_min`` long, into it (behind the
    front car / ahead of the back car). The smallest ``|shift|`` is chosen; the reference speed is
    the chosen car's ``vy + shift / seek_horizon``, reached from the ego's last displacement
    ``scene.ego.vy`` with the change of a_y limited to ``[-seek_decel, seek_accel]`` and to
    ``acc_prev +- seek_jerk`` (``acc_prev`` (n,): the last change of a_y, ft/frame^2, NaN or None when
    unknown), then clipped to the a_y bounds. A reference that fails the time-to-collision check
    (``seek_ttc``, :func:`_ttc_ok`) is dropped. Its a_x is ``min(a_bc_x, -seek_lateral)`` where the
    gap and the relative speeds admit a lateral reference (:func:`_lateral_ok`) and that passes the
    same check, else a_bc_x.

    With the lane-change plan (``config.plan``), a merge whose plan is refused (:func:`_mismatched`)
    gets the same speed reference, towards the nearest admissible gap (:func:`nearest_gap`) or, where
    the scene shows none, the speed of the target-lane front car (the back car's where there is no front
    car): target "match_speed".

    Returns ``(a_ref (n, 2), stalled (n,) bool, target (n,) int (:data:`SEEK_TARGETS`), shift (n,) ft)``;
    ``stalled`` is True where a reference is returned; ``a_ref = a_bc`` and target 0 elsewhere.
    """
    n = scene.n
    ego, F, B = scene.ego, scene.front, scene.back
    d = config.d_safe + config.seek_margin
    margins = cons.margins(a_qp)
    lateral = np.zeros(n, bool)
    rows = np.arange(n)
    if cons.n_distance_rows:
        for index in (scene.front_index, scene.back_index):  # the ego right of the car's box, that row binding
            r = np.clip(index, 0, cons.n_distance_rows - 1)  # the distance rows follow the columns of nearby
            lateral |= ((index >= 0) & cons.present[rows, r] & (cons.side[rows, r] == 1)
                        & (margins[rows, r] <= cons.required[rows, r] + 1e-9))
    stalled = ((a_bc[:, 0] < -1e-9) & (a_qp[:, 0] > a_bc[:, 0] + 1e-9) & (scene.lane != 5)
               & (cons.gap_active | lateral))
    gap = np.where(F.present & B.present, F.rear - B.y, np.inf)
    gap_ok = gap >= config.gap_min
    cand = np.full((n, 4), np.nan)
    cand[:, 0] = np.where(B.present, B.rear - d - ego.y, np.nan)
    cand[:, 1] = np.where(F.present, F.y + d + ego.length - ego.y, np.nan)
    cand[:, 2] = np.where(F.present & gap_ok & (ego.y > F.rear - d), F.rear - d - ego.y, np.nan)
    cand[:, 3] = np.where(B.present & gap_ok & (ego.rear < B.y + d), B.y + d + ego.length - ego.y, np.nan)
    has = stalled & np.isfinite(cand).any(axis=1)
    pick = np.argmin(np.where(np.isfinite(cand), np.abs(cand), np.inf), axis=1)
    shift = np.where(has, cand[rows, np.minimum(pick, 3)], 0.0)
    v_car = np.where(np.isin(pick, (0, 3)), B.vy, F.vy)
    target = np.where(has, pick + 1, 0)
    if config.plan is not None:  # the lane-change plan aims at the nearest admissible gap of the whole scene
        gap_found, g_shift, g_v = nearest_gap(scene, d, config.gap_min, config.lane_line_x)
        found = gap_found & stalled
        has |= found
        shift, v_car = np.where(found, g_shift, shift), np.where(found, g_v, v_car)
        target = np.where(found, SEEK_TARGETS.index("planned_gap"), target)
        match = _mismatched(scene, a_bc, config, stalled)
        if match.any():  # towards the nearest admissible gap's speed where there is one, else the beside car's
            beside_v = np.where(F.present, F.vy, B.vy)
            shift = np.where(match, np.where(gap_found, g_shift, 0.0), shift)
            v_car = np.where(match, np.where(gap_found, g_v, beside_v), v_car)
            target = np.where(match, SEEK_TARGETS.index("match_speed"), target)
            has |= match
    v_target = v_car + shift / config.seek_horizon
    base = ego.vy
    lo = np.full(n, -config.seek_decel)
    hi = np.full(n, config.seek_accel)
    if acc_prev is not None:
        known = np.isfinite(acc_prev)
        ap = np.where(known, acc_prev, 0.0)
        lo = np.where(known, np.clip(ap - config.seek_jerk, lo, hi), lo)
        hi = np.where(known, np.clip(ap + config.seek_jerk, lo, hi), hi)
    ay = np.clip(base + np.clip(v_target - base, lo, hi), config.ay_bounds[0], config.ay_bounds[1])
    a_ref = a_bc.copy()
    a_ref[:, 1] = np.where(has, ay, a_bc[:, 1])
    has = _ttc_ok(scene, a_ref, a_bc, config.seek_ttc, has)  # a reference that would close in on a car: none
    a_ref[~has] = a_bc[~has]
    if config.seek_lateral > 0.0:
        lat = a_ref.copy()
        lat[:, 0] = np.minimum(a_bc[:, 0], -config.seek_lateral)
        use = _ttc_ok(scene, lat, a_bc, config.seek_ttc, has & _lateral_ok(scene, config))
        a_ref[use, 0] = lat[use, 0]
    if config.plan is not None:
        # a planned merge that must first pass a car beside it (longitudinally within d_safe of the front or
        # back car, its target more than seek_margin away) keeps its lane meanwhile: a lateral reference
        # would make the QP pick the car's longitudinal face and hold the ego beside it at the barrier's
        # distance; and it moves back out to d_safe + seek_margin of lateral clearance (at most seek_lateral
        # per frame) where it is closer beside them: there only the longitudinal faces hold and box it in
        beside = np.zeros(n, bool)
        for car in (F, B):  # longitudinally closer than d_safe to the car: it must be passed first
            lon = np.maximum(car.rear - ego.y, ego.rear - car.y)
            beside |= car.present & (lon < config.d_safe)
        passing = has & beside & (np.abs(shift) > config.seek_margin)
        edge = ego.x - 0.5 * ego.width
        sep = np.minimum(np.where(F.present, edge - (F.x + 0.5 * F.width), np.inf),
                         np.where(B.present, edge - (B.x + 0.5 * B.width), np.inf))
        out = np.clip(d - sep, 0.0, config.seek_lateral)
        a_ref[passing, 0] = np.maximum(a_ref[passing, 0], out[passing])
    return a_ref, has, np.where(has, target, 0), np.where(has, shift, 0.0)

def lateral_hold(scene: Scene, a_bc: np.ndarray, seek: np.ndarray, last_stall: np.ndarray,
                 config: QPFilterConfig) -> np.ndarray:
    """(n,) bool: the merges that keep the lateral reference ``(-seek_lateral, a_bc_y)`` this step.

    A merge that is not seeking (``seek`` (n,) bool) but stalled within ``seek_hold`` frames
    (``last_stall`` (n,) the frame of its last stall, -inf none), moves left more slowly than
    ``seek_lateral`` (``-seek_lateral < a_bc_x < 0``), is not yet in lane 5, and may move laterally
    (:func:`_lateral_ok`, :func:`_ttc_ok`).
    """
    frame = scene.frame.astype(float)
    hold = (~seek & (frame - last_stall <= config.seek_hold) & (a_bc[:, 0] < -1e-9) & (scene.lane != 5)
            & (a_bc[:, 0] > -config.seek_lateral))
    lat = a_bc.copy()
    lat[:, 0] = -config.seek_lateral
    return _ttc_ok(scene, lat, a_bc, config.seek_ttc, hold & _lateral_ok(scene, config))
