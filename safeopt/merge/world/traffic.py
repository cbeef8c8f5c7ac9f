"""One batch of episodes' worlds: every vehicle of the recording near each merge, as padded arrays.

An episode is one recorded merge: state 0 is its first recorded frame, the ego starts where the
human was. Its world holds every track of the same file (:mod:`safeopt.merge.world.tracks`) that
exists during the episode, except the ego's own car (the ego replaces it, so it is never an
obstacle). What each vehicle does between its records depends on the traffic mode:

- ``replay`` (the thesis's setting): a vehicle appears at its first record and follows its
  records (linearly interpolated across the holes the track building bridged); past its last record
  it keeps its last speed in its lane for :data:`REPLAY_HOLD_FRAMES` frames, then leaves. The
  episode lasts the human's recording plus ``extra_frames``; an episode the recording stops
  before it is resolved is ``unresolved``.
- ``closed``: a vehicle exists from the episode's first frame, or enters at the upstream edge
  :data:`ENTRY_Y_FT`; before its first record it drives its lead-in
  (:mod:`safeopt.merge.world.entry`: back from its first record at its first recorded speed, but
  never closer than IDM's spacing to the car ahead in its lane nor onto a recorded car behind);
  it follows its records and then its **lead-out** (:mod:`safeopt.merge.world.past`: its last record
  moved on at its last speed with lane keeping, within the vehicle limits, never closer than s0
  behind the vehicle ahead in its lane), and wherever it reacts drives by IDM with lane keeping
  (:mod:`safeopt.merge.world.motion`); where its lead-out ends it leaves. A vehicle whose records
  ended before the episode's first frame, and that has not left, starts at state 0 where its
  lead-out puts it then and follows it; one whose lead-out was dropped (no admissible place),
  or that would start within :data:`START_CLEARANCE_FT` of the ego, is left out and counted
  (``past_dropped``, ``past_dropped_ego``). The episode runs until the ego merges, collides
  or reaches the gore (at most ``closed_extra_frames`` past the human's recording).

Every array of :class:`EpisodeWorld` is padded: n episodes, K vehicles (the largest count of any
episode), H + 1 states. Vehicles leave the world when their rear passes :data:`EXIT_Y_FT`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np

from safeopt.errors import ModelError
from safeopt.merge.data import LANE5_CENTRE_FT, Merge
from safeopt.merge.kinematics import smoothed_velocity
from safeopt.merge.world.dense import dense_track
from safeopt.merge.world.entry import LeadIns, lead_ins
from safeopt.merge.world.idm import IDMParams
from safeopt.merge.world.limits import LANE_WIDTH_FT
from safeopt.merge.world.tracks import Tracks

__all__ = ["TRAFFIC_MODES", "ENTRY_Y_FT", "EXIT_Y_FT", "REPLAY_HOLD_FRAMES", "LANE_KEEP_STEP_FT",
           "START_CLEARANCE_FT", "LANE5_CENTRE_FT", "LANE5_RIGHT_LINE_FT", "LANE_CHANGE_MIN_STEP_FT", "lane_centre",
           "lane_left_line", "lane_keeping",
           "WorldConfig", "EpisodeWorld", "episode_world", "overlapping_pairs", "past_start_counts"]

TRAFFIC_MODES: tuple[str, ...] = ("replay", "closed")
#: Upstream edge of the NGSIM US-101 study area (Local_Y origin), where closed-world vehicles enter, ft.
ENTRY_Y_FT = 0.0
#: Vehicles whose rear passes this Local_Y have left the merge area, ft (the gore is at 1344.5).
EXIT_Y_FT = 1500.0
#: Lane keeping: past its records a vehicle moves towards the centre of the lane it is in
#: (:func:`lane_centre`) by at most this much per frame (it completes the lane change its records
#: stopped in, at 2 ft/s), ft/frame.
LANE_KEEP_STEP_FT = 0.2
#: A vehicle moving away from its lane's centre faster than this is changing lanes
#: (:func:`lane_keeping`), ft/frame (1 ft/s). Over the last second of the target-lane tracks' records,
#: 1-3 % of those ending in the middle of lane 5 (51-53 ft) move outward faster than that, 91 % of
#: those ending at 58-59 ft do (median +3.0 ft/s: cars leaving for the auxiliary lane).
LANE_CHANGE_MIN_STEP_FT = 0.1
#: The lanes are 12 ft wide around lane 5's measured centre
#: (:data:`~safeopt.merge.data.LANE5_CENTRE_FT`, 52.7 ft): lane 5 is 46.7-58.7 ft, the auxiliary lane
#: 58.7-70.7 ft. A grid from the road's left edge (lane 5 at 48-60 ft, before) put lane 5's centre
#: 1.3 ft right of where its cars drive, towards the merging cars.
#: The lane line between lane 5 and the auxiliary lane, ft.
LANE5_RIGHT_LINE_FT = LANE5_CENTRE_FT + 0.5 * LANE_WIDTH_FT
#: The lane lines are at LANE_GRID_ORIGIN_FT + 12 k ft.
LANE_GRID_ORIGIN_FT = LANE5_RIGHT_LINE_FT - 5 * LANE_WIDTH_FT
#: Replay: frames a vehicle is kept past its last record (at its last speed, in its lane); after
#: that the data cannot tell where it is and it leaves the replayed world.
REPLAY_HOLD_FRAMES = 20
#: Closed: a vehicle past its records at state 0 starts only if its box is at least this far from the
#: ego's (the unsafe distance of :mod:`safeopt.merge.metrics`: no start conflict), ft.
START_CLEARANCE_FT = 3.3
#: Slowest speed used to estimate when a vehicle leaves past its records, ft/frame.
_MIN_ENTRY_STEP = 0.1
#: The fields of :class:`EpisodeWorld` that are not per episode: the flat arrays its tracks index into.
_SHARED_FIELDS = frozenset({"config", "dx", "dy", "dvx", "dvy", "drecorded", "lx", "ly", "lvx", "lvy", "ox", "oy",
                            "ovx", "ovy"})


def lane_left_line(x: np.ndarray) -> np.ndarray:
    """The left lane line of the 12 ft lane that lateral position ``x`` (ft) is in (lane 5: 46.7 ft); the
    auxiliary lane (58.7-70.7 ft) is the rightmost (the ramp's rows lie on its strip, at 59-72 ft)."""
    line = np.floor((np.asarray(x) - LANE_GRID_ORIGIN_FT) / LANE_WIDTH_FT) * LANE_WIDTH_FT + LANE_GRID_ORIGIN_FT
    return np.minimum(line, LANE5_RIGHT_LINE_FT)


def lane_keeping(x: np.ndarray, vx: np.ndarray) -> np.ndarray:
    """The lateral displacement of lane keeping, ft/frame: towards the centre of the lane the vehicle is
    in, at most :data:`LANE_KEEP_STEP_FT`; a vehicle whose last lateral displacement ``vx`` (ft/frame)
    carries it **away** from that centre faster than :data:`LANE_CHANGE_MIN_STEP_FT` is changing lanes
    and keeps to the centre of the lane it is heading into (its records showed the lane change; it
    completes it instead of turning back). Arrays of one shape, ft."""
    x, vx = np.asarray(x, float), np.asarray(vx, float)
    centre = lane_centre(x)
    outward = (np.abs(vx) > LANE_CHANGE_MIN_STEP_FT) & (np.sign(vx) == np.sign(x - centre))
    target = np.where(outward, centre + np.sign(vx) * LANE_WIDTH_FT, centre)
    target = np.minimum(target, LANE5_RIGHT_LINE_FT + 0.5 * LANE_WIDTH_FT)  # no lane right of the auxiliary lane
    return np.clip(target - x, -LANE_KEEP_STEP_FT, LANE_KEEP_STEP_FT)


def lane_centre(x: np.ndarray) -> np.ndarray:
    """The centre of the 12 ft lane that lateral position ``x`` (ft) is in (lane 5:
    :data:`LANE5_CENTRE_FT`, 52.7 ft)."""
    return lane_left_line(x) + 0.5 * LANE_WIDTH_FT


@dataclass(frozen=True)
class WorldConfig:
    """Traffic options: ``traffic`` in :data:`TRAFFIC_MODES`; ``extra_frames``: replay states past the
    human's last frame (the human merged one frame after it, so at least 1); ``closed_extra_frames``:
    the closed world's limit past the human's recording (an ego still on the ramp then is
    ``unresolved``, reason ``time_limit``); ``idm``: the car-following model of the closed world;
    ``fill``, ``fill_seed``: the closed world's synthetic lane-5 traffic (:mod:`~safeopt.merge.world.fill`:
    ``"none"`` or ``"measured"``) and its seed."""

    traffic: str = "replay"
    extra_frames: int = 20
    closed_extra_frames: int = 400
    idm: IDMParams = field(default_factory=IDMParams)
    fill: str = "none"
    fill_seed: int = 0

    def __post_init__(self) -> None:
        if self.traffic not in TRAFFIC_MODES:
            raise ModelError(f"WorldConfig.traffic must be one of {', '.join(TRAFFIC_MODES)}, got {self.traffic!r}")
        for name in ("extra_frames", "closed_extra_frames"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ModelError(f"WorldConfig.{name} must be an integer >= 1 (frames), got {v!r}")

    @property
    def closed(self) -> bool:
        """True for the closed traffic mode."""
        return self.traffic == "closed"


@dataclass(frozen=True, eq=False)
class EpisodeWorld:
    """The worlds of n episodes (see the module docstring); vehicles' planned states come from
    :meth:`planned` one state at a time (the simulator's closed loop changes what follows).

    Episodes, (n,): ``merge_ids``, ``merge_index`` (position in the merges given), ``frame0`` (NGSIM
    frame of state 0), ``last`` (the last state an episode may reach), ``n_frames`` (recorded frames of
    the human); ego: ``ego_x0``, ``ego_y0``, ``ego_speed0`` (ft/s), ``ego_length``, ``ego_width``;
    ``human_x``, ``human_y`` (n, H + 1) ft, NaN past the recording.
    Vehicles, (n, K): ``track`` (track id, -1 padding), ``kind``, ``length``, ``width`` (ft),
    ``entry`` (first state present, -1 never), ``boundary_entry`` (it enters after state 0: at the
    upstream edge in ``closed``, at its first record in ``replay``), ``plan_end`` (last state of its
    records, may be < 0 or > H). The dense tracks: ``dense_offset``, ``dense_first`` (NGSIM frame),
    ``dense_len`` (n, K) into the flat (D,) arrays ``dx``, ``dy``, ``dvx``, ``dvy`` (ft, ft/frame) and
    ``drecorded``; closed-world lead-ins (:mod:`~safeopt.merge.world.entry`): ``lead_offset``,
    ``lead_len`` (n, K) into the flat ``lx``, ``ly``, ``lvx``, ``lvy`` (ft, ft/frame), the states before
    the first record (a target-lane car that came into lane 5 from lane 4 drives its lane change there).
    Closed: the lead-outs past the records (:mod:`~safeopt.merge.world.past`, the plan after the last
    record): ``out_offset``, ``out_len`` (n, K) into the flat ``ox``, ``oy``, ``ovx``, ``ovy``, and
    ``out_end`` (n, K): how it ends (``ENDED_*``, -1 none); the car leaves where it ends by leaving the
    study area or by a drop, instead of driving on by IDM. Vehicles past their records at state 0, (n, K):
    ``start_past`` (it starts on its lead-out); (n,) ``past_dropped`` (its
    lead-out ended without leaving: no admissible place) and ``past_dropped_ego`` (it would start
    within :data:`START_CLEARANCE_FT` of the ego); both never present.
    """

    config: WorldConfig
    merge_ids: tuple[str, ...]
    merge_index: np.ndarray
    frame0: np.ndarray
    last: np.ndarray
    n_frames: np.ndarray
    ego_x0: np.ndarray
    ego_y0: np.ndarray
    ego_speed0: np.ndarray
    ego_length: np.ndarray
    ego_width: np.ndarray
    human_x: np.ndarray
    human_y: np.ndarray
    track: np.ndarray
    kind: np.ndarray
    length: np.ndarray
    width: np.ndarray
    entry: np.ndarray
    boundary_entry: np.ndarray
    plan_end: np.ndarray
    dense_offset: np.ndarray
    dense_first: np.ndarray
    dense_len: np.ndarray
    lead_offset: np.ndarray
    lead_len: np.ndarray
    out_offset: np.ndarray
    out_len: np.ndarray
    out_end: np.ndarray
    ox: np.ndarray
    oy: np.ndarray
    ovx: np.ndarray
    ovy: np.ndarray
    ly: np.ndarray
    lvy: np.ndarray
    lx: np.ndarray
    lvx: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    dvx: np.ndarray
    dvy: np.ndarray
    drecorded: np.ndarray
    start_past: np.ndarray
    past_dropped: np.ndarray
    past_dropped_ego: np.ndarray

    @property
    def n(self) -> int:
        """Number of episodes."""
        return int(self.frame0.shape[0])

    @property
    def k(self) -> int:
        """Vehicles per episode (padded)."""
        return int(self.track.shape[1])

    @property
    def horizon(self) -> int:
        """H, the largest state index."""
        return int(self.last.max())

    def take(self, rows) -> EpisodeWorld:
        """The worlds of the episodes ``rows`` ((m,) indices into this world's n, in that order): every
        per-episode array restricted to them, the flat arrays of the tracks shared (not copied). Each
        episode's world is its own, so an episode's planned states are the same in either."""
        rows = np.asarray(rows, int)
        own = {f.name: getattr(self, f.name) for f in fields(self)}
        return EpisodeWorld(**{k: v if k in _SHARED_FIELDS else tuple(v[i] for i in rows) if k == "merge_ids"
                               else v[rows] for k, v in own.items()})

    def planned(self, s: int) -> dict[str, np.ndarray]:
        """The vehicles' planned states at state ``s``, each (n, K): ``x``, ``y``, ``vx``, ``vy``,
        ``present``, ``recorded`` (a real record), ``in_plan`` (False in ``closed`` past the records:
        IDM's turn)."""
        k = (self.frame0[:, None] + s) - self.dense_first
        real = self.track >= 0
        span = np.maximum(self.dense_len, 1)
        inside = (k >= 0) & (k < self.dense_len) & real
        at = self.dense_offset + np.clip(k, 0, span - 1)
        x, y, vx, vy = self.dx[at], self.dy[at], self.dvx[at], self.dvy[at]
        before, after = (k < 0) & real, (k >= self.dense_len) & real
        if self.config.closed:
            j = k + self.lead_len
            lead = before & (j >= 0)
            at_lead = self.lead_offset + np.clip(j, 0, np.maximum(self.lead_len - 1, 0))
            x, y = np.where(lead, self.lx[at_lead], x), np.where(lead, self.ly[at_lead], y)
            vx, vy = np.where(lead, self.lvx[at_lead], vx), np.where(lead, self.lvy[at_lead], vy)
            vx = np.where(before & ~lead, 0.0, vx)
            m = k - self.dense_len  # past its records: its lead-out, while it lasts
            out = after & (m < self.out_len)
            at_out = self.out_offset + np.clip(m, 0, np.maximum(self.out_len - 1, 0))
            x, y = np.where(out, self.ox[at_out], x), np.where(out, self.oy[at_out], y)
            vx, vy = np.where(out, self.ovx[at_out], vx), np.where(out, self.ovy[at_out], vy)
            present = inside | lead | out
            in_plan = present
        else:  # past the records: the last speed, lane keeping, for at most REPLAY_HOLD_FRAMES
            m = k - span + 1
            y = np.where(after, y + vy * m, y)
            to_centre = np.clip(lane_centre(x) - x, -LANE_KEEP_STEP_FT * m, LANE_KEEP_STEP_FT * m)
            x = np.where(after, x + to_centre, x)
            vx = np.where(after, np.where(np.abs(to_centre) < LANE_KEEP_STEP_FT * m, 0.0,
                                          np.sign(to_centre) * LANE_KEEP_STEP_FT), vx)
            present = inside | (after & (m <= REPLAY_HOLD_FRAMES))
            in_plan = present
        present = present & (y - self.length < EXIT_Y_FT) & (s <= self.last[:, None])
        return {"x": x, "y": y, "vx": vx, "vy": vy, "present": present, "in_plan": in_plan & present,
                "recorded": inside & self.drecorded[at]}


def _dense_tracks(tracks: Tracks, wanted: np.ndarray):
    """Flat dense arrays (records, linear interpolation across holes, smoothed velocities) of the
    tracks ``wanted``; returns (offset, first frame, length) per wanted track and the arrays."""
    parts, offs, firsts, lens = [], [], [], []
    off = 0
    for t in wanted:
        f, grid, x, y, vy = dense_track(tracks, t)
        rec = np.zeros(grid.shape[0], bool)
        rec[f - f[0]] = True
        parts.append((x, y, np.nan_to_num(smoothed_velocity(x)), vy, rec))
        offs.append(off)
        firsts.append(int(f[0]))
        lens.append(grid.shape[0])
        off += grid.shape[0]
    # one trailing element, so that padding columns (offset 0) index a valid entry even without tracks
    cat = [np.concatenate([p[c] for p in parts] + [np.zeros(1)]) for c in range(5)]
    return np.array(offs, int), np.array(firsts, int), np.array(lens, int), cat


def _candidates(tracks: Tracks, merges: Sequence[Merge], merge_index: np.ndarray, last: np.ndarray,
                lead: LeadIns | None, out=None):
    """Per episode, the tracks of its file that can exist during it (never the ego's own); closed
    (``lead``, ``out``: the lead-ins and lead-outs): from a lead-in's first state to a lead-out's last."""
    first, final = tracks.first_frame(), tracks.last_frame()
    y_last = tracks.y[tracks.offsets[1:] - 1]
    v_last = np.maximum(0.1 * tracks.speed[tracks.offsets[1:] - 1], _MIN_ENTRY_STEP)
    start = first if lead is None else lead.first
    end = final + np.maximum(EXIT_Y_FT - y_last, 0.0) / v_last + 1
    if out is not None:  # a dropped lead-out stays a candidate as long as its last speed would carry it
        from safeopt.merge.world.past import ENDED_DROPPED

        end = np.where(out.end == ENDED_DROPPED, np.maximum(end, final + out.length), final + out.length)
    found = []
    for i, mi in enumerate(merge_index):
        m = merges[mi]
        f0, f1 = int(m.frame[0]), int(m.frame[0]) + int(last[i])
        c = np.flatnonzero((tracks.source == m.source) & (start <= f1) & (end >= f0))
        found.append(c[c != tracks.merge_track[mi]])
    return found


def episode_world(tracks: Tracks, merges: Sequence[Merge], config: WorldConfig = WorldConfig(),
                  *, merge_index: Sequence[int] | None = None) -> EpisodeWorld:
    """The worlds of the episodes of ``merges[merge_index]`` (default: every merge); ``tracks`` must
    have been built from ``merges`` (:func:`~safeopt.merge.world.tracks.build_tracks`)."""
    idx = np.arange(len(merges)) if merge_index is None else np.asarray(merge_index, int)
    if idx.size == 0:
        raise ModelError("episode_world needs at least one episode")
    if tracks.merge_track.shape[0] != len(merges):
        raise ModelError(f"the tracks were built from {tracks.merge_track.shape[0]} merges, not these {len(merges)}; "
                         "build them with build_tracks(merges)")
    from safeopt.merge.world.fill import world_tracks  # the closed world's synthetic traffic

    tracks = world_tracks(tracks, merges, config)
    T = np.array([merges[i].n_frames for i in idx])
    last = T - 1 + (config.closed_extra_frames if config.closed else config.extra_frames)
    lead = _lead_ins(tracks, config.idm) if config.closed else None
    out = _lead_outs(tracks, config.idm, lead) if config.closed else None
    cand = _candidates(tracks, merges, idx, last, lead, out)
    n, K = idx.size, max(max(len(c) for c in cand), 1)
    track = np.full((n, K), -1)
    for i, c in enumerate(cand):
        track[i, : len(c)] = c
    wanted = np.unique(track[track >= 0])
    offs, firsts, lens, (dx, dy, dvx, dvy, drec) = _dense_tracks(tracks, wanted)
    pos = np.searchsorted(wanted, np.maximum(track, 0))
    real = track >= 0
    t0 = np.maximum(track, 0)
    frame0 = np.array([int(merges[i].frame[0]) for i in idx])
    dense_first = np.where(real, firsts[pos] if wanted.size else 0, 0)
    dense_len = np.where(real, lens[pos] if wanted.size else 0, 0)
    if lead is not None:
        entry = np.maximum(lead.first[t0] - frame0[:, None], 0)
        lead_len, lead_off, ly, lvy = np.where(real, lead.length[t0], 0), lead.offset[t0], lead.y, lead.vy
        lx, lvx = lead.x, lead.vx
    else:
        lead_len, lead_off, ly, lvy = np.zeros((n, K), int), np.zeros((n, K), int), np.zeros(1), np.zeros(1)
        lx, lvx = np.zeros(1), np.zeros(1)
        entry = np.maximum(dense_first - frame0[:, None], 0)
    ego0 = [np.array([getattr(merges[i], a)[0] for i in idx]) for a in ("x", "y")]
    ego_size = [np.array([getattr(merges[i], a) for i in idx]) for a in ("length", "width")]
    from safeopt.merge.world.past import episode_lead_outs, past_starts  # past.py builds on this module

    start = past_starts(tracks, out, track, frame0, dense_first + dense_len - 1,
                        (*ego0, *ego_size))
    past0 = real & (frame0[:, None] > dense_first + dense_len - 1)  # past its records at state 0
    # the lead-outs past the records (of a car past them at state 0 only where it starts on it)
    lead_out = episode_lead_outs(out, t0, real & (~past0 | start["start_past"]))
    entry = np.where(past0 & config.closed, np.where(start["start_past"], 0, -1), entry)
    entry = np.where(real & (entry <= last[:, None]), entry, -1).astype(int)
    hx, hy = np.full((n, int(last.max()) + 1), np.nan), np.full((n, int(last.max()) + 1), np.nan)
    for i, mi in enumerate(idx):
        hx[i, : T[i]], hy[i, : T[i]] = merges[mi].x, merges[mi].y
    return EpisodeWorld(
        config=config, merge_ids=tuple(merges[i].merge_id for i in idx), merge_index=idx, frame0=frame0,
        last=last, n_frames=T, ego_x0=np.array([merges[i].x[0] for i in idx]),
        ego_y0=np.array([merges[i].y[0] for i in idx]), ego_speed0=np.array([merges[i].vel[0] for i in idx]),
        ego_length=np.array([merges[i].length for i in idx]), ego_width=np.array([merges[i].width for i in idx]),
        human_x=hx, human_y=hy, track=track, kind=np.where(real, tracks.kind[t0], -1),
        length=np.where(real, tracks.length[t0], 0.0), width=np.where(real, tracks.width[t0], 0.0),
        entry=entry, boundary_entry=entry > 0,
        plan_end=np.where(real, dense_first + dense_len - 1 - frame0[:, None], -1),
        dense_offset=np.where(real, offs[pos] if wanted.size else 0, 0), dense_first=dense_first,
        dense_len=dense_len, lead_offset=lead_off, lead_len=lead_len, ly=ly, lvy=lvy, lx=lx, lvx=lvx,
        dx=dx, dy=dy, dvx=dvx, dvy=dvy, drecorded=drec.astype(bool), **start, **lead_out,
    )


def past_start_counts(world: EpisodeWorld) -> dict[str, int]:
    """The closed world's vehicles past their records at state 0, over all episodes: ``placed`` (on
    their lead-outs), ``dropped`` (no admissible place left), ``dropped_ego`` (within
    :data:`START_CLEARANCE_FT` of the ego)."""
    return {"placed": int(world.start_past.sum()), "dropped": int(world.past_dropped.sum()),
            "dropped_ego": int(world.past_dropped_ego.sum())}


_LEAD_CACHE: dict = {}


def _lead_ins(tracks: Tracks, idm: IDMParams) -> LeadIns:
    """:func:`~safeopt.merge.world.entry.lead_ins` of ``tracks``, kept for the last tracks built."""
    key = (id(tracks), idm)
    if key not in _LEAD_CACHE:
        _LEAD_CACHE.clear()
        _LEAD_CACHE[key] = (tracks, lead_ins(tracks, idm, ENTRY_Y_FT))
    return _LEAD_CACHE[key][1]


def _lead_outs(tracks: Tracks, idm: IDMParams, lead: LeadIns):
    """:func:`~safeopt.merge.world.past.lead_outs` of ``tracks`` (cached there)."""
    from safeopt.merge.world.past import lead_outs  # past.py builds on this module's constants

    return lead_outs(tracks, idm, lead)


def overlapping_pairs(world: EpisodeWorld, s: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(n,) pairs of the world's vehicles (the ego not included) whose planned boxes overlap at state
    ``s``, and (n,) how many of those involve a vehicle before its first record (closed traffic:
    on its lead-in). A consistency audit of the world itself."""
    p = world.planned(s)
    x, y, L, W, P = p["x"], p["y"], world.length, world.width, p["present"]
    lat = np.abs(x[:, :, None] - x[:, None, :]) < 0.5 * (W[:, :, None] + W[:, None, :])
    lon = (y[:, :, None] - L[:, :, None] < y[:, None, :]) & (y[:, None, :] - L[:, None, :] < y[:, :, None])
    ov = lat & lon & P[:, :, None] & P[:, None, :]
    k = np.arange(world.k)
    ov[:, k, k] = False
    before = ((world.frame0[:, None] + s) < world.dense_first) & (world.track >= 0)
    extrapolated = ov & (before[:, :, None] | before[:, None, :])
    return ov.sum(axis=(1, 2)) // 2, extrapolated.sum(axis=(1, 2)) // 2
