"""The parameters of the QP safety filter (feet, frames of 0.1 s), validated on construction."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.errors import ModelError
from safeopt.merge.filters.qp.plan import MergePlan
from safeopt.merge.world.limits import VehicleLimits

__all__ = ["QPFilterConfig"]


@dataclass(frozen=True)
class QPFilterConfig:
    """Parameters of :class:`QPSafetyFilter` (feet, frames of 0.1 s).

    Attributes
    ----------
    d_safe:
        Minimum closest-point distance kept to every present vehicle, ft (default 3.6, 0.3 ft over the
        metrics' 3.3 ft). The defaults of ``d_safe``, ``gamma`` and ``seek_margin`` were chosen by
        ``safeopt sweep examples/sweep_qp.toml`` on the 238 selection merges (training and validation
        merges of the split by merge), never on the 42 test merges (docs/qp_filter.md, section 12).
    gamma:
        Barrier rate in (0, 1]: a margin h may shrink by at most the share gamma per frame. The
        one-step time to reach the row's boundary is at least (1 - gamma)/gamma frames: 15 frames =
        1.5 s (the unsafe-TTC threshold) for 1/16; the default 0.03 gives 32 frames = 3.2 s
        (docs/qp_filter.md, sections 3 and 9).
    gap_min:
        The target-lane gap (rear of the front car minus front of the back car) below which lateral
        progress is blocked, ft (the thesis's delta_gap = 37 ft).
    gap_zone:
        The gap row applies while the ego's left edge is less than this far right of ``lane_line_x``.
    lane_line_x:
        Lateral position of the target lane's right edge, ft (57.15 on US-101).
    ax_bounds, ay_bounds:
        (lo, hi) limits on a_x and a_y, ft/frame (a_x < 0 moves left, towards the mainline).
    rate_limit:
        None, or (dax, day): |a - a_prev| <= (dax, day) per component, ft/frame per frame.
    limits:
        The vehicle limits (:class:`~safeopt.merge.world.limits.VehicleLimits`, by default its cited
        values), or None (no limits). The bounds on a are clipped into the box of displacements
        admissible after the ego's previous one, ``(scene.ego.vx, scene.ego.vy)``
        (:func:`~safeopt.merge.world.limits.step_bounds`; docs/qp_filter.md, "Vehicle limits"), so
        that every action the filter returns, its fallbacks included, is admissible.
    robust_others:
        True (default): each distance row holds for every next position of the other vehicle that its
        limits admit (``limits``: its displacement changes by at most -brake dt^2 .. +accel dt^2
        longitudinally and +-lateral_accel dt^2 laterally from its constant-velocity prediction), by
        subtracting from the row's offset the most it can close on the row's half-plane in one frame
        (docs/qp_filter.md, "Vehicle limits"). False: the others at constant velocity. No effect
        with ``limits=None``.
    robust_rate:
        With ``robust_others``, the share in [0, 1] of the barrier's rate that the worst case over the
        others' admissible motions keeps, per axis of the robust margin: a number (both axes) or the
        pair (lateral, longitudinal). A row asks its worst-case offset for
        ``max(d_safe, required - (1 - rho_lat) m_lat - (1 - rho_lon) m_lon)``, ``required`` the
        constant-velocity barrier's ``d_safe + (1 - gamma) h_now`` and ``m_lat``, ``m_lon`` the lateral
        and longitudinal parts of the robust margin. 0: the worst case keeps ``d_safe`` (the one-step
        guarantee) and the prediction keeps the rate; 1: the worst case keeps the whole rate too, which
        holds the ego ``d_safe + m / gamma`` away from a car moving at its own speed (7.2 ft beside it,
        9.0 ft behind it with the default limits and gamma). Default (0, 1): behind a car that may
        brake at the limit the whole rate (the ego keeps the spare distance to brake with it), beside
        one only the one-step guarantee (a lateral rate as well keeps the ego 7.2 ft right of every
        target-lane car it passes, and it fails to merge). Chosen on the training merges
        (docs/qp_filter.md, "Vehicle limits"). No effect without ``robust_others``.
    weight:
        (w_x, w_y): the diagonal of W.
    soft_penalty:
        rho of the soft QP's slack term ``rho |s|^2``.
    emergency_brake:
        How much the emergency action lowers a_y below the reference (previous action or ego.vy),
        ft/frame, within the bounds (with the default limits, 0.25 exceeds the braking limit's 0.249
        ft/frame^2: the emergency action brakes fully).
    gap_seek:
        Modify the reference action when the filter stalls a merge (docs/qp_filter.md, section 9):
        where BC moves left, the QP's action moves left less, and the binding reason is the gap rule
        or the lateral ("right") face of the target-lane front or back car, the reference's a_y is
        moved towards the nearest admissible gap (:func:`gap_seek_reference`) and the QP is solved
        again around that reference. Off: the minimal correction of a_bc alone.
    seek_horizon:
        Frames over which the reference closes the distance to the chosen gap (v = v_car + shift / T).
    seek_accel, seek_decel:
        Largest change of a_y per frame that the reference asks for, ft/frame^2 (0.0787 and 0.1329:
        nuPlan's 7.87 ft/s^2 acceleration and 13.29 ft/s^2 deceleration comfort limits; half of them
        was measured too: fewer merges, docs/qp_filter.md).
    seek_jerk:
        Largest change of that acceleration per frame, ft/frame^3 (0.01355: nuPlan's 13.55 ft/s^3).
    seek_margin:
        Extra longitudinal clearance, ft, beyond ``d_safe`` of the position the reference aims at
        (behind / ahead of the chosen car; default 4): with 0 the proportional reference approaches
        the boundary itself only asymptotically, so the lateral face keeps binding for many frames.
    seek_lateral:
        Lateral speed, ft/frame, of the lateral reference (default 0.3 = 3 ft/s, inside the recorded
        human steps): on seeking steps ``a_ref_x = min(a_bc_x, -seek_lateral)``; 0 turns the lateral
        reference (and the hold) off. The QP still decides how much of it is admissible.
    seek_hold:
        Frames after a stalled step during which a merge that is no longer stalled is solved around
        ``(-seek_lateral, a_bc_y)`` where BC moves left more slowly than that and the ego is not in
        lane 5 (``info["seek_target"]`` "lateral_hold"): BC's own lateral rate after a stall is often
        too slow to finish before the traffic ends. Default 0: the filter never changes a safe a_bc
        (only stalled steps, whose a_bc is unsafe, get a modified reference). The merge assist
        (:func:`qp_assist_filter_factory`, ``safeopt merge --filters qp-assist``) uses 40 frames = 4 s,
        trading that minimality for fewer failed merges (docs/qp_filter.md section 9). A merge that
        never stalled is never held.
    seek_ttc:
        A lateral reference (seeking or hold) is used only where, with the ego moving at the reference
        and every vehicle at constant velocity, the time to collision with each present vehicle is at
        least ``seek_ttc`` seconds (default 1.5: the metrics' unsafe-TTC threshold) or no shorter than
        with a_bc (0: no check); elsewhere the
        reference's a_x stays a_bc_x (seeking) or there is no hold; a seeking reference whose a_y
        fails the same check is not used (the step keeps the QP around a_bc).
    seek_dv:
        A lateral reference is used only where the target-lane gap is at least ``gap_min`` (or open)
        and the ego's longitudinal speed is within ``seek_dv`` ft/frame of the present target-lane
        front and back cars' (2.5 ft/frame = 25 ft/s).
    plan:
        None (default), or the :class:`~safeopt.merge.filters.qp.plan.MergePlan` of the lane-change
        planner (``safeopt merge --filters qp-merge``): where BC's own lateral rate would not get the
        ego across before the gore, the QP is solved around the planned lateral reference, and gap
        seeking treats that reference as the one to keep (docs/qp_filter.md, section 9b). A safe a_bc is
        then changed on purpose.
    halfplane:
        ``"face"``: each distance row is a face of the vehicle's inflated box (the face that a_bc's next
        position meets best), its barrier margin h the separation from that face; ``"tangent"``: the
        Euclidean tangent of the d-inflated box at the projection of a_bc's next position (oblique at
        corners: a weaker distance row), its barrier margin h the closest-point distance (a stricter
        rate when the ego approaches a corner diagonally). Both guarantee the distance.
    """

    d_safe: float = 3.6
    gamma: float = 0.03
    gap_min: float = 37.0
    gap_zone: float = 3.0
    lane_line_x: float = 57.15
    ax_bounds: tuple[float, float] = (-1.0, 0.5)
    ay_bounds: tuple[float, float] = (0.0, 10.0)
    rate_limit: tuple[float, float] | None = None
    limits: VehicleLimits | None = VehicleLimits()
    robust_others: bool = True
    robust_rate: float | tuple[float, float] = (0.0, 1.0)
    weight: tuple[float, float] = (1.0, 1.0)
    soft_penalty: float = 1e6
    emergency_brake: float = 0.25
    halfplane: str = "face"
    gap_seek: bool = True
    seek_horizon: float = 10.0
    seek_accel: float = 0.0787
    seek_decel: float = 0.1329
    seek_jerk: float = 0.01355
    seek_margin: float = 4.0
    seek_lateral: float = 0.3
    seek_hold: int = 0
    seek_ttc: float = 1.5
    seek_dv: float = 2.5
    plan: MergePlan | None = None

    def __post_init__(self) -> None:
        def positive(name: str, v: float) -> None:
            if not (np.isfinite(v) and v > 0.0):
                raise ModelError(f"QPFilterConfig.{name} must be a positive finite number, got {v!r}")

        positive("d_safe", self.d_safe)
        if not (np.isfinite(self.gamma) and 0.0 < self.gamma <= 1.0):
            raise ModelError(f"QPFilterConfig.gamma must lie in (0, 1], got {self.gamma!r}")
        for name in ("gap_min", "gap_zone", "soft_penalty", "emergency_brake", "seek_horizon", "seek_accel",
                     "seek_decel", "seek_jerk"):
            positive(name, getattr(self, name))
        for name in ("seek_margin", "seek_lateral", "seek_ttc", "seek_dv"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise ModelError(f"QPFilterConfig.{name} must be a finite number >= 0, got {v!r}")
        if isinstance(self.seek_hold, bool) or not isinstance(self.seek_hold, (int, np.integer)) or self.seek_hold < 0:
            raise ModelError(f"QPFilterConfig.seek_hold must be an integer >= 0 (frames), got {self.seek_hold!r}")
        if self.halfplane not in ("face", "tangent"):
            raise ModelError(f"QPFilterConfig.halfplane must be 'face' or 'tangent', got {self.halfplane!r}")
        if not np.isfinite(self.lane_line_x):
            raise ModelError("QPFilterConfig.lane_line_x must be finite")
        for name in ("ax_bounds", "ay_bounds"):
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise ModelError(f"QPFilterConfig.{name} must be finite (lo, hi) with lo <= hi, got {(lo, hi)!r}")
        if self.rate_limit is not None:
            for v in self.rate_limit:
                positive("rate_limit", v)
        for v in self.weight:
            positive("weight", v)
        if not isinstance(self.robust_others, (bool, np.bool_)):
            raise ModelError(f"QPFilterConfig.robust_others must be True or False, got {self.robust_others!r}")
        rates = self.robust_rate if isinstance(self.robust_rate, (tuple, list)) else (self.robust_rate,) * 2
        if len(rates) != 2 or any(isinstance(r, (bool, np.bool_)) or not isinstance(r, (int, float, np.integer,
                                  np.floating)) or not (0.0 <= r <= 1.0) for r in rates):
            raise ModelError("QPFilterConfig.robust_rate must be a number in [0, 1] or a pair of them (lateral, "
                             f"longitudinal), got {self.robust_rate!r}")
        if self.plan is not None and not isinstance(self.plan, MergePlan):
            raise ModelError("QPFilterConfig.plan must be a MergePlan or None (no lane-change plan), got "
                             f"{type(self.plan).__name__}")
        if self.limits is not None and not isinstance(self.limits, VehicleLimits):
            raise ModelError("QPFilterConfig.limits must be a VehicleLimits or None (no vehicle limits), got "
                             f"{type(self.limits).__name__}")

    @property
    def robust_rates(self) -> tuple[float, float]:
        """``robust_rate`` as the pair (lateral, longitudinal)."""
        r = self.robust_rate
        return (float(r[0]), float(r[1])) if isinstance(r, (tuple, list)) else (float(r), float(r))

