"""Where a closed-world vehicle is after its last record: its **lead-out**, the plan past the records.

A recorded track whose records end inside the study area drove on; the data cannot tell how. The
closed world plans it, once per file, forward in time from its last record (frame F, position
(x_F, y_F), smoothed speed v_F ft/frame, at least :data:`MIN_LEAD_OUT_STEP_FT`), every track of the
file together, frame by frame:

- unconstrained it keeps v_F, with lane keeping (:func:`~safeopt.merge.world.traffic.lane_keeping`:
  towards the centre of the 12 ft lane it is in, at most
  :data:`~safeopt.merge.world.traffic.LANE_KEEP_STEP_FT` per frame, or, where its last second of
  records moved it away from that centre at more than 1 ft/s, towards the centre of the lane it was
  changing into: a target-lane car leaving for the auxiliary lane, the off-ramp's, completes it): its
  last record moved on at its last speed;
- it keeps, where it can, **IDM's equilibrium spacing** s0 + T v behind the vehicle ahead of it in
  its lane (boxes overlapping laterally; s0, T of :class:`~safeopt.merge.world.idm.IDMParams`, v its
  own speed over the frame): every recorded vehicle's plan (its lead-in,
  :mod:`~safeopt.merge.world.entry`, and its records) and the other lead-outs, resolved front to
  back. As on the lead-ins, a gap recorded below that opens at
  :data:`~safeopt.merge.world.entry.LEAD_IN_CLOSING_FT` per frame (a gap of at least
  min(s0 + T v, gap(f - 1) + closing)), and a gap **never closes below s0** (at least
  min(s0, gap(f - 1)): never closer than it was, up to s0). Keeping s0 alone would stop the cars
  behind a slow one at jam spacing (s0, 21.6 ft front to front), a queue no recording shows;
- every step is **within the vehicle limits** (:mod:`~safeopt.merge.world.limits`) from the step
  before it, the first from its last record's displacement: it brakes, speeds up and steers by lane
  keeping no harder than they allow, never backwards and never faster than their top speed (where
  braking at the limit leaves it closer than the spacing above, it is closer); a recorded vehicle
  behind it in its lane (on its plan) pushes it on: its rear stays ahead of that car's front;
- it **ends** when its rear passes :data:`~safeopt.merge.world.traffic.EXIT_Y_FT` (``left``), where
  the bounds leave it no admissible place (``dropped``: a recorded car came across into its lane
  beside it, the limits do not let it brake to min(s0, gap(f - 1)) behind the vehicle ahead, or
  speed up ahead of a recorded car that pushes it), where a recorded car behind it pushes it closer
  to the vehicle ahead than the soft spacing above (``dropped``, **squeezed**: the recording shows no
  room in the lane for it, so it left lane 5 by a lane change the processed files do not record, or
  it is one of the later tracks), or :data:`LEAD_OUT_FRAMES` after the file's last record (``open``).

The lead-outs are the ground of everything the closed world plans past the records: the planned
file run and the lane-5 fill placed on it (:mod:`~safeopt.merge.world.lane5`), and an episode's
state 0: a vehicle whose records ended before the episode's first frame starts there on its
lead-out (:mod:`~safeopt.merge.world.traffic`); in an episode a car follows its lead-out until it
reacts, and leaves where the lead-out ends (:mod:`~safeopt.merge.world.motion`). Only recorded tracks get
one (synthetic ones, :data:`~safeopt.merge.world.entry.KIND_SYNTHETIC`, end at the edge of the run
that made them); like the lead-ins, they are the same with the fill on and off, and the last result
is kept. Vectorised over the vehicles of a frame; one loop over frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.merge.world.dense import track_plans
from safeopt.merge.world.entry import KIND_SYNTHETIC, LEAD_IN_CLOSING_FT, LeadIns, _recorded_key, lead_ins
from safeopt.merge.world.idm import IDMParams
from safeopt.merge.world.limits import step_bounds
from safeopt.merge.world.tracks import Tracks
from safeopt.merge.world.traffic import ENTRY_Y_FT, EXIT_Y_FT, START_CLEARANCE_FT, lane_keeping

__all__ = ["LEAD_OUT_FRAMES", "MIN_LEAD_OUT_STEP_FT", "ENDED_OPEN", "ENDED_LEFT", "ENDED_DROPPED", "LeadOuts",
           "lead_outs", "episode_lead_outs", "past_starts",
           "leaves_at_end", "dropped_in_episode"]

#: Lead-outs are planned up to this many frames past the file's last record (2 min).
LEAD_OUT_FRAMES = 1200
#: Slowest unconstrained lead-out speed, ft/frame (1 ft/s, as IDM's smallest desired speed).
MIN_LEAD_OUT_STEP_FT = 0.1
#: ``LeadOuts.end`` codes: still on the road at the last planned frame, left past EXIT_Y_FT, dropped.
ENDED_OPEN, ENDED_LEFT, ENDED_DROPPED = 0, 1, 2
_DT = 0.1
#: A pushed lead-out keeps this much clear of the car behind (a touch, not an overlap, in floating point), ft.
_CLEAR_FT = 1e-6


@dataclass(frozen=True)
class LeadOuts:
    """Per track (T,): ``offset`` and ``length`` (states, from the frame after its last record) into
    the flat ``x``, ``y``, ``vx``, ``vy`` (ft, ft/frame: the displacement into each state), ``end``
    (an ``ENDED_*`` code: why it stops there) and ``speed`` (ft/frame, its last recorded speed, at
    least :data:`MIN_LEAD_OUT_STEP_FT`: the unconstrained lead-out's speed and, in an episode, IDM's
    desired speed)."""

    offset: np.ndarray
    length: np.ndarray
    end: np.ndarray
    speed: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray


def _soft_upper(rear, yp, gp, s0, h):
    """The soft bound on a lead-out's front behind a rear ``rear`` (ft): a gap of at least
    min(s0 + T v, gap(f - 1) + closing), v = (y - ``yp``) / dt its speed over the frame, ``h`` = T / dt
    (IDM's time headway in frames), ``gp`` the gap at f - 1: solved for y, the larger of the two
    bounds."""
    return np.maximum((rear - s0 + h * yp) / (1.0 + h), rear - gp - LEAD_IN_CLOSING_FT)


def _fixed_bounds(f, xn, yp, Li, Wi, plan, fixed, L, W, s0, h):
    """Bounds on the lead-out fronts at frame f from the recorded plans ``fixed`` present at f:
    (soft upper, hard upper, lower) (P,) each, ft (module docstring)."""
    pf, poff, px, py = plan
    o = poff[fixed] + f - pf[fixed]
    fx, fy, lj = px[o], py[o], L[fixed]
    had = pf[fixed] <= f - 1
    fyp = np.where(had, py[np.maximum(o - 1, 0)], fy)
    lat = np.abs(xn[:, None] - fx[None, :]) < 0.5 * (Wi[:, None] + W[fixed][None, :])
    ahead = lat & (fyp[None, :] > yp[:, None])
    gp = np.maximum(np.where(had[None, :], fyp[None, :] - lj[None, :] - yp[:, None], s0), 0.0)
    rear = (fy - lj)[None, :]
    soft = np.min(np.where(ahead, _soft_upper(rear, yp[:, None], gp, s0, h), np.inf), axis=1)
    hard = np.min(np.where(ahead, rear - np.minimum(s0, gp), np.inf), axis=1)
    lo = np.max(np.where(lat & ~ahead, fy[None, :] + Li[:, None] + _CLEAR_FT, -np.inf), axis=1)
    return soft, hard, lo


def _pushed(push, ahead, Li, hard_m):
    """A push from a recorded car behind passed on to the lead-outs ahead (back to front): each one's
    front at least the pushed front behind it + its length + the hard spacing ``hard_m``, ft."""
    for _ in range(push.size + 2 if ahead.any() else 0):
        behind = np.where(ahead.T, push[None, :] + Li[:, None] + hard_m.T + _CLEAR_FT, -np.inf)
        new = np.maximum(push, np.max(behind, axis=1))
        if np.array_equal(new, push):
            break
        push = new
    return push


def _place(want, lo, soft, hard, ahead, gp, hard_m, yp, Li, s0, h, drop):
    """The fronts of one frame's lead-outs given their lower bounds ``lo``, placed behind the ones ahead
    (not ``drop``) as they are placed: (y, drop, the soft upper bound each ended under) (P,) each."""
    y = np.maximum(np.minimum(want, soft), lo)
    drop = drop | (y > hard + 1e-9)
    upper = soft
    if not ahead.any():
        return y, drop, upper
    for _ in range(yp.size + 2):
        a = ahead & ~drop[None, :]
        rear = (y - Li)[None, :]
        hs = np.min(np.where(a, _soft_upper(rear, yp[:, None], gp, s0, h), np.inf), axis=1)
        hh = np.min(np.where(a, rear - hard_m, np.inf), axis=1)
        upper = np.minimum(soft, hs)
        new = np.maximum(np.minimum(want, upper), lo)
        new_drop = drop | (new > np.minimum(hard, hh) + 1e-9)
        if np.array_equal(new, y) and np.array_equal(new_drop, drop):
            break
        y, drop = new, new_drop
    return y, drop, upper


def _resolve(want, push, soft, hard, xn, yp, Li, Wi, s0, h, floor=None):
    """The lead-outs of one frame front to back: (y (P,) ft, dropped (P,) bool). Each keeps its
    bounds from the recorded plans (``push``: the lower bound of a recorded car behind, ``soft``,
    ``hard``: the upper ones of those ahead) and the same blend behind the lead-outs ahead of it
    (ordered at f - 1, ``yp``), as they are placed; never backwards. A lead-out that the push of a
    recorded car behind **squeezes** closer to the vehicle ahead than the soft spacing is dropped (the
    rearmost of a chain first, then the chain is placed again without it). ``floor`` (P,): the
    fronts that the vehicle limits' full braking reaches (default ``yp``: never backwards); a lead-out
    that the hard spacing would need further back has no admissible place and is dropped."""
    P = yp.size
    floor = yp if floor is None else floor
    idx = np.arange(P)
    lat = np.abs(xn[:, None] - xn[None, :]) < 0.5 * (Wi[:, None] + Wi[None, :])
    ahead = lat & ((yp[None, :] > yp[:, None]) | ((yp[None, :] == yp[:, None]) & (idx[None, :] < idx[:, None])))
    gp = np.maximum(yp[None, :] - Li[None, :] - yp[:, None], 0.0)
    hard_m = np.minimum(s0, gp)
    drop = np.zeros(P, bool)
    for _ in range(P + 1):
        keep = ~drop
        pushed = _pushed(np.where(keep, push, -np.inf), ahead & keep[None, :] & keep[:, None], Li, hard_m)
        y, placed_drop, upper = _place(want, np.maximum(pushed, floor), soft, hard, ahead, gp, hard_m, yp, Li, s0,
                                       h, drop)
        squeezed = ~placed_drop & (pushed > upper + 1e-9)
        if not squeezed.any():
            return y, placed_drop
        # the rearmost squeezed lead-out of each chain: no squeezed one behind it in its lane
        behind_sq = (ahead & squeezed[:, None]).any(axis=0)
        drop = placed_drop | (squeezed & ~behind_sq)
    return y, drop


def _file_lead_outs(tracks: Tracks, ids: np.ndarray, lead: LeadIns, idm: IDMParams):
    """Lead-outs of one file's recorded tracks ``ids``: (M,) end codes and speeds, and the flat
    (car index, frame, x, y, vx, vy) of every planned state, sorted by car then frame."""
    pf, pl, poff, (px, py, pv) = track_plans(tracks, ids, lead)
    L, W = tracks.length[ids], tracks.width[ids]
    last = poff + (pl - pf)
    x, y = px[last].copy(), py[last].copy()
    k0 = np.maximum(last - 10, poff)  # its lateral speed over its last second of plan: a lane change?
    vx_prev = (px[last] - px[k0]) / np.maximum(last - k0, 1)
    speed = np.maximum(pv[last], MIN_LEAD_OUT_STEP_FT)
    # the displacement into its last record (the episode's vx, vy there: a dense track's one-sided
    # difference at its end; a single record has vx 0 and its recorded speed)
    single = pl == tracks.frame[tracks.offsets[ids]]
    step = np.stack([np.where(single, 0.0, px[last] - px[np.maximum(last - 1, 0)]), pv[last]], axis=1)
    s0, h = idm.min_gap_ft, idm.time_headway_s / _DT
    alive, end = np.zeros(ids.size, bool), np.full(ids.size, ENDED_OPEN)
    out = []
    plan = (pf, poff, px, py)
    for f in range(int(pl.min()) + 1, int(pl.max()) + LEAD_OUT_FRAMES + 1):
        alive |= pl == f - 1
        act = np.flatnonzero(alive)
        if act.size == 0:
            continue
        xp, yp, Li, Wi = x[act], y[act], L[act], W[act]
        lo_step, hi_step = _step_box(step[act], idm)
        xn = xp + np.clip(lane_keeping(xp, vx_prev[act]), lo_step[:, 0], hi_step[:, 0])
        fixed = np.flatnonzero((pf <= f) & (pl >= f))
        soft, hard, lo = _fixed_bounds(f, xn, yp, Li, Wi, plan, fixed, L, W, s0, h) if fixed.size else \
            (np.full(act.size, np.inf), np.full(act.size, np.inf), np.full(act.size, -np.inf))
        want = yp + np.clip(speed[act], lo_step[:, 1], hi_step[:, 1])
        yn, drop = _resolve(want, lo, soft, np.minimum(hard, yp + hi_step[:, 1]), xn, yp, Li, Wi, s0, h,
                            floor=yp + lo_step[:, 1])
        left = ~drop & (yn - Li >= EXIT_Y_FT)
        keep = ~drop & ~left
        k = act[keep]
        out.append((k, np.full(k.size, f), xn[keep], yn[keep], (xn - xp)[keep], (yn - yp)[keep]))
        x[act], y[act], vx_prev[act] = xn, yn, xn - xp
        step[act] = np.stack([xn - xp, yn - yp], axis=1)
        end[act[drop]], end[act[left]] = ENDED_DROPPED, ENDED_LEFT
        alive[act[~keep]] = False
    cols = [np.concatenate([o[c] for o in out]) if out else np.zeros(0) for c in range(6)]
    order = np.lexsort((cols[1], cols[0]))
    return end, speed, [c[order] for c in cols]


def _step_box(step, idm: IDMParams):
    """(lo, hi) (P, 2) the next displacements the vehicle limits admit after ``step`` (P, 2), ft/frame
    (unbounded without limits, but never backwards)."""
    if idm.limits is None:
        return np.stack([np.full(len(step), -np.inf), np.zeros(len(step))], axis=1), np.full((len(step), 2), np.inf)
    return step_bounds(step, idm.limits)


_CACHE: dict = {}


def lead_outs(tracks: Tracks, idm: IDMParams | None = None, lead: LeadIns | None = None) -> LeadOuts:
    """The lead-out of every track (see the module docstring); ``lead``: the tracks' lead-ins
    (:func:`~safeopt.merge.world.entry.lead_ins`, entering at
    :data:`~safeopt.merge.world.traffic.ENTRY_Y_FT`) if the caller has them. Synthetic tracks get
    none (length 0, end ``left``)."""
    idm = idm or IDMParams()
    rec = tracks.kind != KIND_SYNTHETIC
    key = _recorded_key(tracks, rec, idm, ENTRY_Y_FT)
    if _CACHE.get("key") != key:
        lead = lead_ins(tracks, idm, ENTRY_Y_FT) if lead is None else lead
        per = {}
        for src in np.unique(tracks.source[rec]):
            ids = np.flatnonzero((tracks.source == src) & rec)
            end, speed, (car, _, x, y, vx, vy) = _file_lead_outs(tracks, ids, lead, idm)
            car = car.astype(int)
            n = np.bincount(car, minlength=ids.size)
            pieces = [np.split(a, np.cumsum(n)[:-1]) for a in (x, y, vx, vy)]
            for c, t in enumerate(ids):
                per[int(t)] = (int(end[c]), float(speed[c]), *(p[c] for p in pieces))
        _CACHE.update(key=key, recorded=[per[int(t)] for t in np.flatnonzero(rec)])
    parts = [(ENDED_LEFT, 0.0, *([np.zeros(0)] * 4))] * tracks.n
    for t, p in zip(np.flatnonzero(rec), _CACHE["recorded"]):
        parts[t] = p
    length = np.array([p[2].size for p in parts], int)
    offset = np.concatenate([[0], np.cumsum(length)[:-1]]).astype(int)
    flat = [np.concatenate([p[c] for p in parts] + [np.zeros(1)]) for c in range(2, 6)]
    return LeadOuts(offset=offset, length=length, end=np.array([p[0] for p in parts], int),
                    speed=np.array([p[1] for p in parts]), x=flat[0], y=flat[1], vx=flat[2], vy=flat[3])


def episode_lead_outs(out: LeadOuts | None, t0: np.ndarray, shown: np.ndarray) -> dict[str, np.ndarray]:
    """The lead-out fields of :class:`~safeopt.merge.world.traffic.EpisodeWorld` for the vehicles of
    tracks ``t0`` (n, K) (``out`` None: replay, none): ``out_offset``, ``out_len`` (0 where not
    ``shown``, (n, K) bool), ``out_end`` (its ``ENDED_*`` code, -1 for none: a synthetic car, or one not
    shown) and the flat ``ox``, ``oy``, ``ovx``, ``ovy`` it indexes."""
    if out is None:
        z = np.zeros(t0.shape, int)
        return {"out_offset": z, "out_len": z, "out_end": np.full(t0.shape, -1), "ox": np.zeros(1),
                "oy": np.zeros(1), "ovx": np.zeros(1), "ovy": np.zeros(1)}
    end, length = out.end[t0], out.length[t0]
    has = shown & ((end == ENDED_DROPPED) | (length > 0))
    return {"out_offset": out.offset[t0], "out_len": np.where(shown, length, 0), "out_end": np.where(has, end, -1),
            "ox": out.x, "oy": out.y, "ovx": out.vx, "ovy": out.vy}


def leaves_at_end(out_end: np.ndarray) -> np.ndarray:
    """(n, K) the car leaves where its lead-out ends (``out_end``: left the study area, or dropped), instead
    of driving on by IDM when its plan ends (a car without a lead-out)."""
    return (out_end == ENDED_LEFT) | (out_end == ENDED_DROPPED)


def dropped_in_episode(world) -> int:
    """Vehicle-episode pairs of a closed world whose lead-out is dropped within the episode's states (the
    car leaves there unless it reacted before: the recording shows no room for it)."""
    end_state = world.plan_end + world.out_len + 1
    return int(((world.out_end == ENDED_DROPPED) & (world.entry >= 0) & (end_state <= world.last[:, None])).sum())


def past_starts(tracks: Tracks, out: LeadOuts | None, track: np.ndarray, frame0: np.ndarray,
                last_record: np.ndarray, ego: tuple) -> dict[str, np.ndarray]:
    """The closed world's vehicles past their records at state 0 (``last_record`` (n, K), the NGSIM
    frame of each one's last record): ``start_past`` (n, K), each starts on its lead-out (``out``,
    :func:`lead_outs`; None in replay: none does) where it is at the episode's first frame, unless that
    lead-out ended before it without leaving (dropped, counted in ``past_dropped`` (n,)) or it would start
    within :data:`~safeopt.merge.world.traffic.START_CLEARANCE_FT` of the ego (``past_dropped_ego`` (n,);
    ``ego``: (n,) x, y, length, width at state 0, ft)."""
    n, K = track.shape
    if out is None:
        return {"start_past": np.zeros((n, K), bool), "past_dropped": np.zeros(n, int),
                "past_dropped_ego": np.zeros(n, int)}
    real = track >= 0
    t0 = np.maximum(track, 0)
    m = frame0[:, None] - last_record - 1  # the state of its lead-out at the episode's first frame
    past = real & (m >= 0)
    on = past & (m < out.length[t0])
    at = out.offset[t0] + np.clip(m, 0, np.maximum(out.length[t0] - 1, 0))
    x, y = np.where(on, out.x[at], 0.0), np.where(on, out.y[at], 0.0)
    ex, ey, el, ew = (a[:, None] for a in ego)
    w, length = tracks.width[t0], tracks.length[t0]
    lat = np.maximum(0.0, np.abs(x - ex) - 0.5 * (w + ew))
    lon = np.maximum(0.0, np.maximum((ey - el) - y, (y - length) - ey))
    near_ego = on & (np.hypot(lat, lon) < START_CLEARANCE_FT)
    dropped = past & ~on & (out.end[t0] == ENDED_DROPPED)
    sp = on & ~near_ego
    return {"start_past": sp, "past_dropped": dropped.sum(axis=1), "past_dropped_ego": near_ego.sum(axis=1)}
