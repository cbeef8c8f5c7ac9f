"""The car-following model of the closed world: the **ACC model** of Kesting, Treiber & Helbing (2010),
the Improved Intelligent Driver Model (IIDM) blended with the constant-acceleration heuristic (CAH), in
feet and seconds, held to the vehicle limits of :mod:`safeopt.merge.world.limits` like every other
vehicle of the world.

Why not the plain IDM (Treiber, Hennecke & Helbing 2000): two of its properties collapse a congested
merge lane that reacts to merging cars (traced in ``docs/merging.md``, "The lane that slowed down").

- Its steady state at a gap s is below the speed that s0 + v T allows, and it reaches the desired speed
  v0 only at an infinite gap (the factor 1 - (v / v0)^4). With a desired speed near the car's current
  speed, every car with a leader brakes, the car behind it then brakes too, and a platoon loses speed
  without end. The IIDM's steady state is exactly the gap s0 + v T for every v < v0 (Treiber & Kesting,
  *Traffic Flow Dynamics*, Springer 2013, section 11.3.4), the spacing the closed world's lead-ins and
  lead-outs are planned at.
- It brakes at full force when a car cuts in closer than its desired gap even when that car is faster
  and pulling away (a merge, exactly). The CAH asks what braking a collision actually requires if the
  leader keeps its acceleration; the ACC model brakes by the IIDM only as far as that requires, and
  otherwise comfortably (coolness c = 0.99: Kesting, Treiber & Helbing, "Enhanced intelligent driver
  model to access the impact of driving strategies on traffic capacity", Phil. Trans. R. Soc. A 368,
  4585-4605 (2010), eq. 2.4-2.6).

The desired speed v0 is the speed a driver keeps on a free road: the legal top speed of US-101 (65 mph,
the limits' ``max_speed``); the congestion of the recording comes from the gaps, not from v0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.errors import ModelError
from safeopt.merge.world.limits import VehicleLimits, admissible_step

__all__ = ["IDMParams", "idm_acceleration", "idm_step"]

_FT_PER_M = 1.0 / 0.3048
#: A change of IDM's step below this (ft/frame) is rounding, not a saturation by the limits.
_ROUNDING_FT = 1e-9
#: The smallest gap the model divides by, ft (a leader whose rear is level with the car's front or behind it).
_MIN_GAP_FT = 0.1


@dataclass(frozen=True)
class IDMParams:
    """Car-following parameters of the ACC model (IIDM + CAH), in feet and seconds.

    Source: Treiber, Hennecke & Helbing, "Congested traffic states in empirical observations and
    microscopic simulations", Phys. Rev. E 62, 1805 (2000), Table I (highway): safe time headway
    T = 1.6 s, minimum gap s0 = 2 m, maximum acceleration a = 0.73 m/s^2, comfortable deceleration
    b = 1.67 m/s^2, exponent delta = 4; coolness c = 0.99 from Kesting, Treiber & Helbing (2010)
    (``coolness=0`` gives the IIDM alone). ``desired_speed_ft_s``: the free-road desired speed v0 of
    every car the model drives, by default the legal top speed (65 mph = 95.33 ft/s, as
    :class:`~safeopt.merge.world.limits.VehicleLimits`' ``max_speed``; the paper's 120 km/h is above it).

    ``limits``: the vehicle limits every driven car obeys (:class:`~safeopt.merge.world.limits.VehicleLimits`,
    by default the ego's cited values; None: unbounded but for ``max_brake_ft_s2``).
    :func:`idm_step` moves a car by the nearest admissible displacement to the model's, so it never
    brakes harder than ``limits.brake`` (0.774 g) nor changes lanes faster than the lateral limits allow.
    ``max_brake_ft_s2`` bounds the deceleration the model itself asks for; by default the limits' braking
    (0.774 g = 24.90 ft/s^2).
    """

    time_headway_s: float = 1.6
    min_gap_ft: float = 2.0 * _FT_PER_M
    max_acc_ft_s2: float = 0.73 * _FT_PER_M
    comfort_dec_ft_s2: float = 1.67 * _FT_PER_M
    delta: float = 4.0
    coolness: float = 0.99
    desired_speed_ft_s: float = 65.0 * 5280.0 / 3600.0
    max_brake_ft_s2: float = VehicleLimits().brake
    limits: VehicleLimits | None = VehicleLimits()

    def __post_init__(self) -> None:
        if self.limits is not None and not isinstance(self.limits, VehicleLimits):
            raise ModelError(f"IDMParams.limits must be a VehicleLimits or None, got {type(self.limits).__name__}")
        if not (np.isfinite(self.max_brake_ft_s2) and self.max_brake_ft_s2 > 0.0):
            raise ModelError(f"IDMParams.max_brake_ft_s2 must be positive and finite, got {self.max_brake_ft_s2!r}")
        if not (np.isfinite(self.desired_speed_ft_s) and self.desired_speed_ft_s > 0.0):
            raise ModelError("IDMParams.desired_speed_ft_s (the free-road desired speed) must be positive and "
                             f"finite, got {self.desired_speed_ft_s!r}")
        if not 0.0 <= self.coolness < 1.0:
            raise ModelError(f"IDMParams.coolness must be in [0, 1) (0: the IIDM alone), got {self.coolness!r}")

    @property
    def v0(self) -> float:
        """The desired speed every driven car keeps on a free road, ft/s: ``desired_speed_ft_s``,
        at most the limits' top speed."""
        top = np.inf if self.limits is None else self.limits.max_speed
        return float(min(self.desired_speed_ft_s, top))

    def desired_gap(self, v: np.ndarray, dv: np.ndarray) -> np.ndarray:
        """s*(v, dv) = s0 + v T + v dv / (2 sqrt(a b)), ft; v, dv (= v - v_leader) in ft/s."""
        root_ab = np.sqrt(self.max_acc_ft_s2 * self.comfort_dec_ft_s2)
        s = self.min_gap_ft + v * self.time_headway_s + v * dv / (2.0 * root_ab)
        return np.maximum(s, self.min_gap_ft)


def _iidm(p: IDMParams, v, v0, gap, v_lead) -> np.ndarray:
    """The IIDM's acceleration (Treiber & Kesting 2013, eq. 11.26-11.27), ft/s^2; gap inf: free road."""
    a, b = p.max_acc_ft_s2, p.comfort_dec_ft_s2
    v0 = np.maximum(v0, 1e-6)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        z = np.where(np.isfinite(gap), p.desired_gap(v, v - v_lead) / np.maximum(gap, _MIN_GAP_FT), 0.0)
        slow = v <= v0
        free = np.where(slow, a * (1.0 - (v / v0) ** p.delta),
                        -b * (1.0 - (v0 / np.maximum(v, 1e-6)) ** (a * p.delta / b)))
        below = np.where(free > 0.0, free * (1.0 - z ** (2.0 * a / np.where(free > 0.0, free, 1.0))), 0.0)
        return np.where(slow, np.where(z >= 1.0, a * (1.0 - z ** 2), below),
                        np.where(z >= 1.0, free + a * (1.0 - z ** 2), free))


def _cah(p: IDMParams, v, gap, v_lead, a_lead) -> np.ndarray:
    """The constant-acceleration heuristic (Kesting, Treiber & Helbing 2010, eq. 2.4), ft/s^2: the
    braking that avoids a collision if the leader keeps its acceleration (at most a)."""
    al = np.minimum(a_lead, p.max_acc_ft_s2)
    s = np.maximum(gap, _MIN_GAP_FT)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        den = v_lead ** 2 - 2.0 * s * al
        # the leader stops before the gap closes; den = 0 (a stopped leader that does not accelerate) is
        # the limit of the other branch
        stops_first = (v_lead * (v - v_lead) <= -2.0 * s * al) & (den > 0.0)
        one = v ** 2 * al / np.where(stops_first, den, 1.0)
        two = al - np.maximum(v - v_lead, 0.0) ** 2 / (2.0 * s)
        return np.where(np.isfinite(gap), np.where(stops_first, one, two), np.inf)


def idm_acceleration(p: IDMParams, v: np.ndarray, v0: np.ndarray, gap: np.ndarray, v_lead: np.ndarray,
                     a_lead: np.ndarray | None = None) -> np.ndarray:
    """The ACC model's acceleration (module docstring), ft/s^2, clipped below at ``-max_brake_ft_s2``:
    the IIDM's where it brakes less than the CAH requires, else (1 - c) a_IIDM + c [a_CAH + b tanh((a_IIDM
    - a_CAH) / b)]. Arrays of one shape: speed ``v``, desired speed ``v0``, leader speed ``v_lead``
    (ft/s), ``gap`` (leader's rear - own front, ft; inf: free road), ``a_lead`` the leader's
    acceleration (ft/s^2; None: 0, a leader keeping its speed)."""
    v, gap, v_lead = (np.asarray(q, float) for q in (v, gap, v_lead))
    a_lead = np.zeros_like(v) if a_lead is None else np.asarray(a_lead, float)
    a_iidm = _iidm(p, v, np.asarray(v0, float), gap, v_lead)
    acc = a_iidm
    if p.coolness > 0.0:
        a_cah = _cah(p, v, gap, v_lead, a_lead)
        b, c = p.comfort_dec_ft_s2, p.coolness
        with np.errstate(invalid="ignore", over="ignore"):
            blend = (1.0 - c) * a_iidm + c * (a_cah + b * np.tanh((a_iidm - a_cah) / b))
        acc = np.where((a_iidm >= a_cah) | ~np.isfinite(a_cah), a_iidm, blend)
    return np.maximum(acc, -p.max_brake_ft_s2)


def idm_step(p: IDMParams, prev_step: np.ndarray, lateral: np.ndarray, v0: np.ndarray, gap: np.ndarray,
             v_lead: np.ndarray, frame_s: float = 0.1, a_lead: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """One frame of the car-following model with lane keeping, held to the vehicle limits.

    ``prev_step`` (m, 2): each car's previous displacement (a_x, a_y), ft/frame (its speed is
    ``a_y / frame_s``); ``lateral`` (m,) the lane keeping's wanted lateral displacement, ft/frame;
    ``v0``, ``gap``, ``v_lead``, ``a_lead`` (m,) as in :func:`idm_acceleration` (ft/s, ft, ft/s^2). The
    model's displacement is ``(lateral, max(v + a dt, 0) dt)``; the result is the nearest admissible one
    after ``prev_step`` (:func:`~safeopt.merge.world.limits.admissible_step`; unchanged with ``p.limits``
    None): ``(step (m, 2) ft/frame, saturated (m,) bool)``, saturated where the limits changed it by
    more than 1e-9 ft/frame.
    """
    prev = np.asarray(prev_step, float)
    v = prev[:, 1] / frame_s
    acc = idm_acceleration(p, v, v0, gap, v_lead, a_lead)
    want = np.stack([np.asarray(lateral, float), np.maximum(v + acc * frame_s, 0.0) * frame_s], axis=1)
    if p.limits is None or want.shape[0] == 0:
        return want, np.zeros(want.shape[0], bool)
    step, _ = admissible_step(prev, want, p.limits)
    # saturated where the limits moved the model's step by more than rounding (braking at exactly the
    # braking limit is admissible: the clip moves it by 1e-16 ft, not a saturation)
    return step, np.any(np.abs(step - want) > _ROUNDING_FT, axis=1)
