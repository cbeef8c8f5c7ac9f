"""The state of a batch of merges at one step, and the protocol every safety filter implements.

Coordinates are NGSIM feet: ``x`` = Local_X (lateral, from the left road edge; it DEcreases as the
ego moves left towards the mainline, and the target lane 5 is at x < 57.15 ft), ``y`` = Local_Y
(longitudinal, increasing in the direction of travel). A vehicle's reference point is its FRONT
CENTRE (x, y): its box spans ``[x - width/2, x + width/2] x [y - length, y]``. One frame is 0.1 s.
Actions are per-frame displacements ``a = (a_x, a_y)`` in ft/frame, as the BC network outputs.

Shared by the merging pipeline (:mod:`safeopt.merge.sim`, :mod:`safeopt.merge.filters.rule`) and the
QP filters (:mod:`safeopt.merge.filters.qp`); nothing here reads files or knows about torch.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol, runtime_checkable

import numpy as np

from safeopt.errors import ModelError

__all__ = [
    "VehicleBatch",
    "Scene",
    "FilterOutput",
    "SafetyFilter",
    "selector",
    "STATUS_PASSED",
    "STATUS_CORRECTED",
    "STATUS_FALLBACK",
    "passthrough_output",
]

#: :attr:`FilterOutput.status` codes.
STATUS_PASSED, STATUS_CORRECTED, STATUS_FALLBACK = 0, 1, 2

_FLOAT_FIELDS = ("x", "y", "vx", "vy", "length", "width")
_FIELDS = (*_FLOAT_FIELDS, "present")
_SCENE_INDEX = ("front_index", "back_index", "leader_index", "follower_index", "lane", "frame")


def _take(arr: np.ndarray, idx) -> np.ndarray:
    return np.asarray(arr)[idx]


@dataclass(frozen=True)
class VehicleBatch:
    """Vehicles of a batch of merges; every field an array of one common shape.

    The shape is (n,) for one vehicle per merge (the ego) or (n, k) for k vehicles per merge (the
    nearby vehicles of a :class:`Scene`); axis 0 is always the merge.

    Attributes
    ----------
    x, y:
        Front-centre lateral and longitudinal position, ft.
    vx, vy:
        Lateral and longitudinal velocity, ft/frame (constant-velocity predictions use them).
    length, width:
        Box size, ft.
    present:
        bool; False where there is no such vehicle (padding). Filters and metrics ignore absent
        vehicles (their float fields may hold anything finite).
    """

    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    length: np.ndarray
    width: np.ndarray
    present: np.ndarray

    def __post_init__(self) -> None:
        shape = None
        for name in _FLOAT_FIELDS:
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.ndim not in (1, 2):
                raise ModelError(f"VehicleBatch.{name} must be an (n,) or (n, k) array, got shape {arr.shape}")
            if shape is None:
                shape = arr.shape
            elif arr.shape != shape:
                raise ModelError(f"VehicleBatch.{name} has shape {arr.shape}, expected {shape} like x")
            object.__setattr__(self, name, arr)
        present = np.asarray(self.present, dtype=bool)
        if present.shape != shape:
            raise ModelError(f"VehicleBatch.present must have shape {shape}, got {present.shape}")
        object.__setattr__(self, "present", present)

    @property
    def n(self) -> int:
        """Number of merges in the batch (axis 0)."""
        return int(self.x.shape[0])

    @property
    def rear(self) -> np.ndarray:
        """Longitudinal position of the rear bumper, ft (y - length), shaped like ``y``."""
        return self.y - self.length

    @classmethod
    def _of(cls, arrays: dict) -> VehicleBatch:
        """A batch from ``arrays`` taken out of checked batches by indexing (float fields float, present
        bool, one common shape): built without checking again (the simulator's hot path)."""
        out = object.__new__(cls)
        for name in _FIELDS:
            object.__setattr__(out, name, arrays[name])
        return out

    def take(self, idx) -> VehicleBatch:
        """The sub-batch of the merges at integer indices or a boolean mask (axis 0)."""
        if isinstance(idx, np.ndarray) and idx.dtype.kind in "biu" and idx.ndim == 1:
            return VehicleBatch._of({name: getattr(self, name)[idx] for name in _FIELDS})
        return VehicleBatch(**{name: _take(getattr(self, name), idx) for name in _FIELDS})

    def column(self, j: int) -> VehicleBatch:
        """Vehicle j of each merge, an (n,) batch (of an (n, k) batch)."""
        return VehicleBatch._of({name: getattr(self, name)[:, j] for name in _FIELDS})

    def gather(self, index: np.ndarray) -> VehicleBatch:
        """(n,) batch: vehicle ``index[i]`` of merge i (of an (n, k) batch); absent where index < 0."""
        index = np.asarray(index, int)
        rows = np.arange(self.n)
        j = np.clip(index, 0, max(self.x.shape[1] - 1, 0))
        if self.x.shape[1] == 0:
            return VehicleBatch.absent(self.n)
        out = {name: getattr(self, name)[rows, j] for name in _FIELDS}
        out["present"] = out["present"] & (index >= 0)
        return VehicleBatch._of(out) if index.shape == (self.n,) else VehicleBatch(**out)

    def at(self, i: np.ndarray, j: np.ndarray) -> VehicleBatch:
        """The (m,) batch of the vehicles ``(i[q], j[q])`` of an (n, k) batch (merge i, column j): the
        few pairs a simulator step needs, instead of all n x k."""
        i, j = np.asarray(i), np.asarray(j)
        if i.ndim != 1 or i.shape != j.shape:
            return VehicleBatch(**{name: getattr(self, name)[i, j] for name in _FIELDS})
        return VehicleBatch._of({name: getattr(self, name)[i, j] for name in _FIELDS})

    def as_column(self) -> VehicleBatch:
        """An (n,) batch as (n, 1), to broadcast against an (n, k) one."""
        return VehicleBatch._of({name: getattr(self, name)[:, None] for name in _FIELDS})

    @staticmethod
    def absent(n: int, k: int | None = None) -> VehicleBatch:
        """A batch of absent vehicles, shape (n,) or (n, k) (zeros, ``present`` all False)."""
        shape = (n,) if k is None else (n, k)
        z = np.zeros(shape)
        return VehicleBatch(x=z, y=z, vx=z, vy=z, length=z, width=z, present=np.zeros(shape, bool))

    @staticmethod
    def stack(batches: Sequence[VehicleBatch], n: int) -> VehicleBatch:
        """The (n,) batches side by side as one (n, k) batch (k = len(batches))."""
        if not batches:
            return VehicleBatch.absent(n, 0)
        return VehicleBatch(**{name: np.stack([getattr(b, name) for b in batches], axis=1) for name in _FIELDS})


@dataclass(frozen=True)
class Scene:
    """The state of n merges at one step: the ego and the vehicles near it.

    Attributes
    ----------
    ego:
        The merging (controlled) vehicles, an (n,) :class:`VehicleBatch`.
    nearby:
        An (n, k) :class:`VehicleBatch`: for every merge, the vehicles the ego can conflict with (every
        vehicle of the world within the simulator's scene radius, closest first, padded with absent
        ones); filters keep their distance to every present one.
    track:
        (n, k) int, the world's track id of each nearby vehicle (-1 for padding).
    front_index, back_index, leader_index, follower_index:
        (n,) int, the column of ``nearby`` that is the target-lane front car, the target-lane back
        (yielding) car, and the vehicles ahead and behind in the ego's own lane (-1: none).
    lane:
        (n,) int, the ego's current lane id (7 ramp, 6 auxiliary, 5 target).
    frame:
        (n,) int, the step index within each episode.
    """

    ego: VehicleBatch
    nearby: VehicleBatch
    track: np.ndarray
    front_index: np.ndarray
    back_index: np.ndarray
    leader_index: np.ndarray
    follower_index: np.ndarray
    lane: np.ndarray
    frame: np.ndarray

    def __post_init__(self) -> None:
        n = self.ego.n
        if self.ego.x.ndim != 1:
            raise ModelError(f"Scene.ego must be an (n,) batch, got shape {self.ego.x.shape}")
        if self.nearby.x.ndim != 2 or self.nearby.n != n:
            raise ModelError(f"Scene.nearby must be an ({n}, k) batch, got shape {self.nearby.x.shape}")
        k = self.nearby.x.shape[1]
        track = np.asarray(self.track, dtype=int)
        if track.shape != (n, k):
            raise ModelError(f"Scene.track must have shape ({n}, {k}), got {track.shape}")
        object.__setattr__(self, "track", track)
        for name in _SCENE_INDEX:
            arr = np.asarray(getattr(self, name), dtype=int)
            if arr.shape != (n,):
                raise ModelError(f"Scene.{name} must have shape ({n},), got {arr.shape}")
            if name.endswith("_index") and np.any((arr < -1) | (arr >= k)):
                raise ModelError(f"Scene.{name} must be -1 or a column of nearby (0..{k - 1})")
            object.__setattr__(self, name, arr)

    @classmethod
    def from_roles(cls, *, ego: VehicleBatch, lane, frame, front: VehicleBatch | None = None,
                   back: VehicleBatch | None = None, leader: VehicleBatch | None = None,
                   follower: VehicleBatch | None = None, others: Sequence[VehicleBatch] = ()) -> Scene:
        """A scene from (n,) batches by role (hand-built scenes, tests): the given role vehicles
        take the first columns of ``nearby`` in the order front, back, leader, follower, then
        ``others``; track ids are the column numbers."""
        n = ego.n
        cols, index = [], {}
        named = [("front", front), ("back", back), ("leader", leader), ("follower", follower)]
        for role, vb in named + [(f"others[{j}]", o) for j, o in enumerate(others)]:
            if vb is not None and (vb.x.ndim != 1 or vb.n != n):
                raise ModelError(f"Scene.from_roles: {role} has shape {vb.x.shape}, expected ({n},) like the ego")
        for role, vb in named:
            if vb is not None:
                index[role] = np.where(vb.present, len(cols), -1)
                cols.append(vb)
        cols += list(others)
        nearby = VehicleBatch.stack(cols, n)
        track = np.where(nearby.present, np.arange(len(cols))[None, :], -1)
        none = np.full(n, -1)
        return cls(ego=ego, nearby=nearby, track=track, front_index=index.get("front", none),
                   back_index=index.get("back", none), leader_index=index.get("leader", none),
                   follower_index=index.get("follower", none), lane=lane, frame=frame)

    @property
    def n(self) -> int:
        """Number of merges in the batch."""
        return self.ego.n

    @property
    def k(self) -> int:
        """Width of ``nearby`` (vehicles per merge, padding included)."""
        return int(self.nearby.x.shape[1])

    @cached_property
    def front(self) -> VehicleBatch:
        """(n,) the target-lane front car (absent where none)."""
        return self.nearby.gather(self.front_index)

    @cached_property
    def back(self) -> VehicleBatch:
        """(n,) the target-lane back (yielding) car (absent where none)."""
        return self.nearby.gather(self.back_index)

    @cached_property
    def leader(self) -> VehicleBatch:
        """(n,) the vehicle ahead in the ego's own lane (absent where none)."""
        return self.nearby.gather(self.leader_index)

    @cached_property
    def follower(self) -> VehicleBatch:
        """(n,) the vehicle behind in the ego's own lane (absent where none)."""
        return self.nearby.gather(self.follower_index)

    def take(self, idx) -> Scene:
        """The sub-batch at integer indices or a boolean mask."""
        if isinstance(idx, np.ndarray) and idx.dtype.kind in "biu" and idx.ndim == 1:
            out = object.__new__(Scene)  # a sub-batch of a checked scene: nothing to check again
            object.__setattr__(out, "ego", self.ego.take(idx))
            object.__setattr__(out, "nearby", self.nearby.take(idx))
            for name in ("track", *_SCENE_INDEX):
                object.__setattr__(out, name, getattr(self, name)[idx])
            return out
        return Scene(ego=self.ego.take(idx), nearby=self.nearby.take(idx), track=_take(self.track, idx),
                     **{name: _take(getattr(self, name), idx) for name in _SCENE_INDEX})

    def vehicles(self) -> tuple[VehicleBatch, ...]:
        """Every column of ``nearby`` as an (n,) batch (k of them; absent ones included)."""
        return self._columns

    @cached_property
    def _columns(self) -> tuple[VehicleBatch, ...]:
        return tuple(self.nearby.column(j) for j in range(self.k))



@dataclass(frozen=True)
class FilterOutput:
    """What a filter did at one step, for n merges.

    Attributes
    ----------
    action:
        (n, 2) the filtered displacement (a_x, a_y), ft/frame; always finite.
    modified:
        (n,) bool, True where ``action != a_bc``.
    status:
        (n,) int8: :data:`STATUS_PASSED` (a_bc kept), :data:`STATUS_CORRECTED`,
        :data:`STATUS_FALLBACK` (soft or emergency action).
    correction:
        (n,) float, ``||action - a_bc||_2`` in ft/frame.
    info:
        Filter-specific per-step (n,)-arrays (for example ``"mode"``, ``"multipliers"``, ``"residual"``).
    """

    action: np.ndarray
    modified: np.ndarray
    status: np.ndarray
    correction: np.ndarray
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        action = np.asarray(self.action, dtype=float)
        if action.ndim != 2 or action.shape[1] != 2:
            raise ModelError(f"FilterOutput.action must have shape (n, 2), got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ModelError("FilterOutput.action must be finite (a filter returned NaN or inf)")
        n = action.shape[0]
        object.__setattr__(self, "action", action)
        for name, dtype in (("modified", bool), ("status", np.int8), ("correction", float)):
            arr = np.asarray(getattr(self, name), dtype=dtype)
            if arr.shape != (n,):
                raise ModelError(f"FilterOutput.{name} must have shape ({n},), got {arr.shape}")
            object.__setattr__(self, name, arr)


@runtime_checkable
class SafetyFilter(Protocol):
    """One step of a safety filter for a batch of merges.

    ``filter(scene, a_bc)`` takes the scene and the policy's (n, 2) actions (ft/frame) and returns a
    :class:`FilterOutput`; ``filter.reset(n)`` starts a batch of n episodes (clears per-episode
    memory, e.g. the previous action for rate limits).
    """

    name: str

    def __call__(self, scene: Scene, a_bc: np.ndarray) -> FilterOutput: ...

    def reset(self, n: int) -> None: ...


def selector(flt) -> Callable[[np.ndarray], None] | None:
    """``flt.select``, where the filter can follow the simulator dropping ended episodes from its batch:
    ``flt.select(keep)`` keeps the per-episode memory of the episodes ``keep`` ((m,) indices into the
    current batch) and the next call's scene holds those m episodes. None for a filter without it (or
    whose ``selectable`` is False): the simulator then keeps every episode in the batch to the end."""
    select = getattr(flt, "select", None)
    if not callable(select) or not getattr(flt, "selectable", True):
        return None
    return select


def passthrough_output(a_bc: np.ndarray) -> FilterOutput:
    """The :class:`FilterOutput` of a filter that kept every action: status PASSED, correction 0."""
    a = np.asarray(a_bc, dtype=float)
    n = a.shape[0]
    return FilterOutput(
        action=a.copy(),
        modified=np.zeros(n, bool),
        status=np.full(n, STATUS_PASSED, np.int8),
        correction=np.zeros(n),
        info={},
    )
