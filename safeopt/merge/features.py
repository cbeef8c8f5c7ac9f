"""The BC network's inputs, computed the same way from recorded merges and from simulated states.

The ten inputs are those of the published code (``../shared/design/DOMAIN.md``), in this order:
:data:`FEATURE_NAMES` = Local_X, Local_Y, speed, acceleration, back x, back y (its front), back
acceleration, front x, front y (its rear), gap. Placeholders stand in for absent front/back vehicles
exactly as in the processed files, so the network sees what it was trained on.

The ego's speed and acceleration are NOT NGSIM's ``v_Vel``/``v_Acc`` (derived by NGSIM from noisy
video positions) but come from the ego's own positions by one causal rule, applied alike to the
recorded human positions (training) and to the simulated positions (closed loop), so that the
policy's inputs mean the same thing in both:

- ``speed_t = ||p_t - p_{t-1}|| / 0.1`` ft/s (``speed_0`` = the recorded v_Vel of the first frame);
- ``acc_t = (speed_t - speed_{t-w}) / (0.1 w)`` ft/s^2 with ``w = ACC_WINDOW`` frames (speeds
  before the first frame are taken equal to ``speed_0``), clipped to NGSIM's +-11.2 ft/s^2.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from safeopt.merge.data import BACK_PLACEHOLDER, FRONT_PLACEHOLDER, Merge

__all__ = [
    "FEATURE_NAMES",
    "TARGET_NAMES",
    "ACC_WINDOW",
    "ACC_LIMIT",
    "causal_kinematics",
    "bc_inputs",
    "merge_features",
    "training_rows",
]

FEATURE_NAMES: tuple[str, ...] = (
    "Local_X", "Local_Y", "speed", "acc", "back_x", "back_y", "back_acc", "front_x", "front_rear_y", "front_gap",
)
TARGET_NAMES: tuple[str, ...] = ("step_x", "step_y")
#: Frames over which the ego's acceleration is differenced.
ACC_WINDOW = 5
#: NGSIM's acceleration saturation, ft/s^2.
ACC_LIMIT = 11.2


def causal_kinematics(x: np.ndarray, y: np.ndarray, speed0: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Speed (ft/s) and acceleration (ft/s^2) at every frame from positions up to that frame.

    ``x``, ``y``: (T,) or (T, n) positions in ft (time on axis 0); ``speed0``: scalar or (n,) speed at
    frame 0. Returns two arrays shaped like ``x``. See the module docstring for the rule.
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    speed = np.empty_like(x)
    speed[0] = speed0
    speed[1:] = np.hypot(np.diff(x, axis=0), np.diff(y, axis=0)) / 0.1
    past = np.concatenate([np.broadcast_to(speed[:1], (ACC_WINDOW,) + speed.shape[1:]), speed[:-ACC_WINDOW]])
    if past.shape[0] != speed.shape[0]:  # T < ACC_WINDOW
        past = np.broadcast_to(speed[:1], speed.shape)
    acc = np.clip((speed - past) / (0.1 * ACC_WINDOW), -ACC_LIMIT, ACC_LIMIT)
    return speed, acc


def bc_inputs(
    *,
    x: np.ndarray,
    y: np.ndarray,
    speed: np.ndarray,
    acc: np.ndarray,
    back_x: np.ndarray,
    back_y: np.ndarray,
    back_acc: np.ndarray,
    back_present: np.ndarray,
    front_x: np.ndarray,
    front_rear_y: np.ndarray,
    front_present: np.ndarray,
) -> np.ndarray:
    """(n, 10) BC inputs in :data:`FEATURE_NAMES` order; every argument an (n,) array (ft, ft/s, ft/s^2).

    Absent vehicles are replaced by the data's placeholders (back at (55, 200) with acceleration 0,
    front at (55, 1383)); the gap is ``front_rear_y - back_y`` as the data's ``front_gap``.
    """
    bx = np.where(back_present, back_x, BACK_PLACEHOLDER[0])
    by = np.where(back_present, back_y, BACK_PLACEHOLDER[1])
    ba = np.where(back_present, back_acc, 0.0)
    fx = np.where(front_present, front_x, FRONT_PLACEHOLDER[0])
    fy = np.where(front_present, front_rear_y, FRONT_PLACEHOLDER[1])
    return np.stack([x, y, speed, acc, bx, by, ba, fx, fy, fy - by], axis=1)


def merge_features(merge: Merge) -> np.ndarray:
    """(T, 10) the BC inputs along a recorded merge (from the human's own positions)."""
    speed, acc = causal_kinematics(merge.x, merge.y, merge.vel[0])
    return bc_inputs(
        x=merge.x, y=merge.y, speed=speed, acc=acc,
        back_x=merge.back_x, back_y=merge.back_y,
        back_acc=merge.back_acc,
        back_present=merge.back_present,
        front_x=merge.front_x, front_rear_y=merge.front_rear_y, front_present=merge.front_present,
    )


def training_rows(merges: Sequence[Merge]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inputs, targets and merge index of every one-frame step of the given merges.

    Returns ``X`` (N, 10), ``Y`` (N, 2) = next-frame displacement (step_x, step_y) in ft/frame, and
    ``group`` (N,) int = the position of each row's merge in ``merges``. The last frame of each merge
    has no target and is left out.
    """
    xs, ys, gs = [], [], []
    for k, m in enumerate(merges):
        f = merge_features(m)
        xs.append(f[:-1])
        ys.append(m.displacements())
        gs.append(np.full(m.n_frames - 1, k))
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(gs)
