"""Synthetic lane-5 traffic for the closed world: the target-lane cars the files never recorded.

The processed files record a lane-5 car only as some merging car's yielding or front neighbour, so
the recorded tracks hold a fraction of the lane's traffic. :func:`fill_tracks` adds the rest, per
file (one 15-minute period), as extra tracks of kind :data:`KIND_SYNTHETIC`, placed against the
closed world as it is simulated (:mod:`~safeopt.merge.world.lane5`: the recorded tracks on their
lead-ins, their records and, past them, IDM):

- **Measured inflow.** Arrivals at the upstream edge of lane 5 follow one another at time gaps
  drawn from the gaps between consecutive recorded cars where both are known (a merge's yielding
  and front car: ``(front gap + front length) / yielding speed``), with speeds drawn from the
  recorded lane-5 speeds, both from the same file within :data:`WINDOW_FRAMES` of the arrival (the
  whole file's where fewer than :data:`MIN_SAMPLES` are there). Draws take
  ``numpy.random.default_rng(seed)``: the same seed gives the same world.
- **Room.** An arrival enters only where the recorded cars leave it IDM's desired gap ahead and
  behind; otherwise it waits at the edge, and one that finds no room before the next arrival is
  dropped (a recorded car took its place).
- **IDM**, behind the nearest vehicle ahead whose box overlaps its own laterally (recorded or
  synthetic); recorded vehicles never react to a synthetic one.
- **Recorded tracks first.** A synthetic vehicle whose box ever overlaps a recorded vehicle's (on
  its lead-in, its records or past them) or another synthetic one's is removed and the file run
  again without it (:data:`MAX_ROUNDS` at most; the ones left then are removed too), so none does.

The synthetic path becomes the track's records (one per frame, x = 52.7 ft, lane 5's centre); in an episode it is a
closed-world vehicle like any other: it follows its plan until it reacts, then drives by IDM.
:mod:`~safeopt.merge.world.density` audits the density of the result.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from safeopt.errors import ModelError
from safeopt.merge.data import DEFAULT_OTHER_LENGTH_FT, DEFAULT_OTHER_WIDTH_FT, Merge
from safeopt.merge.world.entry import KIND_SYNTHETIC, lead_ins
from safeopt.merge.world.idm import IDMParams
from safeopt.merge.world.lane5 import LANE5_X_FT, REGION_FT, Arrivals, FileRun, simulate_file
from safeopt.merge.world.tracks import Tracks
from safeopt.merge.world.traffic import ENTRY_Y_FT

__all__ = ["FILL_MODES", "KIND_SYNTHETIC", "WINDOW_FRAMES", "MIN_SAMPLES", "WARMUP_FRAMES", "TAIL_FRAMES",
           "MAX_ROUNDS", "Fill", "fill_tracks", "fill_world", "cached_fill", "measured_samples", "world_tracks",
           "is_synthetic"]

FILL_MODES: tuple[str, ...] = ("none", "measured")
#: Distributions are drawn from the measurements within this many frames of the arrival (2.5 min).
WINDOW_FRAMES = 1500
#: Fewer measurements than this in the window: the whole file's are used.
MIN_SAMPLES = 20
#: Arrivals start this many frames before the file's first vehicle enters (1 min: the lane is full
#: when the first episode starts) and end this many after its last record (the episodes' tail).
WARMUP_FRAMES, TAIL_FRAMES = 600, 600
#: Runs of one file at most (each removes the synthetic vehicles that overlapped in the last).
MAX_ROUNDS = 6
_MIN_SPEED_FT_S = 1.0
_CACHE: dict = {}


def is_synthetic(kind: np.ndarray) -> np.ndarray:
    """True where ``kind`` (a track's or a world vehicle's) is a synthetic vehicle."""
    return np.asarray(kind) == KIND_SYNTHETIC


@dataclass(frozen=True, eq=False)
class Fill:
    """A filled world: ``tracks`` (recorded then synthetic), ``runs`` (file -> its final
    :class:`~safeopt.merge.world.lane5.FileRun`, the fill's and the density audit's ground),
    ``removed`` (file -> synthetic vehicles removed for an overlap), ``seed``."""

    tracks: Tracks
    runs: dict
    removed: dict
    seed: int | None


def measured_samples(tracks: Tracks, merges: Sequence[Merge], source: str) -> dict[str, np.ndarray]:
    """The file ``source``'s measurements: ``speed_frame``, ``speed`` (ft/s) of every recorded lane-5
    record; ``gap_frame``, ``gap_s`` (time gaps between consecutive recorded lane-5 cars: a merge's
    yielding and front car at frames where both are recorded), ``spacing_ft`` (front_gap + front
    length, the front-to-front spacing)."""
    rec = np.repeat((tracks.source == source) & (tracks.kind == 1), np.diff(tracks.offsets))
    fr, sp, gf, gs, spc = [tracks.frame[rec]], [tracks.speed[rec]], [], [], []
    for m in merges:
        if m.source != source:
            continue
        both = m.front_present & m.back_present & (m.back_vel > _MIN_SPEED_FT_S)
        spacing = m.front_rear_y[both] - m.back_y[both] + m.front_length[both]
        gf.append(m.frame[both])
        spc.append(spacing)
        gs.append(spacing / m.back_vel[both])
    if not gf or sum(g.size for g in gf) == 0 or fr[0].size == 0:
        raise ModelError(f"file {source!r} records no lane-5 speeds or gaps to fill its traffic from")
    return {"speed_frame": np.concatenate(fr), "speed": np.concatenate(sp), "gap_frame": np.concatenate(gf),
            "gap_s": np.concatenate(gs), "spacing_ft": np.concatenate(spc)}


def _draw(rng: np.random.Generator, frames: np.ndarray, values: np.ndarray, at: float) -> float:
    near = np.abs(frames - at) <= WINDOW_FRAMES
    pool = values[near] if near.sum() >= MIN_SAMPLES else values
    return float(pool[rng.integers(pool.size)])


def _arrivals(samples: dict, rng: np.random.Generator, f_lo: int, f_hi: int) -> Arrivals:
    """Arrival frames from ``f_lo`` to ``f_hi`` at drawn gaps, with drawn speeds (ft/s)."""
    frames, speeds, t = [], [], float(f_lo)
    while t <= f_hi:
        frames.append(int(np.ceil(t)))
        speeds.append(max(_draw(rng, samples["speed_frame"], samples["speed"], t), _MIN_SPEED_FT_S))
        t += max(10.0 * _draw(rng, samples["gap_frame"], samples["gap_s"], t), 1.0)
    return Arrivals(frame=np.array(frames, int), speed=np.array(speeds))


def _file_frames(tracks: Tracks, ids: np.ndarray, lead) -> np.ndarray:
    return np.arange(int(lead.first[ids].min()) - WARMUP_FRAMES, int(tracks.last_frame()[ids].max()) + TAIL_FRAMES)


def _fill_file(tracks: Tracks, merges: Sequence[Merge], source: str, rng: np.random.Generator | None,
               idm: IDMParams, lead, progress: bool = False) -> tuple[FileRun, int]:
    """The final run of one file and how many synthetic vehicles were removed (``rng`` None: no fill)."""
    ids = np.flatnonzero((tracks.source == source) & ~is_synthetic(tracks.kind))
    frames = _file_frames(tracks, ids, lead)
    if rng is None:
        arr = Arrivals(frame=np.zeros(0, int), speed=np.zeros(0))
    else:
        arr = _arrivals(measured_samples(tracks, merges, source), rng, int(frames[0]), int(frames[-1]))
    banned = np.zeros(arr.frame.size, bool)
    for k in range(MAX_ROUNDS):
        if progress:
            print(f"world: lane-5 fill of {source}, run {k + 1} ({arr.frame.size} arrivals, {int(banned.sum())} "
                  "removed)", flush=True)
        run = simulate_file(tracks, ids, lead, arr, frames, idm, banned)
        bad = (run.overlaps > 0) | (run.overlaps_synthetic > 0)
        if not bad.any():
            break
        banned |= bad
    if bad.any():  # the last round's offenders leave too (no overlap is kept), and leave the counts
        gone = bad[run.syn_arrival]
        k = run.syn_frame[gone] - run.frames[0]
        inside = (run.syn_y[gone] >= REGION_FT[0]) & (run.syn_y[gone] <= REGION_FT[1])
        count = run.count_synthetic - np.bincount(k[inside], minlength=run.frames.size)
        speed = run.speed_sum - np.bincount(k[inside], weights=run.syn_v[gone][inside], minlength=run.frames.size)
        run = replace(run, syn_arrival=run.syn_arrival[~gone], syn_frame=run.syn_frame[~gone],
                      syn_y=run.syn_y[~gone], syn_v=run.syn_v[~gone], entered=run.entered & ~bad,
                      count_synthetic=count, speed_sum=speed)
    return run, int((banned | bad).sum())


def fill_world(tracks: Tracks, merges: Sequence[Merge], mode: str = "measured", *, seed: int = 0,
               idm: IDMParams | None = None, progress: bool = False) -> Fill:
    """``tracks`` plus synthetic lane-5 vehicles in every file (see the module docstring), and the
    runs they were placed on; ``mode`` ``"none"`` runs the recorded tracks alone and returns
    ``tracks`` itself. Synthetic tracks come after the recorded ones (larger ids), with kind
    :data:`KIND_SYNTHETIC`, ``merge_index`` -1 and a record every frame. ``progress``: a line per run.
    """
    if mode not in FILL_MODES:
        raise ModelError(f"traffic fill must be one of {', '.join(FILL_MODES)}, got {mode!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ModelError(f"the traffic fill's seed must be an integer >= 0, got {seed!r}")
    if is_synthetic(tracks.kind).any():
        raise ModelError("fill_world takes the recorded tracks (build_tracks), not tracks already filled")
    idm = idm or IDMParams()
    lead = lead_ins(tracks, idm, ENTRY_Y_FT)
    rng = np.random.default_rng(seed) if mode == "measured" else None
    runs, removed, parts = {}, {}, []
    for source in sorted(set(tracks.source.tolist())):
        runs[source], removed[source] = _fill_file(tracks, merges, source, rng, idm, lead, progress)
        parts.append((source, runs[source]))
    if mode == "none":
        return Fill(tracks=tracks, runs=runs, removed=removed, seed=None)
    return Fill(tracks=_append_synthetic(tracks, parts), runs=runs, removed=removed, seed=int(seed))


def _append_synthetic(tracks: Tracks, parts) -> Tracks:
    src, fr, ys, sp, lens = [], [], [], [], []
    for source, run in parts:
        cut = np.flatnonzero(np.diff(run.syn_arrival)) + 1
        for ff, yy, vv in zip(np.split(run.syn_frame, cut), np.split(run.syn_y, cut), np.split(run.syn_v, cut)):
            if ff.size < 2:
                continue
            src.append(source)
            fr.append(ff)
            ys.append(yy)
            sp.append(vv)
            lens.append(ff.size)
    S, n_rec = len(src), int(sum(lens))
    cat = {k: np.concatenate([getattr(tracks, k), np.concatenate(v) if v else np.zeros(0)])
           for k, v in (("frame", fr), ("y", ys), ("speed", sp))}
    return replace(
        tracks, source=np.concatenate([tracks.source, np.array(src, dtype=tracks.source.dtype)]),
        kind=np.concatenate([tracks.kind, np.full(S, KIND_SYNTHETIC, tracks.kind.dtype)]),
        merge_index=np.concatenate([tracks.merge_index, np.full(S, -1, tracks.merge_index.dtype)]),
        length=np.concatenate([tracks.length, np.full(S, DEFAULT_OTHER_LENGTH_FT)]),
        width=np.concatenate([tracks.width, np.full(S, DEFAULT_OTHER_WIDTH_FT)]),
        length_measured=np.concatenate([tracks.length_measured, np.zeros(S, bool)]),
        offsets=np.concatenate([tracks.offsets, tracks.offsets[-1] + np.cumsum(lens, dtype=int)]),
        frame=cat["frame"].astype(tracks.frame.dtype), x=np.concatenate([tracks.x, np.full(n_rec, LANE5_X_FT)]),
        y=cat["y"], speed=cat["speed"], own_row=np.concatenate([tracks.own_row, np.zeros(n_rec, bool)]),
    )


def fill_tracks(tracks: Tracks, merges: Sequence[Merge], mode: str = "measured", *, seed: int = 0,
                idm: IDMParams | None = None) -> Tracks:
    """The tracks of :func:`fill_world` (``mode`` ``"none"``: ``tracks`` itself)."""
    if mode == "none":
        return tracks
    return cached_fill(tracks, merges, mode, seed=seed, idm=idm).tracks


def cached_fill(tracks: Tracks, merges: Sequence[Merge], mode: str = "measured", *, seed: int = 0,
                idm: IDMParams | None = None, progress: bool = False) -> Fill:
    """:func:`fill_world`, kept for the last few (tracks, mode, seed, IDM) asked for: every batch of a
    run, the density audit and the figures ask for the same ones."""
    idm = idm or IDMParams()
    key = (id(tracks), mode, int(seed) if mode != "none" else 0, idm)
    hit = _CACHE.get(key)
    if hit is None or hit[0] is not tracks:
        if len(_CACHE) >= 4:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = (tracks, fill_world(tracks, merges, mode, seed=seed, idm=idm, progress=progress))
    return _CACHE[key][1]


def world_tracks(tracks: Tracks, merges: Sequence[Merge], config) -> Tracks:
    """The tracks a world of ``config`` (a :class:`~safeopt.merge.world.traffic.WorldConfig`) holds:
    ``tracks`` plus, in closed traffic, the synthetic vehicles of ``config.fill``."""
    if config.fill not in FILL_MODES:
        raise ModelError(f"WorldConfig.fill must be one of {', '.join(FILL_MODES)}, got {config.fill!r}")
    if not config.closed or config.fill == "none":
        return tracks
    return fill_tracks(tracks, merges, config.fill, seed=config.fill_seed, idm=config.idm)
