"""Who is where relative to whom: the ego's roles (front, back, leader, follower), the nearby set
given to the filters, and every vehicle's leader (for IDM).

Every function works on (n, K) arrays of one state of n episodes' worlds (absent vehicles masked)
and the (n,) ego; positions are front centres in ft (:mod:`safeopt.merge.scene`).
"""

from __future__ import annotations

import numpy as np

from safeopt.merge.geometry import box_distance
from safeopt.merge.scene import VehicleBatch
from safeopt.merge.world.traffic import LANE_WIDTH_FT, lane_left_line

__all__ = ["TARGET_LANE_X_FT", "LEADER_LOOKAHEAD", "LANE_INTRUSION_FT", "same_lane",
           "ego_roles", "select_nearby", "leaders"]

#: Lateral band of the target lane's cars (the data's definition of the front and back cars), ft.
TARGET_LANE_X_FT = (50.0, 59.0)
#: How many vehicles ahead (in order of Local_Y) :func:`leaders` looks at for one in the same lane.
LEADER_LOOKAHEAD = 8
#: A vehicle occupies another car's lane when its box reaches more than this far into that car's lane
#: strip, ft. One foot: a car keeping its 12 ft lane with a 6-7 ft box has 2.5-3 ft of room on each
#: side, so its box crosses the line by more than 1 ft only when its centre is 3.5-4 ft off the
#: lane centre, i.e. when it is changing lanes. Chosen from that geometry, before any run.
LANE_INTRUSION_FT = 1.0


def _lateral_overlap(ax, aw, bx, bw) -> np.ndarray:
    return np.abs(ax - bx) < 0.5 * (aw + bw)


def same_lane(fx, fw, lx, lw) -> np.ndarray:
    """Lane occupancy: whether a vehicle at lateral position ``lx`` (box width ``lw``) is in the lane of
    a car at ``fx`` (width ``fw``), i.e. a candidate leader of that car (and the car a candidate
    follower of it). True where the boxes overlap laterally, or where the vehicle's box reaches more
    than :data:`LANE_INTRUSION_FT` into the 12 ft strip of the lane the car's centre is in (the grid of
    :func:`~safeopt.merge.world.traffic.lane_left_line`; lane 5: 46.7-58.7 ft, its right edge the lane
    line at 58.7 ft): a driver yields to any vehicle that occupies part of their lane, e.g. a merging car
    straddling the line. Broadcastable arrays, ft; returns bool."""
    lo = lane_left_line(fx)
    intrusion = np.minimum(lx + 0.5 * lw, lo + LANE_WIDTH_FT) - np.maximum(lx - 0.5 * lw, lo)
    return _lateral_overlap(fx, fw, lx, lw) | (intrusion > LANE_INTRUSION_FT)


def _best_per_row(n: int, i: np.ndarray, j: np.ndarray, score: np.ndarray) -> np.ndarray:
    """(n,) for pairs (row i, column j, score): the column of each row's smallest score (ties: the
    smallest column), -1 for a row without pairs."""
    out = np.full(n, -1)
    if i.size:
        by = np.lexsort((j, score, i))
        i, j = i[by], j[by]
        first = np.r_[True, i[1:] != i[:-1]]
        out[i[first]] = j[first]
    return out


def _present_pairs(veh: VehicleBatch) -> tuple[np.ndarray, np.ndarray]:
    """(row, column) of every present vehicle of an (n, K) batch: the few the step works on."""
    return np.nonzero(veh.present)


def ego_roles(ego: VehicleBatch, veh: VehicleBatch) -> dict[str, np.ndarray]:
    """(n,) columns of ``veh`` (n, K) in each role, -1 where none.

    ``front``/``back``: the target-lane car (x in :data:`TARGET_LANE_X_FT`) with the smallest front
    position at or ahead of the ego's front / the largest one behind it (as the data defines the front
    and yielding cars); ``leader``/``follower``: the nearest vehicle ahead / behind in the ego's own
    lane by lane occupancy, the same relation as :func:`leaders` (:func:`same_lane`): the leader is a
    vehicle ahead whose box overlaps the ego's or occupies the ego's lane, the follower a vehicle
    behind that the ego's box overlaps or whose lane the ego occupies (the car that sees the ego as
    its leader). Equal positions: the first column.
    """
    n = veh.n
    i, j = _present_pairs(veh)
    x, y, w, ey = veh.x[i, j], veh.y[i, j], veh.width[i, j], ego.y[i]
    band = (x > TARGET_LANE_X_FT[0]) & (x < TARGET_LANE_X_FT[1])
    ex, ew = ego.x[i], ego.width[i]

    def best(mask, score):
        return _best_per_row(n, i[mask], j[mask], score[mask])

    return {
        "front": best(band & (y >= ey), y),
        "back": best(band & (y < ey), -y),
        "leader": best(same_lane(ex, ew, x, w) & (y > ey), y),
        "follower": best(same_lane(x, w, ex, ew) & (y <= ey), -y),
    }


def select_nearby(ego: VehicleBatch, veh: VehicleBatch, roles: dict[str, np.ndarray], *, k: int,
                  radius_ft: float) -> tuple[np.ndarray, np.ndarray]:
    """The columns of ``veh`` (n, K) shown to the filters: (n, k) indices (-1 padding) and (n,) distances.

    The role vehicles first, then every other present vehicle whose box is within ``radius_ft`` of
    the ego's, closest first, at most k in all. Returns ``(columns (n, k), distance (n, K))``.
    """
    n, K = veh.x.shape
    d = np.full((n, K), np.inf)
    i, j = _present_pairs(veh)
    d[i, j] = box_distance(ego.take(i), veh.at(i, j))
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
    """Each vehicle's leader among (n, M) vehicles: the nearest one ahead (larger front position) in its
    lane by lane occupancy (:func:`same_lane`: its box overlaps the vehicle's laterally or reaches more
    than :data:`LANE_INTRUSION_FT` into the vehicle's lane strip), among the next
    :data:`LEADER_LOOKAHEAD` in order of Local_Y (equal positions in column order).

    Returns ``(leader (n, M) column, -1 where none; gap (n, M) = leader's rear - own front, ft, inf
    where none)``. Only the present vehicles are sorted and compared (a few of the n x M).
    """
    n, M = x.shape
    lead = np.full((n, M), -1)
    gap = np.full((n, M), np.inf)
    i, j = np.nonzero(present)
    if i.size < 2:
        return lead, gap
    by = np.lexsort((j, y[i, j], i))  # row, then Local_Y, then column: each row's vehicles in order
    i, j = i[by], j[by]
    sx, sy, sl, sw = x[i, j], y[i, j], length[i, j], width[i, j]
    found = np.zeros(i.size, bool)
    pick = np.zeros(i.size, int)
    for step in range(1, LEADER_LOOKAHEAD + 1):  # the L next vehicles of the same row, nearest first
        q = np.flatnonzero(~found[:-step])
        c = q + step
        keep = (i[c] == i[q]) & (sy[c] > sy[q])  # cheap tests first, the lane test on the few left
        q, c = q[keep], c[keep]
        hit = same_lane(sx[q], sw[q], sx[c], sw[c])
        pick[q[hit]] = c[hit]
        found[q[hit]] = True
    f = np.flatnonzero(found)
    lead[i[f], j[f]] = j[pick[f]]
    gap[i[f], j[f]] = sy[pick[f]] - sl[pick[f]] - sy[f]
    return lead, gap
