"""A track's records on every frame between its first and its last (the one densification that the
closed world's episodes, its lead-ins and the lane-5 fill share)."""

from __future__ import annotations

import numpy as np

from safeopt.merge.kinematics import smoothed_velocity
from safeopt.merge.world.tracks import Tracks

__all__ = ["dense_track"]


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
