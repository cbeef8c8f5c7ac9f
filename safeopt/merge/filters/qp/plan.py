"""Lane-change planning: the reference of a merge that BC would leave on the ramp (docs/qp_filter.md, 9b).

The gore (Local_Y 1344.5 ft) ends the ramp. From the ego's position and speed the filter knows how
much time is left before it gets there, and how far it still has to move laterally. Where BC's own
lateral rate would not get it across in that time, the reference moves across at the rate the
remaining time asks for (times a safety factor, within the lateral bound): a merge urgency that grows
as the time to the gore shrinks. The QP is then solved around that reference, so that its rows still
certify every step's safety; a reference the QP blocks beside a target-lane car is handed on to gap
seeking (:func:`~safeopt.merge.filters.qp.seek.gap_seek_reference`), which adjusts the speed towards a
gap (drop behind the back car, match the front car).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.errors import ModelError
from safeopt.merge.data import GORE_Y_FT, LANE5_CENTRE_FT
from safeopt.merge.scene import Scene
from safeopt.merge.world.limits import LANE_WIDTH_FT

__all__ = ["MergePlan", "nearest_gap", "plan_reference", "LANE5_LEFT_LINE_FT"]

#: The left line of lane 5, ft (its measured centre minus half a lane): a vehicle left of it is in lane 4
#: (a lane-4 lead-in, docs/merging.md) and splits no lane-5 gap.
LANE5_LEFT_LINE_FT = LANE5_CENTRE_FT - 0.5 * LANE_WIDTH_FT


@dataclass(frozen=True)
class MergePlan:
    """Parameters of the lane-change plan (feet, frames of 0.1 s). ``reserve``, ``gain`` and
    ``lateral_rate`` were selected by ``safeopt sweep examples/sweep_qp_merge.toml`` (config
    50935439f9ff6900; on the closed world whose cars follow lead-outs within the vehicle limits, on top of
    the QP parameters that ``examples/sweep_qp.toml`` chose) on the 238 selection merges of the split by
    merge, seed 0 (training and validation merges, both traffic modes; docs/qp_filter.md, section 12);
    the 42 test merges were not used to choose them.

    Attributes
    ----------
    gore_y:
        Local_Y of the gore, ft: a merge must be complete before the ego's front reaches it.
    target_x:
        Lateral position the plan moves the ego's front centre towards, ft (52.7: the centre of lane 5,
        :data:`~safeopt.merge.data.LANE5_CENTRE_FT`;
        the merge itself completes at the lane line, 57.15).
    reserve:
        Frames kept in hand before the gore: the plan asks to be across ``reserve`` frames before the
        ego would reach it at its present speed.
    gain:
        Safety factor on the required lateral rate: the reference moves ``gain`` times faster than the
        rate that would arrive exactly at the deadline (so a gap that closes on the way leaves time).
    min_speed:
        Speed floor of the time-to-gore estimate, ft/frame (a nearly stopped ego is not given unlimited
        time).
    lateral_rate:
        Largest lateral speed the reference asks for, ft/frame (the QP's own bounds and the vehicle
        limits' lateral speed and acceleration are applied on top: the action is always admissible).
    """

    gore_y: float = GORE_Y_FT
    target_x: float = LANE5_CENTRE_FT
    reserve: float = 20.0
    gain: float = 1.5
    min_speed: float = 1.0
    lateral_rate: float = 1.0

    def __post_init__(self) -> None:
        for name in ("gore_y", "target_x", "reserve", "gain", "min_speed", "lateral_rate"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
                raise ModelError(f"MergePlan.{name} must be a finite number, got {v!r}")
        for name in ("gain", "min_speed", "lateral_rate"):
            if getattr(self, name) <= 0.0:
                raise ModelError(f"MergePlan.{name} must be > 0, got {getattr(self, name)!r}")
        if self.reserve < 0.0:
            raise ModelError(f"MergePlan.reserve must be >= 0 frames, got {self.reserve!r}")


def plan_reference(scene: Scene, a_bc: np.ndarray, plan: MergePlan, lane_line_x: float):
    """The planned reference of the n merges of ``scene``.

    For an ego not yet in lane 5 (``scene.lane != 5`` and front centre ``x >= lane_line_x``), with
    ``dx = x - target_x`` ft still to go and ``T = (gore_y - y) / max(vy, min_speed)`` frames to the
    gore at its present speed (``vy = scene.ego.vy``, its last displacement), the rate that arrives
    ``reserve`` frames early is ``r = dx / max(T - reserve, 1)`` ft/frame. Where BC moves left more
    slowly than that (``-a_bc_x < r``), the reference is ``(-min(gain r, lateral_rate), a_bc_y)``
    (never slower than BC's own lateral rate).

    Returns ``(a_ref (n, 2), urgent (n,) bool, rate (n,) ft/frame)``: ``urgent`` where the reference
    differs from ``a_bc``, ``rate`` the required rate ``r`` (0 in lane 5 or past the gore).
    """
    e = scene.ego
    on_ramp = (scene.lane != 5) & (e.x >= lane_line_x) & (e.y < plan.gore_y)
    dx = np.maximum(e.x - plan.target_x, 0.0)
    frames = (plan.gore_y - e.y) / np.maximum(e.vy, plan.min_speed)
    rate = np.where(on_ramp, dx / np.maximum(frames - plan.reserve, 1.0), 0.0)
    want = np.minimum(plan.gain * rate, plan.lateral_rate)
    urgent = on_ramp & (-a_bc[:, 0] < rate) & (want > 0.0)
    a_ref = a_bc.copy()
    a_ref[:, 0] = np.where(urgent, np.minimum(a_bc[:, 0], -want), a_bc[:, 0])
    return a_ref, urgent, rate


def nearest_gap(scene: Scene, clearance: float, gap_min: float, lane_line_x: float):
    """The nearest admissible gap between two consecutive target-lane cars of each merge's scene.

    Target-lane cars: the present vehicles of ``scene.nearby`` whose front centre is left of
    ``lane_line_x`` and right of lane 5's left line (:data:`LANE5_LEFT_LINE_FT`: a lane-4 car beside a
    lane-5 gap does not split it). A gap (rear of the car ahead minus front of the car behind, ft) is admissible when
    it is at least ``max(gap_min, L_e + 2 clearance)`` long (``L_e`` the ego's length): the ego fits with
    ``clearance`` ft to either car. The ego's front is aimed at the nearest point of
    ``[behind.y + clearance + L_e, ahead.rear - clearance]``. Open ends (beyond the first or last car
    seen) are not counted: the scene does not show what lies past them.

    Returns ``(found (n,) bool, shift (n,) ft, v_gap (n,) ft/frame)``: ``shift`` the move of the ego's
    front (0 inside the gap), ``v_gap`` the speed of the car ahead of the gap; 0 where none is found.
    """
    nb, e = scene.nearby, scene.ego
    n, k = nb.x.shape
    if k < 2:
        return np.zeros(n, bool), np.zeros(n), np.zeros(n)
    lane5 = nb.present & (nb.x < lane_line_x) & (nb.x >= LANE5_LEFT_LINE_FT)
    order = np.argsort(np.where(lane5, nb.y, np.inf), axis=1)  # lane-5 cars first, from the back
    take = lambda a: np.take_along_axis(a, order, axis=1)  # noqa: E731
    ok, y, rear, vy = take(lane5), take(nb.y), take(nb.rear), take(nb.vy)
    pair = ok[:, :-1] & ok[:, 1:]  # (behind j, ahead j + 1)
    gap = rear[:, 1:] - y[:, :-1]
    fits = pair & (gap >= np.maximum(gap_min, e.length + 2.0 * clearance)[:, None])
    lo = y[:, :-1] + clearance + e.length[:, None]
    hi = rear[:, 1:] - clearance
    target = np.clip(e.y[:, None], lo, np.maximum(lo, hi))
    shift = np.where(fits, target - e.y[:, None], np.inf)
    best = np.argmin(np.abs(shift), axis=1)
    rows = np.arange(n)
    found = fits[rows, best]
    return found, np.where(found, shift[rows, best], 0.0), np.where(found, vy[:, 1:][rows, best], 0.0)
