"""Velocities from noisy positions: Savitzky-Golay derivatives within identity-constant segments.

NGSIM positions are video-tracked and noisy, and its velocities come from differentiating them, so
the speeds used for TTC and for constant-velocity predictions are derived here from smoothed
positions, for the recorded and the simulated trajectories alike. In the processed files the
"front" and "back" vehicle of a frame can change identity from one frame to the next (a different
car becomes the closest one); a jump in position starts a new segment and no derivative crosses it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.signal import savgol_coeffs, savgol_filter

__all__ = [
    "SMOOTH_WINDOW",
    "SMOOTH_ORDER",
    "TRACK_WINDOW",
    "segment_starts",
    "smoothed_velocity",
    "smoothed_derivative",
    "smoothed_velocity_rows",
    "smoothed_derivative_rows",
    "smoothed_track",
]


@lru_cache(maxsize=256)
def _coeffs(window: int, order: int, *, deriv: int, use: str) -> np.ndarray:
    """:func:`scipy.signal.savgol_coeffs`, computed once per (window, order, deriv, use): the metrics ask for
    the same few filters once per episode (a least-squares solve each time otherwise). Read-only."""
    c = savgol_coeffs(window, order, deriv=deriv, use=use)
    c.setflags(write=False)
    return c


#: Savitzky-Golay window (frames, odd) and polynomial order.
SMOOTH_WINDOW = 11
SMOOTH_ORDER = 2
#: Savitzky-Golay window of :func:`smoothed_track`, frames (2.1 s; the default of
#: :func:`smoothed_derivative`).
TRACK_WINDOW = 21


def segment_starts(x: np.ndarray, y: np.ndarray, present: np.ndarray, speed_ft_s: np.ndarray | None = None,
                   *, jump_ft: float = 3.0) -> np.ndarray:
    """(T,) bool: True where a new identity segment starts.

    A segment starts at frame 0, wherever ``present`` changes, and wherever the position jumps by
    more than ``jump_ft`` beyond what the recorded speed explains (``|dy - v dt| > jump_ft`` or
    ``|dx| > jump_ft``), which is how a change of the closest vehicle shows in the processed files.
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    present = np.asarray(present, bool)
    expected = np.zeros(max(y.shape[0] - 1, 0)) if speed_ft_s is None else 0.1 * np.asarray(speed_ft_s, float)[:-1]
    start = np.zeros(y.shape[0], bool)
    if y.shape[0]:
        start[0] = True
    start[1:] = ((present[1:] != present[:-1]) | (np.abs(np.diff(y) - expected) > jump_ft)
                 | (np.abs(np.diff(x)) > jump_ft))
    return start


def smoothed_velocity(pos: np.ndarray, starts: np.ndarray | None = None, *, window: int = SMOOTH_WINDOW,
                      order: int = SMOOTH_ORDER) -> np.ndarray:
    """(T,) velocity in ft/frame of a (T,) position track, segment by segment (vectorised).

    At each frame: the Savitzky-Golay first derivative (polynomial ``order``) over the largest
    centred odd window <= ``window`` that stays inside the frame's segment (see
    :func:`segment_starts`; default: one segment); a segment's first and last frames get the
    one-sided difference, a single-frame segment NaN (no velocity can be measured there: the caller
    supplies a fallback).
    """
    pos = np.asarray(pos, float)
    T = pos.shape[0]
    out = np.zeros(T)
    if T == 0:
        return out
    starts = np.r_[True, np.zeros(T - 1, bool)] if starts is None else np.asarray(starts, bool).copy()
    starts[0] = True
    idx = np.arange(T)
    first = np.maximum.accumulate(np.where(starts, idx, 0))
    ends = np.r_[np.flatnonzero(starts)[1:], T]
    last = ends[np.cumsum(starts) - 1] - 1
    half = np.minimum(np.minimum(idx - first, last - idx), window // 2)
    for h in range(1, window // 2 + 1):
        at = np.flatnonzero(half == h)
        if at.size:
            c = _coeffs(2 * h + 1, min(order, 2 * h), deriv=1, use="dot")
            out[at] = pos[at[:, None] + np.arange(-h, h + 1)[None, :]] @ c
    head = (half == 0) & (idx == first) & (last > idx)
    tail = (half == 0) & (idx == last) & (first < idx)
    out[head] = pos[np.flatnonzero(head) + 1] - pos[head]
    out[tail] = pos[tail] - pos[np.flatnonzero(tail) - 1]
    out[(first == idx) & (last == idx)] = np.nan
    return out


def smoothed_derivative(pos: np.ndarray, deriv: int, *, window: int = 21, order: int | None = None) -> np.ndarray:
    """(T,) ``deriv``-th derivative (per frame^deriv) of one (T,) track by Savitzky-Golay.

    Polynomial order ``max(2, deriv)`` unless given; each frame uses the largest centred odd window
    <= ``window`` inside the track that has more points than the order; frames where none fits
    (the ends of the track) are NaN. NaN positions end the track (the tail of a padded episode).
    """
    pos = np.asarray(pos, float)
    order = max(2, deriv) if order is None else order
    out = np.full(pos.shape[0], np.nan)
    valid = np.isfinite(pos)
    T = int(np.argmin(valid)) if not valid.all() else pos.shape[0]
    if T == 0:
        return out
    idx = np.arange(T)
    half = np.minimum(np.minimum(idx, T - 1 - idx), window // 2)
    for h in range(1, window // 2 + 1):
        if 2 * h + 1 <= order:
            continue
        at = np.flatnonzero(half == h)
        if at.size:
            c = _coeffs(2 * h + 1, order, deriv=deriv, use="dot")
            out[at] = pos[at[:, None] + np.arange(-h, h + 1)[None, :]] @ c
    return out


def _windows(pos: np.ndarray, r: np.ndarray, c: np.ndarray, h: int) -> np.ndarray:
    """(m, 2h + 1) the centred windows of rows ``r`` at frames ``c`` of an (n, T) array."""
    return pos[r[:, None], c[:, None] + np.arange(-h, h + 1)[None, :]]


def smoothed_velocity_rows(pos: np.ndarray, lengths: np.ndarray, *, window: int = SMOOTH_WINDOW,
                           order: int = SMOOTH_ORDER) -> np.ndarray:
    """(n, T) :func:`smoothed_velocity` (one segment) of each row's first ``lengths[i]`` frames of an
    (n, T) position array, all rows at once (ft/frame); 0 past a row's length. Row i equals
    ``smoothed_velocity(pos[i, :lengths[i]])`` (up to the rounding of the dot products)."""
    pos = np.asarray(pos, float)
    n, W = pos.shape
    k = np.asarray(lengths, int)[:, None]
    idx = np.arange(W)[None, :]
    half = np.minimum(np.minimum(idx, k - 1 - idx), window // 2)
    out = np.zeros((n, W))
    for h in range(1, window // 2 + 1):
        r, c = np.nonzero(half == h)
        if r.size:
            out[r, c] = _windows(pos, r, c, h) @ _coeffs(2 * h + 1, min(order, 2 * h), deriv=1, use="dot")
    r, c = np.nonzero((half == 0) & (idx == 0) & (k > 1))
    out[r, c] = pos[r, c + 1] - pos[r, c]
    r, c = np.nonzero((half == 0) & (idx == k - 1) & (idx > 0))
    out[r, c] = pos[r, c] - pos[r, c - 1]
    out[:, 0] = np.where(k[:, 0] == 1, np.nan, out[:, 0])
    return out


def smoothed_derivative_rows(pos: np.ndarray, lengths: np.ndarray, deriv: int, *, window: int = 21,
                             order: int | None = None) -> np.ndarray:
    """(n, T) :func:`smoothed_derivative` of each row's first ``lengths[i]`` frames of an (n, T)
    position array, all rows at once; NaN past a row's length (and where no window fits). Row i
    equals ``smoothed_derivative(pos[i, :lengths[i]], deriv)`` (up to the rounding of the dot products)."""
    pos = np.asarray(pos, float)
    order = max(2, deriv) if order is None else order
    n, W = pos.shape
    idx = np.arange(W)[None, :]
    valid = np.isfinite(pos) & (idx < np.asarray(lengths, int)[:, None])
    T = np.where(valid.all(axis=1), W, np.argmin(valid, axis=1))[:, None]  # NaN positions end a track
    half = np.minimum(np.minimum(idx, T - 1 - idx), window // 2)
    out = np.full((n, W), np.nan)
    for h in range(1, window // 2 + 1):
        if 2 * h + 1 <= order:
            continue
        r, c = np.nonzero(half == h)
        if r.size:
            out[r, c] = _windows(pos, r, c, h) @ _coeffs(2 * h + 1, order, deriv=deriv, use="dot")
    return out


def smoothed_track(pos: np.ndarray, *, window: int = TRACK_WINDOW, order: int = 3) -> np.ndarray:
    """(T,) a (T,) position track (ft) smoothed by one Savitzky-Golay filter over the whole track.

    Each frame gets the value at that frame of the least-squares polynomial of degree ``order``
    fitted to the ``window`` frames centred on it; the first and last ``window // 2`` frames get
    the polynomial fitted to the first / last ``window`` frames (``mode="interp"``), so every frame
    is smoothed and no frame is dropped. A track shorter than ``window`` uses the largest odd
    window that fits it; one of at most ``order + 1`` frames is returned as it is (no smoothing
    is possible). It is the smoothing under which the vehicle limits are checked against the
    recorded humans (:mod:`safeopt.merge.world.limits`, docs/merging.md).
    """
    pos = np.asarray(pos, float)
    T = pos.shape[0]
    w = min(int(window), T if T % 2 else T - 1)
    if w <= order:
        return pos.copy()
    return savgol_filter(pos, w, order, mode="interp")
