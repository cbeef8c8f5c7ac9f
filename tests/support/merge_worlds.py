"""Synthetic merges for the world and simulator tests: straight recorded cars, built as the processed
files would hold them (own rows; yielding/front records), so that the whole pipeline runs on them."""

from __future__ import annotations

import numpy as np

from safeopt.merge.data import Merge


def recorded_car(mid, vid, *, T, x0, y0, step_x=0.0, step_y=4.0, frame0=100, length=15.0, width=6.0,
                 back=None, front=None, source="syn.csv") -> Merge:
    """A merging car driving at constant (step_x, step_y) ft/frame for T frames from (x0, y0).

    back / front: (x, y0, step_y) of a target-lane car recorded as its yielding car (y0 of its
    FRONT) / its front car (y0 of its REAR), on every frame.
    """
    t = np.arange(T)
    x, y = x0 + step_x * t, y0 + step_y * t
    none = np.zeros(T, bool)

    def car(spec, default_y):
        if spec is None:
            return np.full(T, 55.0), np.full(T, default_y), np.full(T, 40.0), none
        cx, cy, cs = spec
        return np.full(T, cx), cy + cs * t, np.full(T, 10.0 * cs), ~none

    bx, by, bv, bp = car(back, 200.0)
    fx, fy, fv, fp = car(front, 1383.0)
    return Merge(
        merge_id=mid, source=source, vehicle_id=vid, frame=frame0 + t, x=x, y=y, vel=np.full(T, 10.0 * step_y),
        acc=np.zeros(T), lane=np.where(x < 60, 5, 6), length=length, width=width, v_class=2,
        front_x=fx, front_rear_y=fy, front_vel=fv, front_length=np.full(T, 15.0), front_width=np.full(T, 6.0),
        front_present=fp, back_x=bx, back_y=by, back_vel=bv, back_length=np.full(T, 15.0),
        back_width=np.full(T, 6.0), back_present=bp, front_acc=np.zeros(T), back_acc=np.zeros(T),
        leader_id=np.zeros(T, np.int64), leader_y=y, leader_present=none, follower_id=np.zeros(T, np.int64),
    )


def constant(ax, ay):
    """A policy that always returns the displacement (ax, ay) ft/frame."""
    return lambda f: np.tile([ax, ay], (f.shape[0], 1))
