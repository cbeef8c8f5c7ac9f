"""Where a closed-world vehicle is before its first record: its lead-in from the upstream edge.

A track first recorded inside the study area was driving there before. The closed world places it
on a **lead-in**, built once per file, backwards in time from its first record (frame F, position
y_F, speed v_F in ft/frame), at its first recorded lateral position:

- unconstrained, it drives at v_F (the old constant-speed extrapolation: y(f) = y(f + 1) - v_F);
- it keeps, where there is room, **IDM's spacing behind every vehicle ahead of it** in its lane
  (boxes overlapping laterally, ahead at f + 1), recorded or itself on a lead-in: a gap of at least
  min(s*, gap(f + 1) + :data:`LEAD_IN_CLOSING_FT`), s* = s0 + v_F T IDM's desired spacing at its
  speed (:class:`~safeopt.merge.world.idm.IDMParams`). The blend lets a car recorded closer than s*
  to its leader close in on it at :data:`LEAD_IN_CLOSING_FT` per frame instead of jumping there;
  where this binds, the car drives at its leader's speed plus at most that closing rate;
- it **never overlaps**: its gap to the vehicle ahead and to every recorded vehicle behind it stays
  at least min(s0, gap(f + 1)) (so at least the gap it had one frame later, up to s0). This comes
  before IDM's spacing: a car that a recorded car behind leaves no room for keeps a shorter gap
  ahead; where a recorded car behind it leaves no room at all (it came across into the lane beside
  it), the car falls in behind that one (s0 behind it: the one jump of a lead-in);
- it **enters** at the first frame at which y >= :data:`~safeopt.merge.world.traffic.ENTRY_Y_FT` and
  does not exist before;
- a **target-lane** car whose lane-5 lead-in would have to brake beyond the vehicle limits (going
  forward in time: the bounds above pushed it back, so it would have driven faster and then braked
  harder than any car can), or drive above the top speed, **came into lane 5 from lane 4** (a lane
  change the processed files do not record; they hold no lane-4 car): it changes lanes into lane 5
  over the :data:`LANE_CHANGE_FRAMES` before its first record (a half-cosine of the 12 ft, within the
  lateral limits) and before that drives in lane 4, from the upstream edge, at the speed it had where
  lane 5 had no room for it, behind the lane-4 cars ahead of it (the same bounds as above); never near
  a merging car. Like any vehicle, it bounds the others only where the boxes overlap laterally.

Cars on a lead-in are solved together frame by frame (the ones ahead first), so no two lead-ins
and no lead-in and record overlap where the bounds are feasible. Vectorised over the vehicles of a
frame; one loop over frames.

Only **recorded** tracks are placed: a synthetic vehicle (kind :data:`KIND_SYNTHETIC`, the lane-5
fill of :mod:`~safeopt.merge.world.fill`) starts at the edge and has no lead-in, and it never moves
a recorded one's (the fill gives way to the lead-ins, not the other way round). So the recorded
tracks' lead-ins are the same with the fill on and off; the last result is kept for that reason
(keyed by the recorded tracks' contents).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from safeopt.merge.data import LANE5_CENTRE_FT
from safeopt.merge.world.idm import IDMParams
from safeopt.merge.world.limits import LANE_WIDTH_FT
from safeopt.merge.world.tracks import KIND_LANE5, Tracks

__all__ = ["LEAD_IN_CLOSING_FT", "MIN_LEAD_IN_STEP_FT", "LANE_CHANGE_FRAMES", "KIND_SYNTHETIC", "LeadIns", "lead_ins"]

#: ``Tracks.kind`` of a synthetic lane-5 vehicle (recorded ones are 0 merging, 1 lane 5).
KIND_SYNTHETIC = 2

#: Blend: how fast (ft/frame) a car on its lead-in may close in on the car ahead of it.
LEAD_IN_CLOSING_FT = 0.3
#: Slowest lead-in speed, ft/frame (a car first recorded stopped would otherwise never have entered).
MIN_LEAD_IN_STEP_FT = 0.1
#: Frames of a lane change from lane 4 into lane 5 (5 s: peak lateral speed 3.8 ft/s, peak lateral
#: acceleration 2.4 ft/s^2 for the 12 ft, within :class:`~safeopt.merge.world.limits.VehicleLimits`).
LANE_CHANGE_FRAMES = 50


@dataclass(frozen=True)
class LeadIns:
    """Per track (T,): ``first`` (NGSIM frame of the lead-in's first state, = the first record's
    frame where it has none), ``offset`` and ``length`` (frames before the first record) into the
    flat ``x``, ``y`` and ``vx``, ``vy`` (ft, ft/frame: the displacement into the next state);
    ``from_left`` (T,) whether it came into lane 5 from lane 4 (the module docstring)."""

    first: np.ndarray
    offset: np.ndarray
    length: np.ndarray
    y: np.ndarray
    vy: np.ndarray
    x: np.ndarray
    vx: np.ndarray
    from_left: np.ndarray


def _dense(tracks: Tracks, ids: np.ndarray, f_lo: int, f_hi: int):
    """(frames, len(ids)) x and y of the tracks' records (linear across holes), NaN outside them."""
    n_f = f_hi - f_lo + 1
    X, Y = np.full((n_f, ids.size), np.nan), np.full((n_f, ids.size), np.nan)
    for c, t in enumerate(ids):
        s = slice(tracks.offsets[t], tracks.offsets[t + 1])
        f = tracks.frame[s]
        grid = np.arange(f[0], f[-1] + 1)
        X[grid - f_lo, c] = np.interp(grid, f, tracks.x[s])
        Y[grid - f_lo, c] = np.interp(grid, f, tracks.y[s])
    return X, Y


def _solve_frame(cand, y_next, act, rec, X, Y_f, Y_next, L, W, s_star, s0):
    """One frame of the backward sweep: lead-in positions of ``act`` (indices) given the records."""
    lat = np.abs(X[act][:, None] - X[None, :]) < 0.5 * (W[act][:, None] + W[None, :])
    # order at f + 1 (where a recorded car has no state there, its state now against the candidate)
    ref = np.where(np.isnan(Y_next), Y_f, Y_next)
    ahead = lat & (ref[None, :] > y_next[:, None])
    behind = lat & (ref[None, :] < y_next[:, None]) & rec[None, :]
    # a vehicle ahead with no state at f + 1 (its records end at f) is measured at f, like its order:
    # an infinite gap there made the blend jump to the full s* behind it (a lead-in teleport)
    gap_next = ref[None, :] - L[None, :] - y_next[:, None]
    gap_next = np.maximum(gap_next, 0.0)
    soft = np.minimum(s_star[act][:, None], gap_next + LEAD_IN_CLOSING_FT)
    hard = np.minimum(s0, gap_next)
    gap_back = np.where(np.isnan(Y_next)[None, :], 0.0, y_next[:, None] - L[act][:, None] - Y_next[None, :])
    keep = np.minimum(s0, np.maximum(gap_back, 0.0))
    lo_each = np.where(behind, Y_f[None, :] + L[act][:, None] + keep, -np.inf)
    y = np.maximum(cand, lo_each.max(axis=1))
    cap = np.full(act.size, np.inf)
    for _ in range(2 * act.size + 4):
        Yc = Y_f.copy()
        Yc[act] = y
        ok = ahead & ~np.isnan(Yc)[None, :]
        rear = Yc[None, :] - L[None, :]
        hi_soft = np.min(np.where(ok, rear - soft, np.inf), axis=1)
        hi_hard = np.min(np.where(ok, rear - hard, np.inf), axis=1)
        new = np.minimum(np.maximum(np.minimum(cand, hi_soft), lo_each.max(axis=1)), np.minimum(hi_hard, y_next))
        new = np.minimum(new, cap)
        # no room ahead of a recorded car behind (it came across into the lane): fall in behind it
        hit = behind & (new[:, None] - L[act][:, None] < Y_f[None, :]) & (Y_f[None, :] - L[None, :] < new[:, None])
        cap = np.minimum(cap, np.min(np.where(hit, Y_f[None, :] - L[None, :] - s0, np.inf), axis=1))
        lo_each = np.where(hit, -np.inf, lo_each)
        new = np.minimum(new, cap)
        if np.array_equal(new, y):
            break
        y = new
    return y


def _lane_change_x(xF: np.ndarray, row: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Lateral position at ``row`` of cars coming into lane 5 from lane 4: 12 ft left of their first
    record's x ``xF`` before ``start``, a half-cosine from there to ``xF`` at ``end`` (the first record's
    row). Arrays of one shape."""
    u = np.clip((row - start) / np.maximum(end - start, 1), 0.0, 1.0)
    return xF - LANE_WIDTH_FT * 0.5 * (1.0 + np.cos(np.pi * u))


def _file_lead_ins(tracks: Tracks, ids: np.ndarray, idm: IDMParams, entry_y: float):
    """Lead-ins of one file's tracks ``ids``: per track (first frame, y array, x array, from lane 4)."""
    starts, ends = tracks.offsets[ids], tracks.offsets[ids + 1]
    F, yF = tracks.frame[starts], tracks.y[starts]
    vF = np.maximum(0.1 * tracks.speed[starts], MIN_LEAD_IN_STEP_FT)
    need_in = yF > entry_y
    # twice the frames the first speed needs: room for a lead-in held back, or driving slower in lane 4
    depth = np.where(need_in, 2 * np.ceil((yF - entry_y) / vF) + 1, 0).astype(int)
    f_lo, f_hi = int((F - depth).min()) - 1, int(tracks.frame[ends - 1].max())
    X, Y = _dense(tracks, ids, f_lo, f_hi)
    rec = ~np.isnan(Y)
    xF = tracks.x[starts]
    L, W = tracks.length[ids], tracks.width[ids]
    s_star = idm.desired_gap(10.0 * vF, np.zeros_like(vF))
    lim = idm.limits
    v_max = np.inf if lim is None else lim.max_speed * lim.frame_s  # ft/frame
    brake = np.inf if lim is None else lim.brake * lim.frame_s ** 2  # ft/frame per frame
    accel = np.inf if lim is None else lim.accel * lim.frame_s ** 2
    may_change = (tracks.kind[ids] == KIND_LANE5) & (xF < LANE5_CENTRE_FT + 0.5 * LANE_WIDTH_FT)
    alive, left = np.zeros(ids.size, bool), np.zeros(ids.size, bool)
    step_next, v_left = vF.copy(), vF.copy()
    rF = F - f_lo  # the first record's row
    change_start = np.zeros(ids.size, int)  # the lane change's first row (lane 4 before it)
    for f in range(f_hi - 1, f_lo - 1, -1):
        r = f - f_lo
        alive |= need_in & (F == f + 1)
        act = np.flatnonzero(alive)
        if act.size == 0:
            continue
        lft = left[act]  # in lane 4 or changing from it: its speed there, behind the lane-4 cars ahead
        X[r, act] = np.where(lft, _lane_change_x(xF[act], np.full(act.size, r), change_start[act], rF[act]), xF[act])
        cols = np.flatnonzero(rec[r] | rec[r + 1] | alive | ~np.isnan(Y[r + 1]))
        loc = np.searchsorted(cols, act)
        y_next = Y[r + 1, act]
        y = _solve_frame(y_next - np.where(lft, v_left[act], vF[act]), y_next, loc, rec[r, cols], X[r, cols],
                         Y[r, cols], Y[r + 1, cols], L[cols], W[cols], s_star[cols], idm.min_gap_ft)
        y = np.minimum(y, y_next)  # never backwards
        step = y_next - y
        # pushed back beyond what braking (forward in time) or the top speed allows: from lane 4
        flag = ~lft & may_change[act] & ((step > step_next[act] + brake + 1e-9) | (step > v_max + 1e-9))
        if flag.any():
            # the lane change takes the LANE_CHANGE_FRAMES before the first record (where the conflict
            # is closer to the first record than that, it began before the conflict)
            c = act[flag]
            left[c], v_left[c] = True, step_next[c]
            y[flag] = y_next[flag] - step_next[c]
            change_start[c] = rF[c] - LANE_CHANGE_FRAMES
            for j in c:
                rows = np.arange(r, rF[j])
                X[rows, j] = _lane_change_x(np.full(rows.size, xF[j]), rows, change_start[j], rF[j])
        y = np.maximum(y, y_next - v_max)  # never faster than the vehicle limits' top speed: no jump
        # in lane 4 (no recorded car there) the spacing is kept only as far as the limits allow: a car
        # there brakes and accelerates within them and never jumps (it may overlap a lane-4 car instead)
        lo, hi = y_next - (step_next[act] + brake), y_next - np.maximum(step_next[act] - accel, 0.0)
        y = np.where(lft, np.clip(y, lo, hi), y)
        step_next[act] = y_next - y
        Y[r, act] = y
        keep = Y[r, act] >= entry_y
        Y[r, act[~keep]] = np.nan
        alive[act[~keep]] = False
    out = []
    for c in range(ids.size):
        col = Y[: F[c] - f_lo, c]
        ok = ~np.isnan(col)
        first = int(np.argmax(ok)) + f_lo if ok.any() else int(F[c])
        seg = slice(first - f_lo, F[c] - f_lo)
        out.append((first, col[seg] if ok.any() else np.zeros(0), X[seg, c] if ok.any() else np.zeros(0),
                    bool(left[c])))
    return out


def _recorded_key(tracks: Tracks, rec: np.ndarray, idm: IDMParams, entry_y: float) -> tuple:
    """A fingerprint of the recorded tracks ``rec`` (their records and sizes) and the options."""
    h = hashlib.sha1()
    rows = np.repeat(rec, np.diff(tracks.offsets))
    for a in (tracks.offsets[np.append(rec, False)], tracks.frame[rows], tracks.x[rows], tracks.y[rows],
              tracks.speed[rows], tracks.length[rec], tracks.width[rec]):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr(sorted(set(tracks.source[rec].tolist()))).encode())
    return idm, float(entry_y), int(rec.sum()), h.hexdigest()


_CACHE: dict = {}


def lead_ins(tracks: Tracks, idm: IDMParams | None = None, entry_y: float = 0.0) -> LeadIns:
    """The lead-in of every track (see the module docstring), entering at Local_Y ``entry_y``
    (``idm``: default :class:`~safeopt.merge.world.idm.IDMParams`); synthetic tracks get none."""
    idm = idm or IDMParams()
    rec = tracks.kind != KIND_SYNTHETIC
    key = _recorded_key(tracks, rec, idm, entry_y)
    if _CACHE.get("key") != key:
        per = {}
        for src in np.unique(tracks.source[rec]):
            ids = np.flatnonzero((tracks.source == src) & rec)
            for t, p in zip(ids, _file_lead_ins(tracks, ids, idm, entry_y)):
                per[int(t)] = p
        _CACHE.update(key=key, recorded=[per[int(t)] for t in np.flatnonzero(rec)])
    first = tracks.first_frame().astype(int).copy()
    ys, xs = [np.zeros(0)] * tracks.n, [np.zeros(0)] * tracks.n
    from_left = np.zeros(tracks.n, bool)
    for t, (f, y, x, lft) in zip(np.flatnonzero(rec), _CACHE["recorded"]):
        first[t], ys[t], xs[t], from_left[t] = f, y, x, lft
    length = np.array([y.size for y in ys], int)
    offset = np.concatenate([[0], np.cumsum(length)[:-1]]).astype(int)
    s0 = tracks.offsets[:-1]
    flat = [np.concatenate(a + [np.zeros(1)]) for a in (ys, xs)]
    # displacement into the next state (the last lead-in state's is into the first record)
    nxt = [np.concatenate([(np.append(a[1:], at[s0[t]]) if a.size else a) for t, a in enumerate(arr)] + [np.zeros(1)])
           for arr, at in ((ys, tracks.y), (xs, tracks.x))]
    return LeadIns(first=first, offset=offset, length=length, y=flat[0], vy=nxt[0] - flat[0], x=flat[1],
                   vx=nxt[1] - flat[1], from_left=from_left)
