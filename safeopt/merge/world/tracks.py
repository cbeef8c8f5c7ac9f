"""Every vehicle of the processed files as one track: an identity, one size, a state per frame.

Coordinates are NGSIM feet (``x`` = Local_X, lateral; ``y`` = Local_Y of the vehicle's FRONT), frames
of 0.1 s. The tracks are built once, per file, in these steps (``docs/merging.md`` explains why):

1. **Merging cars** come from their own rows (file, Vehicle_ID), with their recorded length and width.
2. **Lane-5 records** are every yielding record (its front is known) and every front record (its
   rear is known) of every merge of the file; identical records (one car seen by several merges)
   are kept once, and a record that is a merging car's own row at that frame (a merging car driving
   in the 50-59 ft band is another merge's neighbour) is that car, not a new one.
3. **Chains**: records of one kind are linked frame to frame by continuity (the position predicted
   from the recorded speed within :data:`LINK_Y_FT`, the lateral position within :data:`LINK_X_FT`).
4. **Pairs**: a yielding chain and a front chain with, at common frames, the yielding front
   8-30 ft ahead of the front rear at the same x are one car; the differences measure its length.
5. **Gaps**: a track's last record is linked to a later track's first record (up to
   :data:`MAX_GAP_FRAMES` later) when the constant-speed prediction meets it. Where the earlier
   track is a merging car, the later one is that car after its own rows stopped: the **ego's own
   car after its recording** (a "ghost" to the merge it belongs to), which becomes part of its track.
6. **Sizes**: one length per track, the median of its measured lengths where a front/back pair gives
   them, else :data:`~safeopt.merge.data.DEFAULT_OTHER_LENGTH_FT` (15.0 ft, the median of the lengths
   the pairs measure); lane-5 widths are :data:`~safeopt.merge.data.DEFAULT_OTHER_WIDTH_FT` (6.4 ft,
   the median width of the 280 merging cars, the only widths the files measure: no lane-5 record
   gives one).

At a frame where a track has several records, the front-known ones give its front; a front record
gives ``rear + length``. Pure: no files are read here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from safeopt.errors import DataError
from safeopt.merge.data import DEFAULT_OTHER_LENGTH_FT, DEFAULT_OTHER_WIDTH_FT, Merge

__all__ = [
    "KIND_MERGING",
    "KIND_LANE5",
    "LINK_Y_FT",
    "LINK_X_FT",
    "MAX_GAP_FRAMES",
    "SAME_ROW_FT",
    "TrackAudit",
    "Tracks",
    "build_tracks",
]

#: ``Tracks.kind`` codes.
KIND_MERGING, KIND_LANE5 = 0, 1
#: Frame-to-frame continuity: longitudinal and lateral tolerance, ft.
LINK_Y_FT, LINK_X_FT = 2.0, 1.5
#: Largest hole (frames) bridged between two pieces of one track.
MAX_GAP_FRAMES = 30
#: A record this close (x and y, ft) to a merging car's own row at the same frame is that row.
SAME_ROW_FT = 0.05
#: Measured lengths outside this range (ft) are not a front/back pair of one car.
LENGTH_RANGE_FT = (8.0, 30.0)
_SPAN = 8192.0  # (frame, y) packs into one sortable float: 0 < y < 4000 ft


@dataclass(frozen=True)
class TrackAudit:
    """Counts of the track building (see the module docstring for each step)."""

    lane5_records: int
    duplicate_records: int
    own_row_records: int
    lane5_tracks: int
    measured_lengths: int
    ghost_links: int
    ghost_records: int
    conflict_frames: int
    leader_frames: int
    leaders_merging: int
    leaders_lane5: int
    leaders_dropped: int
    leader_vehicles_dropped: int
    follower_frames: int
    followers_merging: int
    followers_lane5: int
    followers_dropped: int
    follower_vehicles_dropped: int


@dataclass(frozen=True, eq=False)
class Tracks:
    """N tracks; their R records flat, sorted by track then frame.

    Per track, (N,) arrays: ``source`` (file name), ``kind`` (:data:`KIND_MERGING`,
    :data:`KIND_LANE5`), ``merge_index`` (position in the merges given, -1 for lane-5 cars),
    ``length``, ``width`` (ft), ``length_measured`` (bool); ``offsets`` (N + 1,): track i's records
    are ``offsets[i]:offsets[i + 1]``. Per record, (R,) arrays: ``frame`` (NGSIM Frame_ID), ``x``,
    ``y`` (front centre, ft), ``speed`` (recorded, ft/s), ``own_row`` (a merging car's own row).
    ``merge_track``: (n_merges,) the track of each merge's car.
    """

    source: np.ndarray
    kind: np.ndarray
    merge_index: np.ndarray
    length: np.ndarray
    width: np.ndarray
    length_measured: np.ndarray
    offsets: np.ndarray
    frame: np.ndarray
    x: np.ndarray
    y: np.ndarray
    speed: np.ndarray
    own_row: np.ndarray
    merge_track: np.ndarray
    audit: TrackAudit

    @property
    def n(self) -> int:
        """Number of tracks."""
        return int(self.kind.shape[0])

    @property
    def track_of_record(self) -> np.ndarray:
        """(R,) the track of each record."""
        return np.repeat(np.arange(self.n), np.diff(self.offsets))

    def first_frame(self) -> np.ndarray:
        """(N,) first recorded frame of each track."""
        return self.frame[self.offsets[:-1]]

    def last_frame(self) -> np.ndarray:
        """(N,) last recorded frame of each track."""
        return self.frame[self.offsets[1:] - 1]


def _pairs_nearest(key_sorted: np.ndarray, query: np.ndarray, width: int = 2) -> np.ndarray:
    """(q, 2 width) candidate indices into ``key_sorted`` around each query (clipped)."""
    j = np.searchsorted(key_sorted, query)
    cand = j[:, None] + np.arange(-width, width)[None, :]
    return np.clip(cand, 0, max(key_sorted.shape[0] - 1, 0))


def _one_to_one(a: np.ndarray, b: np.ndarray, cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Greedy matching: the edges (a, b) by increasing cost, each a and each b used once."""
    order = np.argsort(cost, kind="stable")
    a, b = a[order], b[order]
    used_a, used_b = set(), set()
    keep = np.zeros(a.shape[0], bool)
    for k in range(a.shape[0]):
        if a[k] not in used_a and b[k] not in used_b:
            used_a.add(a[k])
            used_b.add(b[k])
            keep[k] = True
    return a[keep], b[keep]


def _link_frames(frame, x, y, speed) -> tuple[np.ndarray, np.ndarray]:
    """Edges (earlier, later) between records of consecutive frames that continue each other."""
    if frame.shape[0] < 2:
        return np.zeros(0, int), np.zeros(0, int)
    key = frame * _SPAN + y
    order = np.argsort(key)
    ks = key[order]
    cand = order[_pairs_nearest(ks, (frame - 1) * _SPAN + y - 0.1 * speed)]
    dy = np.abs(y[cand] - (y[:, None] - 0.1 * speed[:, None]))
    ok = (frame[cand] == frame[:, None] - 1) & (dy < LINK_Y_FT) & (np.abs(x[cand] - x[:, None]) < LINK_X_FT)
    cost = np.where(ok, dy, np.inf)
    best = np.argmin(cost, axis=1)
    later = np.flatnonzero(np.isfinite(cost.min(axis=1)))
    return _one_to_one(cand[later, best[later]], later, cost[later, best[later]])


def _components(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) connected-component label of each node under the edges (a, b)."""
    g = coo_matrix((np.ones(a.shape[0]), (a, b)), shape=(n, n))
    return connected_components(g, directed=False)[1]


@dataclass
class _Records:
    """Lane-5 records of one file: frame, x, y (front if kind 0, rear if kind 1), speed, kind."""

    frame: np.ndarray
    x: np.ndarray
    y: np.ndarray
    speed: np.ndarray
    kind: np.ndarray

    def take(self, m) -> _Records:
        return _Records(self.frame[m], self.x[m], self.y[m], self.speed[m], self.kind[m])


def _lane5_records(merges: Sequence[Merge]) -> _Records:
    parts = []
    for m in merges:
        b, f = m.back_present, m.front_present
        parts.append((m.frame[b], m.back_x[b], m.back_y[b], m.back_vel[b], np.zeros(int(b.sum()), int)))
        parts.append((m.frame[f], m.front_x[f], m.front_rear_y[f], m.front_vel[f], np.ones(int(f.sum()), int)))
    cols = [np.concatenate([p[k] for p in parts]) for k in range(5)]
    return _Records(cols[0].astype(np.int64), *(c.astype(float) for c in cols[1:4]), cols[4])


def _own_row_mask(rec: _Records, merges: Sequence[Merge]) -> np.ndarray:
    """(r,) True where a record is a merging car's own row (front: same front; rear: same rear)."""
    fr = np.concatenate([m.frame for m in merges])
    mx = np.concatenate([m.x for m in merges])
    my = np.concatenate([m.y for m in merges])
    ml = np.concatenate([np.full(m.n_frames, m.length) for m in merges])
    hit = np.zeros(rec.frame.shape[0], bool)
    for kind, ref in ((0, my), (1, my - ml)):
        key = fr * _SPAN + ref
        order = np.argsort(key)
        sel = rec.kind == kind
        cand = order[_pairs_nearest(key[order], rec.frame[sel] * _SPAN + rec.y[sel])]
        same = ((fr[cand] == rec.frame[sel][:, None]) & (np.abs(ref[cand] - rec.y[sel][:, None]) < SAME_ROW_FT)
                & (np.abs(mx[cand] - rec.x[sel][:, None]) < SAME_ROW_FT))
        hit[np.flatnonzero(sel)] = same.any(axis=1)
    return hit


def _pair_lengths(rec: _Records, chain: np.ndarray):
    """Front/back pairs at common frames: (yield chain, front chain, length) per pair found."""
    back, front = np.flatnonzero(rec.kind == 0), np.flatnonzero(rec.kind == 1)
    if back.size == 0 or front.size == 0:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
    key = rec.frame[back] * _SPAN + rec.y[back]
    order = np.argsort(key)
    ks = key[order]
    # the first yielding front at least LENGTH_RANGE_FT[0] ahead of each front record's rear
    j = np.searchsorted(ks, rec.frame[front] * _SPAN + rec.y[front] + LENGTH_RANGE_FT[0])
    jj = np.clip(j, 0, ks.shape[0] - 1)
    b = back[order[jj]]
    L = rec.y[b] - rec.y[front]
    ok = (j < ks.shape[0]) & (rec.frame[b] == rec.frame[front]) & (L <= LENGTH_RANGE_FT[1]) \
        & (np.abs(rec.x[b] - rec.x[front]) < LINK_X_FT)
    return chain[b[ok]], chain[front[ok]], L[ok]


def _chain_lengths(n_chain, cb, cf, L, comp):
    """Per component (n_chain labels): median measured length (NaN where none); pairs whose
    length spread exceeds 1.5 ft are not trusted."""
    out = np.full(n_chain, np.nan)
    if L.size == 0:
        return out
    c = comp[cb]
    order = np.argsort(c, kind="stable")
    c, L = c[order], L[order]
    starts = np.flatnonzero(np.r_[True, c[1:] != c[:-1]])
    for s, e in zip(starts, np.r_[starts[1:], c.shape[0]]):
        vals = L[s:e]
        if np.ptp(vals) <= 1.5 or vals.shape[0] >= 3:
            out[c[s]] = float(np.median(vals))
    return out


def _ends(frame, front, x, speed, label, n_label, last: bool):
    """Per label: the frame, front, x and speed of its first (``last=False``) or last record."""
    out = {k: np.full(n_label, np.nan) for k in ("frame", "front", "x", "speed")}
    if label.size == 0:
        return out
    order = np.lexsort((frame if not last else -frame, label))
    lab = label[order]
    first = order[np.r_[True, lab[1:] != lab[:-1]]]
    ids = label[first]
    out["frame"][ids], out["front"][ids], out["x"][ids], out["speed"][ids] = \
        frame[first], front[first], x[first], speed[first]
    return out


def _link_gaps(ends: dict, starts: dict, exact_end: np.ndarray, exact_start: np.ndarray):
    """Edges (end label, start label) bridging holes of 1..MAX_GAP_FRAMES frames (see the module docstring)."""
    valid = np.flatnonzero(np.isfinite(starts["frame"]))
    if valid.size == 0:
        return np.zeros(0, int), np.zeros(0, int)
    key = starts["frame"][valid] * _SPAN + starts["front"][valid]
    order = np.argsort(key)
    ks, sv = key[order], valid[order]
    e_all = np.flatnonzero(np.isfinite(ends["frame"]))
    A, B, C = [], [], []
    for g in range(1, MAX_GAP_FRAMES + 1):
        pred = ends["front"][e_all] + 0.1 * g * ends["speed"][e_all]
        cand = sv[_pairs_nearest(ks, (ends["frame"][e_all] + g) * _SPAN + pred, width=3)]
        tol = 3.0 + 0.2 * g + np.where(exact_end[e_all][:, None] & exact_start[cand], 0.0, 6.0)
        dy = np.abs(starts["front"][cand] - pred[:, None])
        ok = ((starts["frame"][cand] == ends["frame"][e_all][:, None] + g) & (dy < tol)
              & (np.abs(starts["x"][cand] - ends["x"][e_all][:, None]) < 2.0 + 0.1 * g)
              & (cand != e_all[:, None]))
        r, c = np.nonzero(ok)
        A.append(e_all[r])
        B.append(cand[r, c])
        C.append(g + dy[r, c] / tol[r, c])
    return _one_to_one(np.concatenate(A), np.concatenate(B), np.concatenate(C))


def _file_tracks(merges: Sequence[Merge], first_merge: int):
    """The tracks of one file: (per-track dict, per-record dict, counts)."""
    rec = _lane5_records(merges)
    n_raw = rec.frame.shape[0]
    sig = np.stack([rec.frame, rec.kind, np.round(rec.x, 3), np.round(rec.y, 3)], axis=1)
    _, first = np.unique(sig, axis=0, return_index=True)
    rec = rec.take(np.sort(first))
    n_dup = n_raw - rec.frame.shape[0]
    own = _own_row_mask(rec, merges)
    rec = rec.take(~own)
    r = rec.frame.shape[0]
    # 3. chains per kind
    A, B = [], []
    for kind in (0, 1):
        idx = np.flatnonzero(rec.kind == kind)
        a, b = _link_frames(rec.frame[idx], rec.x[idx], rec.y[idx], rec.speed[idx])
        A.append(idx[a])
        B.append(idx[b])
    chain = _components(r, np.concatenate(A), np.concatenate(B)) if r else np.zeros(0, int)
    # 4. front/back pairs
    cb, cf, L = _pair_lengths(rec, chain)
    n_chain = int(chain.max()) + 1 if r else 0
    comp = _components(n_chain, cb, cf) if n_chain else np.zeros(0, int)
    lab = comp[chain] if r else chain
    n_lab = int(lab.max()) + 1 if r else 0
    length = _chain_lengths(n_lab, cb, cf, L, comp)
    front = np.where(rec.kind == 0, rec.y, rec.y + np.nan_to_num(length[lab], nan=DEFAULT_OTHER_LENGTH_FT))
    exact = (rec.kind == 0) | np.isfinite(length[lab])
    # 5. holes, and merging cars continued by lane-5 records (the ghosts); merging labels follow
    n_m = len(merges)
    m_last = {"frame": np.array([m.frame[-1] for m in merges], float), "front": np.array([m.y[-1] for m in merges]),
              "x": np.array([m.x[-1] for m in merges]), "speed": np.array([m.vel[-1] for m in merges])}
    e5 = _ends(rec.frame, front, rec.x, rec.speed, lab, n_lab, last=True)
    s5 = _ends(rec.frame, front, rec.x, rec.speed, lab, n_lab, last=False)
    ex_lab = np.zeros(n_lab, bool)
    np.logical_or.at(ex_lab, lab, exact)
    ends = {k: np.r_[e5[k], m_last[k]] for k in e5}
    starts = {k: np.r_[s5[k], np.full(n_m, np.nan)] for k in s5}
    a, b = _link_gaps(ends, starts, np.r_[ex_lab, np.ones(n_m, bool)], np.r_[ex_lab, np.zeros(n_m, bool)])
    final = _components(n_lab + n_m, a, b)
    ghost_links = int(np.sum(a >= n_lab))
    return rec, lab, front, length, final, n_lab, ghost_links, {"raw": n_raw, "dup": n_dup, "own": int(own.sum())}


def _assemble(merges, first_merge, rec, lab, front, length, final, n_lab):
    """Per-track and per-record arrays of one file (merging tracks first, in merge order)."""
    n_m = len(merges)
    comp_of_merge = final[n_lab + np.arange(n_m)]
    rec_comp = final[lab]
    tracks, records = [], []
    conflicts = 0
    ghost_records = 0
    lane5_comps = np.setdiff1d(np.unique(rec_comp), comp_of_merge)
    for k, m in enumerate(merges):
        sel = (rec_comp == comp_of_merge[k]) & (rec.frame > m.frame[-1])
        f, y, x, v, c = _collapse(rec.frame[sel], np.where(rec.kind[sel] == 0, rec.y[sel], rec.y[sel] + m.length),
                                  rec.x[sel], rec.speed[sel], rec.kind[sel])
        conflicts += c
        ghost_records += f.shape[0]
        tracks.append((KIND_MERGING, first_merge + k, m.length, m.width, True))
        records.append((np.r_[m.frame, f], np.r_[m.x, x], np.r_[m.y, y], np.r_[m.vel, v],
                        np.r_[np.ones(m.n_frames, bool), np.zeros(f.shape[0], bool)]))
    for comp in lane5_comps:
        sel = rec_comp == comp
        labs = np.unique(lab[sel])
        Ls = length[labs]
        L = float(np.nanmedian(Ls)) if np.isfinite(Ls).any() else DEFAULT_OTHER_LENGTH_FT
        f, y, x, v, c = _collapse(rec.frame[sel], np.where(rec.kind[sel] == 0, rec.y[sel], rec.y[sel] + L),
                                  rec.x[sel], rec.speed[sel], rec.kind[sel])
        conflicts += c
        tracks.append((KIND_LANE5, -1, L, DEFAULT_OTHER_WIDTH_FT, bool(np.isfinite(Ls).any())))
        records.append((f, x, y, v, np.zeros(f.shape[0], bool)))
    return tracks, records, conflicts, ghost_records


def _collapse(frame, front, x, speed, kind):
    """One record per frame (front-known records first); returns the arrays and the number of frames
    whose records disagree by more than 3 ft."""
    if frame.shape[0] == 0:
        return frame, front, x, speed, 0
    order = np.lexsort((kind, frame))
    frame, front, x, speed = frame[order], front[order], x[order], speed[order]
    firsts = np.r_[True, frame[1:] != frame[:-1]]
    grp = np.cumsum(firsts) - 1
    spread = np.zeros(int(grp[-1]) + 1)
    np.maximum.at(spread, grp, np.abs(front - front[firsts][grp]))
    return frame[firsts], front[firsts], x[firsts], speed[firsts], int(np.sum(spread > 3.0))


def build_tracks(merges: Sequence[Merge]) -> Tracks:
    """The tracks of every vehicle of ``merges`` (grouped by file); see the module docstring.

    Raises
    ------
    DataError
        If no merge is given.
    """
    if not merges:
        raise DataError("build_tracks needs at least one merge (load them with safeopt.merge.data.load_merges)")
    by_file: dict[str, list[int]] = {}
    for i, m in enumerate(merges):
        by_file.setdefault(m.source, []).append(i)
    rows, recs, src = [], [], []
    merge_track = np.full(len(merges), -1)
    counts = {"raw": 0, "dup": 0, "own": 0, "ghost": 0, "ghost_rec": 0, "conf": 0, "lane5": 0, "meas": 0}
    for source, idx in by_file.items():
        ms = [merges[i] for i in idx]
        rec, lab, front, length, final, n_lab, ghosts, c = _file_tracks(ms, 0)
        tr, rc, conf, ghost_rec = _assemble(ms, 0, rec, lab, front, length, final, n_lab)
        base = len(rows)
        for k, t in enumerate(tr):
            if t[0] == KIND_MERGING:
                merge_track[idx[t[1]]] = base + k
                tr[k] = (t[0], idx[t[1]], *t[2:])
        rows += tr
        recs += rc
        src += [source] * len(tr)
        counts["raw"] += c["raw"]
        counts["dup"] += c["dup"]
        counts["own"] += c["own"]
        counts["ghost"] += ghosts
        counts["ghost_rec"] += ghost_rec
        counts["conf"] += conf
        counts["lane5"] += sum(t[0] == KIND_LANE5 for t in tr)
        counts["meas"] += sum(t[0] == KIND_LANE5 and t[4] for t in tr)
    sizes = np.array([r[0].shape[0] for r in recs])
    tracks = Tracks(
        source=np.array(src, dtype=object), kind=np.array([r[0] for r in rows], np.int8),
        merge_index=np.array([r[1] for r in rows]), length=np.array([r[2] for r in rows], float),
        width=np.array([r[3] for r in rows], float), length_measured=np.array([r[4] for r in rows]),
        offsets=np.r_[0, np.cumsum(sizes)], frame=np.concatenate([r[0] for r in recs]).astype(np.int64),
        x=np.concatenate([r[1] for r in recs]), y=np.concatenate([r[2] for r in recs]),
        speed=np.concatenate([r[3] for r in recs]), own_row=np.concatenate([r[4] for r in recs]),
        merge_track=merge_track, audit=None,  # type: ignore[arg-type]
    )
    from safeopt.merge.world.roles import leader_follower_counts

    lf = leader_follower_counts(tracks, merges)
    audit = TrackAudit(
        lane5_records=counts["raw"], duplicate_records=counts["dup"], own_row_records=counts["own"],
        lane5_tracks=counts["lane5"], measured_lengths=counts["meas"], ghost_links=counts["ghost"],
        ghost_records=counts["ghost_rec"], conflict_frames=counts["conf"], **lf,
    )
    object.__setattr__(tracks, "audit", audit)
    return tracks
