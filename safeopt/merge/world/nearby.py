"""Who is where relative to whom: the ego's roles (front, back, leader, follower), the nearby set
given to the filters, and every vehicle's leader (for IDM).

Every function works on (n, K) arrays of one state of n episodes' worlds (absent vehicles masked)
and the (n,) ego; positions are front centres in ft (:mod:`safeopt.merge.scene`).
"""

from __future__ import annotations

import numpy as np

from safeopt.merge.geometry import box_distance
from safeopt.merge.scene import VehicleBatch

__all__ = ["TARGET_LANE_X_FT", "LEADER_LOOKAHEAD", "ego_roles", "select_nearby", "leaders"]

#: Lateral band of the target lane's cars (the data's definition of the front and back cars), ft.
TARGET_LANE_X_FT = (50.0, 59.0)
#: How many vehicles ahead (in order of Local_Y) :func:`leaders` looks at for one in the same lane.
LEADER_LOOKAHEAD = 8


def _lateral_overlap(ax, aw, bx, bw) -> np.ndarray:
    return np.abs(ax - bx) < 0.5 * (aw + bw)


def _argbest(score: np.ndarray, mask: np.ndarray, *, largest: bool) -> np.ndarray:
    """(n,) column of the smallest (largest) score where mask, -1 where none."""
    s = np.where(mask, score if not largest else -score, np.inf)
    j = np.argmin(s, axis=1) if s.shape[1] else np.zeros(s.shape[0], int)
    return np.where(np.isfinite(s.min(axis=1, initial=np.inf)), j, -1)


def ego_roles(ego: VehicleBatch, veh: VehicleBatch) -> dict[str, np.ndarray]:
    """(n,) columns of ``veh`` (n, K) in each role, -1 where none.

    ``front``/``back``: the target-lane car (x in :data:`TARGET_LANE_X_FT`) with the smallest front
    position at or ahead of the ego's front / the largest one behind it (as the data defines the front
    and yielding cars); ``leader``/``follower``: the nearest vehicle ahead / behind whose box overlaps
    the ego's laterally (the ego's own lane).
    """
    p = veh.present
    ey = ego.y[:, None]
    band = p & (veh.x > TARGET_LANE_X_FT[0]) & (veh.x < TARGET_LANE_X_FT[1])
    lane = p & _lateral_overlap(ego.x[:, None], ego.width[:, None], veh.x, veh.width)
    return {
        "front": _argbest(veh.y, band & (veh.y >= ey), largest=False),
        "back": _argbest(veh.y, band & (veh.y < ey), largest=True),
        "leader": _argbest(veh.y, lane & (veh.y > ey), largest=False),
        "follower": _argbest(veh.y, lane & (veh.y <= ey), largest=True),
    }


def select_nearby(ego: VehicleBatch, veh: VehicleBatch, roles: dict[str, np.ndarray], *, k: int,
                  radius_ft: float) -> tuple[np.ndarray, np.ndarray]:
    """The columns of ``veh`` (n, K) shown to the filters: (n, k) indices (-1 padding) and (n,) distances.

    The role vehicles first, then every other present vehicle whose box is within ``radius_ft`` of
    the ego's, closest first, at most k in all. Returns ``(columns (n, k), distance (n, K))``.
    """
    n, K = veh.x.shape
    d = box_distance(ego.as_column(), veh)
    score = np.where(d <= radius_ft, d, np.inf)
    rows = np.arange(n)
    for j in roles.values():
        has = j >= 0
        score[rows[has], j[has]] = -1.0
    return _first_k(score, k), d


def _first_k(score: np.ndarray, k: int) -> np.ndarray:
    """(n, k) per row, the columns of the k smallest finite scores in ascending order, ties by column
    (a stable argsort's first k), -1 padding. Sorts the finite entries only (a few per row of K)."""
    n = score.shape[0]
    chosen = np.full((n, k), -1)
    i, j = np.nonzero(np.isfinite(score))
    if i.size == 0:
        return chosen
    by = np.lexsort((j, score[i, j], i))  # row, then score, then column
    i, j = i[by], j[by]
    start = np.searchsorted(i, np.arange(n))
    rank = np.arange(i.size) - start[i]
    keep = rank < k
    chosen[i[keep], rank[keep]] = j[keep]
    return chosen


def leaders(x, y, length, width, present) -> tuple[np.ndarray, np.ndarray]:
    """Each vehicle's leader among (n, M) vehicles: the nearest one ahead (larger front position) whose
    box overlaps its own laterally, among the next :data:`LEADER_LOOKAHEAD` in order of Local_Y.

    Returns ``(leader (n, M) column, -1 where none; gap (n, M) = leader's rear - own front, ft, inf
    where none)``.
    """
    n, M = x.shape
    lead = np.full((n, M), -1)
    gap = np.full((n, M), np.inf)
    key = np.where(present, y, np.inf)
    order = np.argsort(key, axis=1, kind="stable")
    m = int(present.sum(axis=1).max()) if n else 0  # absent vehicles sort last: only the first m matter
    L = min(LEADER_LOOKAHEAD, m - 1)
    if L <= 0:
        return lead, gap
    order = order[:, :m]
    rows = np.arange(n)[:, None]
    sx, sy, sl, sw, sp = (a[rows, order] for a in (x, y, length, width, present))
    pos = np.arange(m)[None, :, None] + np.arange(1, L + 1)[None, None, :]
    ok_pos = pos < m
    pc = np.minimum(pos, m - 1)
    r3 = rows[:, :, None]
    cx, cy, cw, cp, cl = sx[r3, pc], sy[r3, pc], sw[r3, pc], sp[r3, pc], sl[r3, pc]
    hit = (ok_pos & cp & sp[:, :, None] & (cy > sy[:, :, None])
           & (np.abs(sx[:, :, None] - cx) < 0.5 * (sw[:, :, None] + cw)))
    first = np.argmax(hit, axis=2)
    found = hit.any(axis=2)
    pick = np.take_along_axis(np.broadcast_to(pc, hit.shape), first[:, :, None], axis=2)[:, :, 0]
    lead_sorted = np.where(found, order[rows, pick], -1)
    gap_sorted = np.where(found, np.take_along_axis(cy - cl, first[:, :, None], axis=2)[:, :, 0] - sy, np.inf)
    lead[rows, order] = lead_sorted
    gap[rows, order] = gap_sorted
    return lead, gap
