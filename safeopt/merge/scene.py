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

from dataclasses import dataclass, field, fields
from typing import Protocol, runtime_checkable

import numpy as np

from safeopt.errors import ModelError

__all__ = [
    "VehicleBatch",
    "Scene",
    "FilterOutput",
    "SafetyFilter",
    "STATUS_PASSED",
    "STATUS_CORRECTED",
    "STATUS_FALLBACK",
    "passthrough_output",
]

#: :attr:`FilterOutput.status` codes.
STATUS_PASSED, STATUS_CORRECTED, STATUS_FALLBACK = 0, 1, 2

_FLOAT_FIELDS = ("x", "y", "vx", "vy", "length", "width")


def _take(arr: np.ndarray, idx) -> np.ndarray:
    return np.asarray(arr)[idx]


@dataclass(frozen=True)
class VehicleBatch:
    """n vehicles, one per simulated merge; every field an (n,) array.

    Attributes
    ----------
    x, y:
        Front-centre lateral and longitudinal position, ft.
    vx, vy:
        Lateral and longitudinal velocity, ft/frame (constant-velocity predictions use them).
    length, width:
        Box size, ft.
    present:
        (n,) bool; False where there is no such vehicle (placeholder rows in the data). Filters and
        metrics ignore absent vehicles (their float fields may hold anything finite).
    """

    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    length: np.ndarray
    width: np.ndarray
    present: np.ndarray

    def __post_init__(self) -> None:
        n = None
        for name in _FLOAT_FIELDS:
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.ndim != 1:
                raise ModelError(f"VehicleBatch.{name} must be a 1-D (n,) array, got shape {arr.shape}")
            if n is None:
                n = arr.shape[0]
            elif arr.shape[0] != n:
                raise ModelError(f"VehicleBatch.{name} has {arr.shape[0]} entries, expected {n} like x")
            object.__setattr__(self, name, arr)
        present = np.asarray(self.present, dtype=bool)
        if present.shape != (n,):
            raise ModelError(f"VehicleBatch.present must have shape ({n},), got {present.shape}")
        object.__setattr__(self, "present", present)

    @property
    def n(self) -> int:
        """Number of vehicles (= merges in the batch)."""
        return int(self.x.shape[0])

    @property
    def rear(self) -> np.ndarray:
        """(n,) longitudinal position of the rear bumper, ft (y - length)."""
        return self.y - self.length

    def take(self, idx) -> VehicleBatch:
        """The sub-batch at integer indices or a boolean mask."""
        return VehicleBatch(**{f.name: _take(getattr(self, f.name), idx) for f in fields(self)})

    @staticmethod
    def absent(n: int) -> VehicleBatch:
        """A batch of n absent vehicles (zeros, ``present`` all False)."""
        z = np.zeros(n)
        return VehicleBatch(x=z, y=z, vx=z, vy=z, length=z, width=z, present=np.zeros(n, bool))


@dataclass(frozen=True)
class Scene:
    """The state of n merges at one step.

    Attributes
    ----------
    ego:
        The merging (controlled) vehicles.
    front:
        Closest vehicle ahead in the TARGET lane.
    back:
        Closest vehicle behind in the target lane (the "yielding" vehicle).
    leader:
        Vehicle ahead in the ego's OWN lane (from NGSIM's Preceeding/Space_Hdwy).
    lane:
        (n,) int, the ego's current lane id (7 ramp, 6 auxiliary, 5 target).
    frame:
        (n,) int, the step index within each episode.
    others:
        Further vehicles near the ego, a tuple of k :class:`VehicleBatch` of n each (k = 0 by default):
        batch j holds, for every merge, one more vehicle (absent where there is none). The simulator
        with ego-relative neighbours (``SimConfig(neighbours="pool")``) passes the second-nearest
        target-lane cars ahead and behind the simulated ego (``(front2, back2)``), so that a car
        that is about to become the front or back one is already shown. Filters keep their distance
        to every present vehicle here as to ``front``/``back``; metrics check them alike.
    """

    ego: VehicleBatch
    front: VehicleBatch
    back: VehicleBatch
    leader: VehicleBatch
    lane: np.ndarray
    frame: np.ndarray
    others: tuple = ()

    def __post_init__(self) -> None:
        n = self.ego.n
        for name in ("front", "back", "leader"):
            if getattr(self, name).n != n:
                raise ModelError(f"Scene.{name} has {getattr(self, name).n} vehicles, ego has {n}")
        others = tuple(self.others)
        for j, o in enumerate(others):
            if not isinstance(o, VehicleBatch) or o.n != n:
                raise ModelError(f"Scene.others[{j}] must be a VehicleBatch of {n} vehicles (one per merge)")
        object.__setattr__(self, "others", others)
        for name in ("lane", "frame"):
            arr = np.asarray(getattr(self, name), dtype=int)
            if arr.shape != (n,):
                raise ModelError(f"Scene.{name} must have shape ({n},), got {arr.shape}")
            object.__setattr__(self, name, arr)

    @property
    def n(self) -> int:
        """Number of merges in the batch."""
        return self.ego.n

    def take(self, idx) -> Scene:
        """The sub-batch at integer indices or a boolean mask."""
        return Scene(
            ego=self.ego.take(idx),
            front=self.front.take(idx),
            back=self.back.take(idx),
            leader=self.leader.take(idx),
            lane=_take(self.lane, idx),
            frame=_take(self.frame, idx),
            others=tuple(o.take(idx) for o in self.others),
        )

    def vehicles(self) -> tuple[VehicleBatch, ...]:
        """Every other vehicle of the scene: ``(front, back, leader, *others)``."""
        return (self.front, self.back, self.leader, *self.others)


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
