"""One file's closed world as planned, frame by frame, without an ego: the ground the lane-5 fill is placed on.

:func:`simulate_file` moves every recorded track of one file (one 15-minute period) as the closed
world plans it (:meth:`~safeopt.merge.world.traffic.EpisodeWorld.planned`), together with a schedule
of synthetic lane-5 arrivals (:class:`Arrivals`):

- a **recorded** track exists from the first state of its lead-in (:mod:`~safeopt.merge.world.entry`,
  the same lead-ins the episodes use), follows the lead-in and its records (linear across holes)
  and, past its records, its **lead-out** (:mod:`~safeopt.merge.world.past`: its last speed with
  lane keeping, never closer than s0 behind the recorded vehicle ahead in its lane) until its rear
  passes :data:`~safeopt.merge.world.traffic.EXIT_Y_FT` or its lead-out is dropped. (An episode
  starts a vehicle past its records where its lead-out is at the episode's first frame, and drives
  it by the car-following model from there; a whole file run by it from its first frame is no
  episode's world: jams that no episode starts with build up over the 15 minutes.) A recorded
  vehicle never reacts to a synthetic one;
- a **synthetic** vehicle enters lane 5 at the upstream edge (front at
  :data:`~safeopt.merge.world.traffic.ENTRY_Y_FT`, x = 52.7 ft) at its drawn speed, at the first
  frame from its arrival on at which there is **room**: IDM's desired gap to the vehicle ahead in
  the lane, and time for the next recorded vehicle that enters lane 5 behind it (its lead-in's first
  state) to find IDM's desired gap. An arrival that finds no room before the next arrival is
  dropped: the recorded traffic took its place. It drives by IDM (desired speed: its drawn speed)
  behind the nearest vehicle ahead whose box overlaps its own laterally (recorded or synthetic;
  among all of them, where :func:`~safeopt.merge.world.nearby.leaders` looks at the next 8). In an
  episode it follows this path as its plan until it reacts, so the fill never moves a recorded track.

Every state of every vehicle is kept, so the same run gives the fill's paths, the overlaps of a
synthetic vehicle with any recorded one (where its plan, lead-in, records or lead-out, puts it) and the
lane-5 count per frame of this ground. Vectorised over the vehicles of a frame; one loop over frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.merge.data import DEFAULT_OTHER_LENGTH_FT, DEFAULT_OTHER_WIDTH_FT
from safeopt.merge.world.dense import track_plans
from safeopt.merge.world.entry import LeadIns
from safeopt.merge.world.idm import IDMParams, idm_acceleration
from safeopt.merge.world.past import LeadOuts, lead_outs
from safeopt.merge.world.tracks import Tracks
from safeopt.merge.world.traffic import (
    ENTRY_Y_FT,
    EXIT_Y_FT,
    LANE5_CENTRE_FT,
    LANE5_RIGHT_LINE_FT,
    LANE_WIDTH_FT,
    lane_keeping,
)

__all__ = ["LANE5_X_FT", "LANE5_MIN_X_FT", "LANE5_MAX_X_FT", "REGION_FT", "Arrivals", "FileRun", "simulate_file"]

#: Lane 5's centre (where synthetic vehicles drive), ft.
LANE5_X_FT = LANE5_CENTRE_FT
#: A vehicle is in lane 5 while its front centre is between these lane lines (merged cars count;
#: lane 4's cars, those coming into lane 5 from it, do not), ft.
LANE5_MIN_X_FT, LANE5_MAX_X_FT = LANE5_RIGHT_LINE_FT - LANE_WIDTH_FT, LANE5_RIGHT_LINE_FT
#: The merge region whose lane-5 density is audited, Local_Y ft.
REGION_FT = (400.0, 1340.0)
_DT = 0.1


@dataclass(frozen=True)
class Arrivals:
    """A schedule of synthetic arrivals at the upstream edge: ``frame`` (A,) NGSIM frames, increasing;
    ``speed`` (A,) ft/s (entry and desired speed)."""

    frame: np.ndarray
    speed: np.ndarray


@dataclass(frozen=True)
class FileRun:
    """The result of :func:`simulate_file` for one file.

    Synthetic paths, flat (S,): ``syn_arrival`` (index into the arrivals), ``syn_frame``, ``syn_y``
    (front, ft), ``syn_v`` (ft/s), sorted by arrival then frame; ``entered`` (A,) bool (dropped
    arrivals False); ``overlaps`` (A,) frames at which synthetic vehicle a's box overlapped a recorded
    vehicle's (where its plan puts it: lead-in, records or lead-out); ``overlaps_synthetic``:
    another synthetic one's. Per frame (F,) ``frames``, and the lane-5 vehicles in
    :data:`REGION_FT`: ``count_lead_in`` (recorded ones on their lead-ins), ``count_records`` (on
    their records), ``count_past`` (recorded ones past their records, on their lead-outs), ``count_synthetic``,
    ``speed_sum`` (ft/s, of all of them); ``count_recorded`` is the sum of the first three.
    """

    syn_arrival: np.ndarray
    syn_frame: np.ndarray
    syn_y: np.ndarray
    syn_v: np.ndarray
    entered: np.ndarray
    overlaps: np.ndarray
    overlaps_synthetic: np.ndarray
    frames: np.ndarray
    count_lead_in: np.ndarray
    count_records: np.ndarray
    count_past: np.ndarray
    count_synthetic: np.ndarray
    speed_sum: np.ndarray

    @property
    def count_recorded(self) -> np.ndarray:
        """(F,) recorded vehicles in lane 5 in the region, per frame."""
        return self.count_lead_in + self.count_records + self.count_past

    @property
    def count(self) -> np.ndarray:
        """(F,) all vehicles in lane 5 in the region, per frame."""
        return self.count_recorded + self.count_synthetic


def _plans(tracks: Tracks, ids: np.ndarray, lead: LeadIns, out: LeadOuts):
    """Per recorded track of ``ids``: first planned frame, last record's frame, last planned frame,
    offset into the flat x, y, vy (ft, ft/frame): its lead-in, its records, then its lead-out."""
    pf, pl, poff, (px, py, pv) = track_plans(tracks, ids, lead)
    n_plan = pl - pf + 1
    n_out = out.length[ids]
    xs, ys, vs = [], [], []
    for c, t in enumerate(ids):
        o, k = out.offset[t], n_out[c]
        part = slice(poff[c], poff[c] + n_plan[c])
        xs.append(np.concatenate([px[part], out.x[o:o + k]]))
        ys.append(np.concatenate([py[part], out.y[o:o + k]]))
        vs.append(np.concatenate([pv[part], out.vy[o:o + k]]))
    off = np.concatenate([[0], np.cumsum(n_plan + n_out)[:-1]]).astype(int)
    cat = [np.concatenate(a + [np.zeros(1)]) for a in (xs, ys, vs)]
    return pf, pl, pl + n_out, off, cat


def _room(idm: IDMParams, v: float, ahead_y, ahead_rear, ahead_v, next_entry_dt: float, next_entry_v: float) -> bool:
    """Room at the edge for a vehicle entering at speed ``v`` (ft/s): IDM's desired gap to the nearest
    vehicle ahead in the lane (rears ``ahead_rear``, fronts ``ahead_y``, speeds ``ahead_v``), and
    ``next_entry_dt`` s until the next recorded vehicle enters behind it at ``next_entry_v``."""
    if ahead_y.size:
        j = int(np.argmin(ahead_y))
        if ahead_rear[j] - ENTRY_Y_FT < float(idm.desired_gap(np.array(v), np.array(v - ahead_v[j]))):
            return False
    if np.isfinite(next_entry_dt):
        need = float(idm.desired_gap(np.array(next_entry_v), np.array(next_entry_v - v)))
        if v * next_entry_dt - DEFAULT_OTHER_LENGTH_FT < need:
            return False
    return True


def simulate_file(tracks: Tracks, ids: np.ndarray, lead: LeadIns, arrivals: Arrivals, frames: np.ndarray,
                  idm: IDMParams, banned: np.ndarray | None = None, out: LeadOuts | None = None) -> FileRun:
    """Run one file's recorded tracks ``ids`` (their lead-ins ``lead`` and lead-outs ``out``, by
    default :func:`~safeopt.merge.world.past.lead_outs`) and the synthetic ``arrivals`` over
    ``frames`` (consecutive NGSIM frames), see the module docstring; arrivals marked ``banned`` (A,)
    are left out. Returns a :class:`FileRun`."""
    M, A = ids.size, arrivals.frame.size
    banned = np.zeros(A, bool) if banned is None else banned
    pf, pl, pe, poff, (px, py, pv) = _plans(tracks, ids, lead, lead_outs(tracks, idm, lead) if out is None else out)
    V = M + A
    L = np.concatenate([tracks.length[ids], np.full(A, DEFAULT_OTHER_LENGTH_FT)])
    W = np.concatenate([tracks.width[ids], np.full(A, DEFAULT_OTHER_WIDTH_FT)])
    syn = np.arange(V) >= M
    x, y, v, v0 = np.zeros(V), np.zeros(V), np.zeros(V), np.zeros(V)
    v0[M:] = arrivals.speed
    alive, gone = np.zeros(V, bool), np.zeros(V, bool)
    entered, overlaps, over_syn = np.zeros(A, bool), np.zeros(A, int), np.zeros(A, int)
    in_lane5 = np.abs(px[poff] - LANE5_X_FT) < 0.5 * (W[:M] + DEFAULT_OTHER_WIDTH_FT)
    entry_frames = np.sort(pf[in_lane5])
    entry_v = 10.0 * pv[poff][in_lane5][np.argsort(pf[in_lane5])]
    nf = frames.size
    counts = np.zeros((4, nf))  # lead-in, records, lead-out, synthetic
    v_sum = np.zeros(nf)
    rf = pf + lead.length[ids]  # first record
    out_a, out_f, out_y, out_v = [], [], [], []
    nxt = 0  # the next arrival waiting at the edge
    for k, f in enumerate(frames):
        start = np.flatnonzero((pf == f) & ~gone[:M])
        if start.size:
            alive[start], o = True, poff[start]
            x[start], y[start], v[start] = px[o], py[o], 10.0 * pv[o]
        while nxt < A and (banned[nxt] or (nxt + 1 < A and arrivals.frame[nxt + 1] <= f)):
            nxt += 1  # banned, or its time passed without room: dropped
        if nxt < A and arrivals.frame[nxt] <= f:
            lane = alive & (np.abs(x - LANE5_X_FT) < 0.5 * (W + DEFAULT_OTHER_WIDTH_FT)) & (y > ENTRY_Y_FT)
            e = np.searchsorted(entry_frames, f, side="right")
            dt = (entry_frames[e] - f) * _DT if e < entry_frames.size else np.inf
            ev = entry_v[e] if e < entry_frames.size else 0.0
            if _room(idm, float(arrivals.speed[nxt]), y[lane], y[lane] - L[lane], v[lane], dt, ev):
                i = M + nxt
                alive[i], entered[nxt] = True, True
                x[i], y[i], v[i] = LANE5_X_FT, ENTRY_Y_FT, arrivals.speed[nxt]
                nxt += 1
        act = np.flatnonzero(alive)
        rec_act = np.where(syn[act], M, act)
        phase = np.where(syn[act], 3, np.where(f > np.append(pl, 0)[rec_act], 2, f >= np.append(rf, 0)[rec_act]))
        _audit(k, act, phase, x, y, v, L, W, syn, M, overlaps, over_syn, counts, v_sum)
        s_act = act[syn[act]]
        out_a.append(s_act - M)
        out_f.append(np.full(s_act.size, f))
        out_y.append(y[s_act])
        out_v.append(v[s_act])
        _step(act, f, x, y, v, v0, L, W, syn, M, pf, pe, poff, px, py, pv, idm)
        ended = np.zeros(V, bool)
        ended[:M] = f + 1 > pe  # a recorded vehicle whose lead-out ends (it left, or was dropped)
        leave = alive & ((y - L >= EXIT_Y_FT) | ended)
        alive &= ~leave
        gone |= leave
    a, fr, yy, vv = (np.concatenate(p) if p else np.zeros(0) for p in (out_a, out_f, out_y, out_v))
    order = np.lexsort((fr, a))
    return FileRun(syn_arrival=a[order].astype(int), syn_frame=fr[order].astype(int), syn_y=yy[order],
                   syn_v=vv[order], entered=entered, overlaps=overlaps, overlaps_synthetic=over_syn,
                   frames=frames, count_lead_in=counts[0], count_records=counts[1], count_past=counts[2],
                   count_synthetic=counts[3], speed_sum=v_sum)


def _audit(k, act, phase, x, y, v, L, W, syn, M, overlaps, over_syn, counts, v_sum) -> None:
    """Frame k's overlaps of synthetic vehicles (with recorded, with synthetic ones) and lane-5 counts."""
    s = act[syn[act]]
    if s.size:
        lat = np.abs(x[s][:, None] - x[act][None, :]) < 0.5 * (W[s][:, None] + W[act][None, :])
        lon = (y[s][:, None] - L[s][:, None] < y[act][None, :]) & (y[act][None, :] - L[act][None, :] < y[s][:, None])
        ov = lat & lon & (s[:, None] != act[None, :])
        overlaps[s - M] += ov[:, ~syn[act]].any(axis=1)
        over_syn[s - M] += ov[:, syn[act]].any(axis=1)
    m = (x[act] >= LANE5_MIN_X_FT) & (x[act] < LANE5_MAX_X_FT) & (y[act] >= REGION_FT[0]) & (y[act] <= REGION_FT[1])
    counts[:, k] = np.bincount(phase[m].astype(int), minlength=4)
    v_sum[k] = float(v[act][m].sum())


def _leaders(xs, ys, ws, x, y, length, width) -> tuple[np.ndarray, np.ndarray]:
    """(S,) the leader of each of S vehicles at ``xs``, ``ys`` (widths ``ws``) among the P vehicles ``x``,
    ``y``, ``length``, ``width`` (the nearest one ahead whose box overlaps its own laterally; index into
    the P, -1 where none) and the gap to it (its rear - own front, ft; inf where none)."""
    ahead = (np.abs(xs[:, None] - x[None, :]) < 0.5 * (ws[:, None] + width[None, :])) & (y[None, :] > ys[:, None])
    key = np.where(ahead, y[None, :], np.inf)
    j = np.argmin(key, axis=1)
    has = np.isfinite(key[np.arange(ys.size), j])
    return np.where(has, j, -1), np.where(has, y[j] - length[j] - ys, np.inf)


def _step(act, f, x, y, v, v0, L, W, syn, M, pf, pe, poff, px, py, pv, idm) -> None:
    """Move the vehicles ``act`` from frame f to f + 1 in place (see the module docstring): the
    recorded ones along their plans (those whose plan ends at f stay and leave), the synthetic ones
    by IDM behind the nearest vehicle ahead in their lane (only theirs are looked for)."""
    if act.size == 0:
        return
    s_act = syn[act]
    ia = act[s_act]
    if ia.size:
        lead, gap = _leaders(x[ia], y[ia], W[ia], x[act], y[act], L[act], W[act])
        has = lead >= 0
        v_lead = np.where(has, v[act[np.maximum(lead, 0)]], v[ia])
        acc = idm_acceleration(idm, v[ia], v0[ia], np.where(has, gap, np.inf), v_lead)
        v_new = np.maximum(v[ia] + acc * _DT, 0.0)
        y[ia] = y[ia] + 0.5 * (v[ia] + v_new) * _DT
        x[ia] = x[ia] + lane_keeping(x[ia], np.zeros(ia.size))
        v[ia] = v_new
    ip = act[~s_act]
    ip = ip[f + 1 <= pe[ip]]
    if ip.size:
        o = poff[ip] + (f + 1 - pf[ip])
        x[ip], y[ip], v[ip] = px[o], py[o], 10.0 * pv[o]
