"""The driving world: every vehicle of the recording as a track with one identity and one size.

- :mod:`~safeopt.merge.world.tracks`: the tracks, built once from the processed files (identity,
  sizes, the ego's own car after its recording, leaders and followers);
- :mod:`~safeopt.merge.world.traffic`: one batch of episodes' vehicles, in the traffic modes
  ``replay`` (every vehicle where it was recorded) and ``closed`` (boundary entry, IDM past the
  recording and where a vehicle reacts, until the gore);
- :mod:`~safeopt.merge.world.motion` and :mod:`~safeopt.merge.world.idm`: how the vehicles move;
- :mod:`~safeopt.merge.world.nearby`: who is where relative to the ego (roles, the filter's scene);
- :mod:`~safeopt.merge.world.entry`: a closed-world vehicle's lead-in from the upstream edge;
- :mod:`~safeopt.merge.world.fill`, :mod:`~safeopt.merge.world.lane5` and
  :mod:`~safeopt.merge.world.density`: the closed world's synthetic lane-5 traffic, the planned
  file run it is placed on, and the audit of the lane's density;
- :mod:`~safeopt.merge.world.limits`: the kinematic limits (:class:`VehicleLimits`), the box of
  admissible next displacements (:func:`step_bounds`) and the nearest admissible one
  (:func:`admissible_step`).
"""

from safeopt.merge.world.limits import (
    LIMIT_NAMES,
    VehicleLimits,
    admissible_step,
    limit_violations,
    step_bounds,
)
from safeopt.merge.world.tracks import KIND_LANE5, KIND_MERGING, TrackAudit, Tracks, build_tracks

__all__ = ["LIMIT_NAMES", "VehicleLimits", "admissible_step", "limit_violations", "step_bounds",
           "Tracks", "TrackAudit", "build_tracks", "KIND_MERGING", "KIND_LANE5"]
