"""One base for every safety filter: the bookkeeping is done once, a filter supplies only its decision.

:class:`FilterBase` is a template method in the style of highway-env's ``AbstractEnv.step``:
``filter(scene, a_bc)`` validates the inputs (:func:`check_step_inputs`), calls the filter's
:meth:`FilterBase.decide` (its action and a mode code per merge), maps the modes to statuses
(:attr:`FilterBase.MODE_STATUS`), counts, times, and assembles the
:class:`~safeopt.merge.scene.FilterOutput` once. Its statistics over a run (since the last
``reset``) are :meth:`FilterBase.statistics`.

:class:`SafetyFilter` is the filters' protocol: the simulator's
(:class:`safeopt.merge.scene.SafetyFilter`: ``name``, ``reset(n)``, ``__call__(scene, a_bc)``) plus
``statistics()``. A filter of a user's own that has no ``statistics()`` still gets them:
:func:`with_statistics` wraps it in :class:`TimedFilter`, which times its calls and counts the
statuses it returns; ``safeopt.experiments.comparison`` does this for every filter it runs.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from safeopt.errors import ModelError
from safeopt.merge.scene import STATUS_CORRECTED, STATUS_FALLBACK, STATUS_PASSED, FilterOutput, Scene, selector

__all__ = [
    "FilterStatistics",
    "Decision",
    "SafetyFilter",
    "FilterBase",
    "TimedFilter",
    "with_statistics",
    "check_step_inputs",
]


@dataclass(frozen=True)
class FilterStatistics:
    """What a filter did over one simulation run (since its last ``reset``).

    ``seconds``: wall time spent in its calls, s; ``calls``: calls (simulated steps of all merges at
    once); ``steps``: merge-steps filtered (the sum of n over the calls); ``counts``: merge-steps per
    mode name, plus filter-specific counters (for example ``"seek"`` or ``"nlp_calls"``).
    """

    seconds: float = 0.0
    calls: int = 0
    steps: int = 0
    counts: Mapping[str, int] = field(default_factory=dict)

    @property
    def ms_per_call(self) -> float:
        """Wall time per call, ms (NaN before the first call)."""
        return 1e3 * self.seconds / self.calls if self.calls else float("nan")


@dataclass(frozen=True)
class Decision:
    """A filter's decision for the n merges of one step.

    ``action`` (n, 2) ft/frame, finite; ``mode`` (n,) int codes into the filter's ``MODES``; ``info``
    the filter's own per-step data (``FilterOutput.info``); ``counts`` filter-specific counters of
    this step, added to its statistics.
    """

    action: np.ndarray
    mode: np.ndarray
    info: dict = field(default_factory=dict)
    counts: Mapping[str, int] = field(default_factory=dict)


@runtime_checkable
class SafetyFilter(Protocol):
    """One step of a safety filter for a batch of merges, and its statistics over a run.

    ``filter(scene, a_bc)`` takes the scene and the policy's (n, 2) actions (ft/frame) and returns a
    :class:`~safeopt.merge.scene.FilterOutput`; ``filter.reset(n)`` starts a batch of n episodes
    (clears per-episode memory and the statistics); ``filter.statistics()`` the
    :class:`FilterStatistics` since then.
    """

    name: str

    def __call__(self, scene: Scene, a_bc: np.ndarray) -> FilterOutput: ...

    def reset(self, n: int) -> None: ...

    def statistics(self) -> FilterStatistics: ...


def check_step_inputs(scene: Scene, a_bc) -> np.ndarray:
    """``a_bc`` as a finite (n, 2) float array for ``scene``, every present vehicle of which has finite
    positions, velocities and non-negative sizes; :class:`~safeopt.errors.ModelError` otherwise."""
    a_bc = np.asarray(a_bc, dtype=float)
    n = scene.n
    if a_bc.shape != (n, 2):
        raise ModelError(f"a_bc must have shape ({n}, 2): one (a_x, a_y) per merge (a_bc must have shape (n, 2) "
                         f"for a scene of n merges), got {a_bc.shape}")
    if not np.all(np.isfinite(a_bc)):
        bad = np.flatnonzero(~np.isfinite(a_bc).all(axis=1))
        raise ModelError(f"a_bc contains NaN or inf at merges {bad[:5].tolist()}; the policy's actions must be finite")
    for name, vb in (("ego", scene.ego), ("nearby", scene.nearby)):
        mask = np.ones(vb.x.shape, bool) if name == "ego" else vb.present
        for f in ("x", "y", "vx", "vy", "length", "width"):
            arr = getattr(vb, f)
            for problem, bad in (("contains NaN or inf", mask & ~np.isfinite(arr)),
                                 ("must be >= 0 (ft)", mask & (arr < 0.0) if f in ("length", "width") else None)):
                if bad is None or not bad.any():
                    continue
                merges = np.flatnonzero(bad if bad.ndim == 1 else bad.any(axis=1))
                where = name if bad.ndim == 1 else f"{name}[{int(np.argmax(bad[merges[0]]))}]"
                raise ModelError(f"scene.{where}.{f} {problem} at merges {merges[:5].tolist()} "
                                 "(present vehicles need finite positions, velocities and sizes >= 0)")
    return a_bc


class FilterBase:
    """The bookkeeping of a safety filter; a subclass implements :meth:`decide` (and, with per-episode
    memory, :meth:`reset_memory`).

    Class attributes: ``name``; ``MODES`` the mode names (``info["mode"]`` codes index them; each is also
    a key of ``statistics().counts``); ``MODE_STATUS`` the :class:`~safeopt.merge.scene.FilterOutput`
    status of each mode; ``UNCHANGED_PASSES`` the modes whose status is PASSED wherever the action equals
    a_bc (default: the modes with status CORRECTED, since a correction that changed nothing passed);
    ``EXTRA_COUNTS`` the names of the filter's own counters.

    A call validates the inputs, calls ``decide``, and returns the ``FilterOutput`` with ``info`` =
    the decision's info plus ``mode`` (n,) int8 and ``solve_time`` (n,) (the call's wall time over its
    n merges, s).
    """

    name: str = "filter"
    MODES: tuple[str, ...] = ("passed", "corrected", "fallback")
    MODE_STATUS: tuple[int, ...] = (STATUS_PASSED, STATUS_CORRECTED, STATUS_FALLBACK)
    UNCHANGED_PASSES: tuple[int, ...] | None = None
    EXTRA_COUNTS: tuple[str, ...] = ()

    def __init__(self) -> None:
        self._restart_statistics()

    def _restart_statistics(self) -> None:
        self._seconds, self._calls = 0.0, 0
        self._counts = dict.fromkeys(("steps", *self.MODES, *self.EXTRA_COUNTS), 0)

    # -- what a filter supplies -------------------------------------------------------------------
    def decide(self, scene: Scene, a_bc: np.ndarray) -> Decision:
        """The filter's action for the n merges of ``scene`` given the validated (n, 2) ``a_bc``."""
        raise NotImplementedError

    def reset_memory(self, n: int) -> None:
        """Forget the per-episode memory for a batch of n episodes (none by default)."""

    def select_memory(self, keep: np.ndarray) -> None:
        """Keep the per-episode memory of the episodes ``keep`` ((m,) indices into the batch) only (none by
        default). A subclass with memory overrides it with :meth:`reset_memory`; one that overrides only
        :meth:`reset_memory` is not :attr:`selectable`, and the simulator keeps its batch whole."""

    @property
    def selectable(self) -> bool:
        """Whether :meth:`select` keeps the memory right: no per-episode memory, or its own
        :meth:`select_memory`."""
        cls = type(self)
        return cls.reset_memory is FilterBase.reset_memory or cls.select_memory is not FilterBase.select_memory

    def select(self, keep) -> None:
        """The simulator drops ended episodes: the batch keeps only ``keep`` ((m,) indices into it)."""
        self.select_memory(np.asarray(keep, int))

    # -- the bookkeeping, once --------------------------------------------------------------------
    def reset(self, n: int) -> None:
        """Start a batch of n episodes: forget the per-episode memory and restart the statistics."""
        self.reset_memory(int(n))
        self._restart_statistics()

    def __call__(self, scene: Scene, a_bc: np.ndarray) -> FilterOutput:
        t0 = time.perf_counter()
        a_bc = check_step_inputs(scene, a_bc)
        d = self.decide(scene, a_bc)
        action, mode = np.asarray(d.action, dtype=float), np.asarray(d.mode, dtype=np.int8)
        modified = np.any(action != a_bc, axis=1)
        status = np.asarray(self.MODE_STATUS, np.int8)[mode]
        passes = self.UNCHANGED_PASSES
        if passes is None:
            passes = tuple(k for k, s in enumerate(self.MODE_STATUS) if s == STATUS_CORRECTED)
        status = np.where(~modified & np.isin(mode, passes), STATUS_PASSED, status).astype(np.int8)
        for code, key in enumerate(self.MODES):
            self._counts[key] += int(np.sum(mode == code))
        for key, value in d.counts.items():
            self._counts[key] += int(value)
        self._counts["steps"] += scene.n
        elapsed = time.perf_counter() - t0
        self._seconds += elapsed
        self._calls += 1
        info = {"mode": mode, **d.info, "solve_time": np.full(scene.n, elapsed / max(scene.n, 1))}
        return FilterOutput(action=action, modified=modified, status=status,
                            correction=np.linalg.norm(action - a_bc, axis=1), info=info)

    def statistics(self) -> FilterStatistics:
        """The :class:`FilterStatistics` since the last :meth:`reset`."""
        return FilterStatistics(self._seconds, self._calls, self._counts["steps"], dict(self._counts))

    @property
    def counts(self) -> dict[str, int]:
        """Merge-steps per mode and the filter's own counters since the last reset (a copy)."""
        return dict(self._counts)

    @property
    def seconds(self) -> float:
        """Wall time spent in calls since the last reset, s."""
        return self._seconds

    @property
    def calls(self) -> int:
        """Calls since the last reset."""
        return self._calls


class TimedFilter:
    """A filter of a user's own without ``statistics()``, timed: its calls' wall time, and its returned
    statuses counted as ``"passed"``, ``"corrected"`` and ``"fallback"``. Implements :class:`SafetyFilter`;
    everything else goes to the wrapped filter (``inner``)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.name = inner.name
        self._stats = FilterStatistics(counts=_status_counts())

    def reset(self, n: int) -> None:
        self.inner.reset(n)
        self._stats = FilterStatistics(counts=_status_counts())

    @property
    def selectable(self) -> bool:
        """Whether the wrapped filter follows the simulator's dropping of ended episodes."""
        return selector(self.inner) is not None

    def select(self, keep) -> None:
        """The wrapped filter's ``select`` (see :func:`~safeopt.merge.scene.selector`)."""
        self.inner.select(keep)

    def __call__(self, scene: Scene, a_bc: np.ndarray) -> FilterOutput:
        t0 = time.perf_counter()
        out = self.inner(scene, a_bc)
        elapsed = time.perf_counter() - t0
        s = self._stats
        counts = dict(s.counts)
        if isinstance(out, FilterOutput):
            for key, code in (("passed", STATUS_PASSED), ("corrected", STATUS_CORRECTED),
                              ("fallback", STATUS_FALLBACK)):
                counts[key] += int(np.sum(out.status == code))
            counts["steps"] += int(out.status.shape[0])
        self._stats = FilterStatistics(s.seconds + elapsed, s.calls + 1, counts["steps"], counts)
        return out

    def statistics(self) -> FilterStatistics:
        return self._stats


def _status_counts() -> dict[str, int]:
    return {"steps": 0, "passed": 0, "corrected": 0, "fallback": 0}


def with_statistics(flt):
    """``flt`` itself if it provides ``statistics()``, else ``flt`` wrapped in a :class:`TimedFilter`. An
    object that is not a filter at all (not callable, or without ``reset`` or a ``name`` string) is
    returned as it is, so that the simulator's protocol check reports what is missing."""
    if callable(getattr(flt, "statistics", None)):
        return flt
    if not (callable(flt) and callable(getattr(flt, "reset", None)) and isinstance(getattr(flt, "name", None), str)):
        return flt
    return TimedFilter(flt)
