"""Front and back cars relative to the SIMULATED ego, from every target-lane car the files record.

The processed files store, per frame of each merge, the front and back cars of the HUMAN. When a
simulated car is elsewhere than the human was, its real neighbours are different cars. The pool is
the union, per (file, frame), of every front and back car recorded for any merge of that file
(including each merge's constant-velocity extension, see :class:`~safeopt.merge.sim.RecordedTraffic`):
the part of lane 5 that the data shows. At each step the simulator picks, as the data README defines
them, the back car (largest front position not above the ego's Local_Y) and the front car (smallest
front position not below it) from the pool.

A merging car can itself be another merge's front or back (it drives in the 50-59 ft band just before
it merges). Such a record is tagged with its merge (``owner``; extensions inherit the tag of the last
recorded frame), and a merge never sees its own recorded car: the simulated ego replaces it.

De-duplication: one car recorded for several merges appears with identical values (kept once); a
car recorded as one merge's front (its REAR is known) and another's back (its FRONT is known) is one
car when the back record's front lies 8-30 ft ahead of the front record's rear at the same x (within
1.5 ft): the back record is kept, with the length their difference measures.

Limitation: lane-5 cars that were nobody's front or back at a frame are not in the pool, so a
simulated car far from every recorded merging car may see no neighbour where there was one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["NeighbourPool", "build_pool", "nearest", "refresh_from_pool"]

_Y_SPAN = 4096.0  # Local_Y < 1500 ft: (group, y) packs into one sortable float
_FIELDS = ("x", "y", "vx", "vy", "length", "width", "acc")
#: Two pool records of one frame closer than this in x and in y are taken for one car (second-nearest
#: neighbours skip such duplicates), ft.
SAME_CAR_FT = 3.0


@dataclass(frozen=True, eq=False)
class NeighbourPool:
    """Target-lane cars per (file, frame), sorted by ``key = group * 4096 + y``.

    ``group``: (N,) int = file index * 1e6 + frame; ``owner``: (N,) int, the merge whose recorded
    car this is (-1: a lane-5 car); ``x``, ``y`` (front), ``vx``, ``vy`` (ft/frame),
    ``length``, ``width`` (ft), ``acc`` (ft/s^2): (N,) arrays.
    """

    key: np.ndarray
    group: np.ndarray
    owner: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    length: np.ndarray
    width: np.ndarray
    acc: np.ndarray

    @property
    def size(self) -> int:
        """Number of distinct cars x frames in the pool."""
        return int(self.key.shape[0])


def _groups(rec) -> np.ndarray:
    files = {s: k for k, s in enumerate(sorted(set(rec.source)))}
    file_idx = np.array([files[s] for s in rec.source])
    return file_idx * 1_000_000 + rec.frame0  # group of state 0 of each merge; state t -> + t


def build_pool(rec) -> NeighbourPool:
    """The pool of a :class:`~safeopt.merge.sim.RecordedTraffic` (see the module docstring)."""
    n, H1 = rec.human_x.shape
    valid = np.arange(H1)[None, :] <= rec.last[:, None]
    group = _groups(rec)[:, None] + np.arange(H1)[None, :]
    parts = []
    for kind, s in enumerate(("back", "front")):  # kind 0: front position exact; 1: rear exact
        d = rec.slots[s]
        m = valid & d["present"]
        owner = _owners(rec, group, d, rear_exact=bool(kind))
        parts.append({"group": group[m], "kind": np.full(int(m.sum()), kind), "owner": owner[m],
                      **{f: d[f][m] for f in _FIELDS}})
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    # identical records of one car (several merges saw it): keep one
    sig = np.stack([cat["group"].astype(float), cat["kind"].astype(float), np.round(cat["x"], 3),
                    np.round(cat["y"], 3)], axis=1)
    _, first = np.unique(sig, axis=0, return_index=True)
    cat = {k: v[np.sort(first)] for k, v in cat.items()}
    # a "front" record (rear exact) and a "back" record (front exact) of the same car: keep the back one
    back = cat["kind"] == 0
    bkey = cat["group"][back] * _Y_SPAN + cat["y"][back]
    order = np.argsort(bkey, kind="stable")
    bkey, bidx = bkey[order], np.flatnonzero(back)[order]
    fidx = np.flatnonzero(~back)
    rear = cat["y"][fidx] - cat["length"][fidx]
    j = np.searchsorted(bkey, cat["group"][fidx] * _Y_SPAN + rear + 8.0, side="left")
    ok = j < bkey.shape[0]
    jj = np.minimum(j, max(bkey.shape[0] - 1, 0))
    if bkey.shape[0]:
        b = bidx[jj]
        ok &= (cat["group"][b] == cat["group"][fidx]) & (cat["y"][b] - rear < 30.0) \
            & (np.abs(cat["x"][b] - cat["x"][fidx]) < 1.5)
        cat["length"][b[ok]] = cat["y"][b[ok]] - rear[ok]
    else:
        ok[:] = False
    keep = np.ones(cat["group"].shape[0], bool)
    keep[fidx[ok]] = False
    cat = {k: v[keep] for k, v in cat.items()}
    key = cat["group"] * _Y_SPAN + cat["y"]
    order = np.argsort(key, kind="stable")
    return NeighbourPool(key=key[order], group=cat["group"][order], owner=cat["owner"][order],
                         **{f: cat[f][order] for f in _FIELDS})


def _owners(rec, group: np.ndarray, d: dict, *, rear_exact: bool, tol: float = 0.05) -> np.ndarray:
    """(n, H + 1) int: the merge whose recorded car each slot record is (-1 if none)."""
    n, H1 = group.shape
    rec_t = np.arange(H1)[None, :] < rec.n_frames[:, None]
    hy = rec.human_y[rec_t]
    if rear_exact:
        hy = hy - np.broadcast_to(rec.ego_length[:, None], (n, H1))[rec_t]
    hkey = group[rec_t] * _Y_SPAN + hy
    hx = rec.human_x[rec_t]
    hown = np.broadcast_to(np.arange(n)[:, None], (n, H1))[rec_t]
    order = np.argsort(hkey)
    hkey, hx, hown = hkey[order], hx[order], hown[order]
    y = d["y"] - d["length"] if rear_exact else d["y"]
    q = group * _Y_SPAN + y
    j = np.clip(np.searchsorted(hkey, q), 1, hkey.shape[0] - 1)
    owner = np.full((n, H1), -1)
    for k in (j - 1, j):
        hit = (np.abs(hkey[k] - q) < tol) & (np.abs(hx[k] - d["x"]) < tol) & d["present"]
        owner = np.where(hit & (owner < 0), hown[k], owner)
    # extension frames inherit the tag of the last recorded frame
    last_rec = np.take_along_axis(owner, (rec.n_frames - 1)[:, None], axis=1)
    return np.where(rec_t, owner, last_rec)


def _walk(pool: NeighbourPool, idx: np.ndarray, step: int, group: np.ndarray, merge) -> np.ndarray:
    """From pool indices ``idx``, step (by ``step``) over records owned by the ego's own merge; -1 where
    the result leaves the ego's group or the pool."""
    N = pool.size
    for _ in range(4):  # step over the ego's own recorded car (at most a few records of it)
        c = np.clip(idx, 0, N - 1)
        inside = (idx >= 0) & (idx < N) & (pool.group[c] == group)
        own = inside & (merge is not None) & (pool.owner[c] == (merge if merge is not None else -2))
        if not own.any():
            break
        idx = np.where(own, idx + step, idx)
    c = np.clip(idx, 0, N - 1)
    return np.where((idx >= 0) & (idx < N) & (pool.group[c] == group), idx, -1)


def nearest(pool: NeighbourPool, group: np.ndarray, ego_y: np.ndarray,
            merge: np.ndarray | None = None, *, second: bool = False):
    """Indices into the pool of the back and front cars of each ego (-1 where none), (n,) each.

    back: the largest front position <= ego_y in the ego's group; front: the smallest >= ego_y;
    records owned by the ego's own merge (``merge``: (n,) its index) are skipped. With
    ``second=True`` also the next ones beyond them (the second-nearest behind and ahead):
    ``(back, front, back2, front2)``.
    """
    q = group * _Y_SPAN + ego_y
    N = pool.size
    if N == 0:
        none = np.full(q.shape, -1)
        return (none, none, none, none) if second else (none, none)
    back = _walk(pool, np.searchsorted(pool.key, q, side="right") - 1, -1, group, merge)
    front = _walk(pool, np.searchsorted(pool.key, q, side="left"), 1, group, merge)
    if not second:
        return back, front
    back2 = _beyond(pool, back, -1, group, merge)
    front2 = _beyond(pool, front, 1, group, merge)
    return back, front, back2, front2


def _beyond(pool: NeighbourPool, idx: np.ndarray, step: int, group: np.ndarray, merge) -> np.ndarray:
    """The next record beyond ``idx`` (by ``step``) that is another car: records within
    :data:`SAME_CAR_FT` of ``idx``'s position (one car recorded twice, slightly apart, by two
    merges' files) are stepped over; -1 where there is none."""
    out = np.where(idx >= 0, _walk(pool, idx + step, step, group, merge), -1)
    for _ in range(3):
        a, b = np.clip(idx, 0, None), np.clip(out, 0, None)
        same = (idx >= 0) & (out >= 0) & (np.abs(pool.y[b] - pool.y[a]) < SAME_CAR_FT) \
            & (np.abs(pool.x[b] - pool.x[a]) < SAME_CAR_FT)
        if not same.any():
            break
        out = np.where(same, _walk(pool, out + step, step, group, merge), out)
    return out


def refresh_from_pool(pool: NeighbourPool, rec, others: dict, switched: dict, *, t: int, ego_y: np.ndarray) -> None:
    """Overwrite ``others["back"|"front"][:, t]`` (in place) with the ego-relative pool cars.

    Also ``others["back2"|"front2"][:, t]`` where those slots exist: the second-nearest pool cars
    behind and ahead (always from the pool: in reactive traffic they are the cars beyond the nearest
    recorded ones, even where the nearest has switched to IDM).
    Cars already driven by IDM (``switched``) keep their state; finished episodes (NaN ego_y) keep the
    recorded values.
    """
    group = _groups(rec) + t
    live = np.isfinite(ego_y)
    b, f, b2, f2 = nearest(pool, group, np.where(live, ego_y, 0.0), merge=np.arange(group.shape[0]), second=True)
    for name, idx in (("back", b), ("front", f), ("back2", b2), ("front2", f2)):
        if name not in others:
            continue
        d = others[name]
        rows = live & ~switched.get(name, np.zeros(live.shape, bool))
        has = rows & (idx >= 0)
        none = rows & (idx < 0)
        for fld in _FIELDS:
            d[fld][has, t] = getattr(pool, fld)[idx[has]]
        d["present"][has, t] = True
        d["present"][none, t] = False
