"""A track's records on every frame between its first and its last (the one densification that the
closed world's episodes, its lead-ins and the lane-5 fill share)."""

from __future__ import annotations

import numpy as np

from safeopt.merge.kinematics import smoothed_velocity
from safeopt.merge.world.tracks import Tracks

__all__ = ["dense_track", "track_plans"]


def dense_track(tracks: Tracks, t: int):
    """Track ``t`` on every frame from its first record to its last: ``(f, grid, x, y, vy)``, with
    ``f`` the recorded frames, ``grid`` every frame between, ``x`` and ``y`` (ft) linear across holes,
    and ``vy`` the smoothed forward velocity (ft/frame; where it is undefined, the track's first
    recorded speed). The one densification the closed world (lead-ins, episodes) and the fill share."""
    s = slice(tracks.offsets[t], tracks.offsets[t + 1])
    f = tracks.frame[s]
    grid = np.arange(f[0], f[-1] + 1)
    x, y = np.interp(grid, f, tracks.x[s]), np.interp(grid, f, tracks.y[s])
    vy = smoothed_velocity(y)
    vy = np.where(np.isnan(vy), 0.1 * float(tracks.speed[s][0]), vy)
    return f, grid, x, y, vy


def track_plans(tracks: Tracks, ids: np.ndarray, lead):
    """Per recorded track of ``ids``, its closed-world plan up to its last record: its lead-in
    (``lead``, a :class:`~safeopt.merge.world.entry.LeadIns`), then its records (:func:`dense_track`).
    Returns ``(first, last, offset, (x, y, vy))``: (M,) first planned frame (NGSIM), last record's
    frame, offset into the flat x, y (ft) and vy (ft/frame) arrays (one trailing zero each)."""
    first, last, off, xs, ys, vs = [], [], [], [], [], []
    pos = 0
    for t in ids:
        f, grid, x, y, vy = dense_track(tracks, t)
        o, n = lead.offset[t], lead.length[t]
        xs.append(np.concatenate([lead.x[o:o + n], x]))
        ys.append(np.concatenate([lead.y[o:o + n], y]))
        vs.append(np.concatenate([lead.vy[o:o + n], vy]))
        first.append(int(f[0]) - n)
        last.append(int(f[-1]))
        off.append(pos)
        pos += n + grid.size
    cat = [np.concatenate(a + [np.zeros(1)]) for a in (xs, ys, vs)]
    return np.array(first, int), np.array(last, int), np.array(off, int), cat
