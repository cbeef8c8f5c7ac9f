"""The Intelligent Driver Model (Treiber, Hennecke & Helbing 2000) in feet and seconds, held to the
vehicle limits of :mod:`safeopt.merge.world.limits` like every other vehicle of the world."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.errors import ModelError
from safeopt.merge.world.limits import VehicleLimits, admissible_step

__all__ = ["IDMParams", "idm_acceleration", "idm_step"]

_FT_PER_M = 1.0 / 0.3048
#: A change of IDM's step below this (ft/frame) is rounding, not a saturation by the limits.
_ROUNDING_FT = 1e-9


@dataclass(frozen=True)
class IDMParams:
    """Intelligent Driver Model parameters, in feet and seconds.

    Source: Treiber, Hennecke & Helbing, "Congested traffic states in empirical observations and
    microscopic simulations", Phys. Rev. E 62, 1805 (2000), Table I (highway): safe time headway
    T = 1.6 s, minimum gap s0 = 2 m, maximum acceleration a = 0.73 m/s^2, comfortable deceleration
    b = 1.67 m/s^2, exponent delta = 4. The paper's desired speed (120 km/h) is far above the
    congested US-101 speeds of the recording, so by default (``desired_speed_ft_s=None``) each car
    keeps as desired speed the larger of its speed when it switches to IDM and 1 ft/s.

    ``limits``: the vehicle limits every IDM car obeys (:class:`~safeopt.merge.world.limits.VehicleLimits`,
    by default the ego's cited values; None: IDM unbounded but for ``max_brake_ft_s2``).
    :func:`idm_step` moves a car by the nearest admissible displacement to IDM's, so IDM never brakes
    harder than ``limits.brake`` (0.774 g) nor changes lanes faster than the lateral limits allow.
    ``max_brake_ft_s2`` bounds the deceleration IDM itself asks for; by default the limits' braking
    (0.774 g = 24.90 ft/s^2; it was 9 m/s^2 = 29.5 ft/s^2, above the vehicle limit, before).
    """

    time_headway_s: float = 1.6
    min_gap_ft: float = 2.0 * _FT_PER_M
    max_acc_ft_s2: float = 0.73 * _FT_PER_M
    comfort_dec_ft_s2: float = 1.67 * _FT_PER_M
    delta: float = 4.0
    desired_speed_ft_s: float | None = None
    max_brake_ft_s2: float = VehicleLimits().brake
    limits: VehicleLimits | None = VehicleLimits()

    def __post_init__(self) -> None:
        if self.limits is not None and not isinstance(self.limits, VehicleLimits):
            raise ModelError(f"IDMParams.limits must be a VehicleLimits or None, got {type(self.limits).__name__}")
        if not (np.isfinite(self.max_brake_ft_s2) and self.max_brake_ft_s2 > 0.0):
            raise ModelError(f"IDMParams.max_brake_ft_s2 must be positive and finite, got {self.max_brake_ft_s2!r}")

    def desired_gap(self, v: np.ndarray, dv: np.ndarray) -> np.ndarray:
        """s*(v, dv) = s0 + v T + v dv / (2 sqrt(a b)), ft; v, dv (= v - v_leader) in ft/s."""
        root_ab = np.sqrt(self.max_acc_ft_s2 * self.comfort_dec_ft_s2)
        s = self.min_gap_ft + v * self.time_headway_s + v * dv / (2.0 * root_ab)
        return np.maximum(s, self.min_gap_ft)


def idm_acceleration(p: IDMParams, v: np.ndarray, v0: np.ndarray, gap: np.ndarray, v_lead: np.ndarray) -> np.ndarray:
    """IDM acceleration a [1 - (v/v0)^delta - (s*/s)^2], ft/s^2 (gap = inf: free road), clipped below
    at ``-max_brake_ft_s2``; every argument an array of one shape (ft, ft/s)."""
    free = 1.0 - (v / np.maximum(v0, 1e-6)) ** p.delta
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inter = np.where(np.isfinite(gap), (p.desired_gap(v, v - v_lead) / np.maximum(gap, 0.1)) ** 2, 0.0)
    return np.maximum(p.max_acc_ft_s2 * (free - inter), -p.max_brake_ft_s2)


def idm_step(p: IDMParams, prev_step: np.ndarray, lateral: np.ndarray, v0: np.ndarray, gap: np.ndarray,
             v_lead: np.ndarray, frame_s: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """One frame of IDM with lane keeping, held to the vehicle limits.

    ``prev_step`` (m, 2): each car's previous displacement (a_x, a_y), ft/frame (its speed is
    ``a_y / frame_s``); ``lateral`` (m,) the lane keeping's wanted lateral displacement, ft/frame;
    ``v0``, ``gap``, ``v_lead`` (m,) as in :func:`idm_acceleration` (ft/s, ft). IDM's displacement is
    ``(lateral, max(v + a dt, 0) dt)``; the result is the nearest admissible one after ``prev_step``
    (:func:`~safeopt.merge.world.limits.admissible_step`; unchanged with ``p.limits`` None):
    ``(step (m, 2) ft/frame, saturated (m,) bool)``, saturated where the limits changed it by more
    than 1e-9 ft/frame.
    """
    prev = np.asarray(prev_step, float)
    v = prev[:, 1] / frame_s
    acc = idm_acceleration(p, v, v0, gap, v_lead)
    want = np.stack([np.asarray(lateral, float), np.maximum(v + acc * frame_s, 0.0) * frame_s], axis=1)
    if p.limits is None or want.shape[0] == 0:
        return want, np.zeros(want.shape[0], bool)
    step, _ = admissible_step(prev, want, p.limits)
    # saturated where the limits moved IDM's step by more than rounding (IDM braking at exactly the
    # braking limit is admissible: the clip moves it by 1e-16 ft, not a saturation)
    return step, np.any(np.abs(step - want) > _ROUNDING_FT, axis=1)
