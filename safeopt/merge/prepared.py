"""The filter-independent half of a merge comparison, built once, and the seam that runs one policy set
on it.

:func:`prepare_worlds` builds what no policy or filter changes: the tracks of every merge and the
episode world of each traffic mode over the simulated merges (:class:`PreparedWorlds`).
:func:`run_policies` runs one policy, alone and/or through each of some filters, on those worlds. A
comparison (``run_comparison``) is both in turn plus the human row; a parameter sweep
(:mod:`safeopt.sweep`) prepares the worlds once and runs only the filtered policy in each trial, so
that the human and unfiltered rows, the tracks and the worlds are not rebuilt per trial.

Pure (no files); every array is the simulator's own (:class:`~safeopt.merge.world.traffic.EpisodeWorld`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

from safeopt.errors import ModelError
from safeopt.merge.data import Merge
from safeopt.merge.filters.base import SafetyFilter, with_statistics
from safeopt.merge.rollout import Rollout
from safeopt.merge.sim import SimConfig, simulate
from safeopt.merge.world.tracks import Tracks, build_tracks
from safeopt.merge.world.traffic import TRAFFIC_MODES, EpisodeWorld, WorldConfig, episode_world

__all__ = ["PreparedWorlds", "PolicyRuns", "prepare_worlds", "rebuild_worlds", "only_traffic", "run_policies"]


@dataclass(frozen=True, eq=False)
class PreparedWorlds:
    """The worlds a policy set runs in: ``tracks`` (built from every merge, so that every car of the files
    is in the world), ``merge_ids`` (the n simulated merges, in the order of the merges given),
    ``world`` (the traffic options; its ``traffic`` is replaced per mode) and ``worlds``: traffic mode
    -> :class:`~safeopt.merge.world.traffic.EpisodeWorld` of the n merges."""

    tracks: Tracks
    merge_ids: tuple[str, ...]
    world: WorldConfig
    worlds: Mapping[str, EpisodeWorld]

    @property
    def traffics(self) -> tuple[str, ...]:
        return tuple(self.worlds)


@dataclass(frozen=True, eq=False)
class PolicyRuns:
    """``rollouts[(policy name, traffic)]``; ``sim_seconds``: same keys -> wall s of the run;
    ``filter_statistics``: (name, traffic) -> the filter's
    :class:`~safeopt.merge.filters.base.FilterStatistics` of that run (filtered runs only)."""

    rollouts: dict
    sim_seconds: dict
    filter_statistics: dict


def _index(merges: Sequence[Merge], simulate_ids: Sequence[str] | None) -> list[int]:
    ids = [m.merge_id for m in merges]
    if simulate_ids is None:
        return list(range(len(ids)))
    wanted = set(simulate_ids)
    unknown = sorted(wanted - set(ids))
    if unknown:
        raise ModelError(f"simulate_ids names {len(unknown)} merge(s) not among the merges given, e.g. "
                         f"{unknown[0]!r}; pick ids from the loaded merges")
    return [i for i, m in enumerate(ids) if m in wanted]


def _worlds(tracks: Tracks, merges: Sequence[Merge], index: list[int], traffics: Sequence[str],
            world: WorldConfig) -> dict[str, EpisodeWorld]:
    bad = [t for t in traffics if t not in TRAFFIC_MODES]
    if bad or not traffics:
        raise ModelError(f"traffic modes must be among {', '.join(TRAFFIC_MODES)}, got {list(traffics)!r}")
    return {t: episode_world(tracks, merges, replace(world, traffic=t), merge_index=index) for t in traffics}


def prepare_worlds(merges: Sequence[Merge], *, traffics: Sequence[str] = ("replay", "closed"),
                   world: WorldConfig | None = None, simulate_ids: Sequence[str] | None = None,
                   tracks: Tracks | None = None) -> PreparedWorlds:
    """The tracks of ``merges`` (or ``tracks``, already built from them) and the world of each of
    ``traffics`` over the merges of ``simulate_ids`` (default: all), with the options of ``world``."""
    world = world or WorldConfig()
    tracks = build_tracks(merges) if tracks is None else tracks
    index = _index(merges, simulate_ids)
    if not index:
        raise ModelError("prepare_worlds needs at least one merge to simulate; simulate_ids selected none")
    return PreparedWorlds(tracks=tracks, merge_ids=tuple(merges[i].merge_id for i in index), world=world,
                          worlds=_worlds(tracks, merges, index, traffics, world))


def rebuild_worlds(prepared: PreparedWorlds, merges: Sequence[Merge], world: WorldConfig) -> PreparedWorlds:
    """``prepared`` with the traffic options ``world`` (the same tracks, merges and modes); itself when
    ``world`` is the one it was built with."""
    if world == prepared.world:
        return prepared
    return PreparedWorlds(tracks=prepared.tracks, merge_ids=prepared.merge_ids, world=world,
                          worlds=_worlds(prepared.tracks, merges, _index(merges, prepared.merge_ids),
                                         prepared.traffics, world))


def only_traffic(prepared: PreparedWorlds, traffic: str) -> PreparedWorlds:
    """``prepared`` with the world of one traffic mode only (the same arrays, not copied), so that a
    run of one mode (a sweep's task) rebuilds and simulates that mode alone."""
    if traffic not in prepared.worlds:
        raise ModelError(f"traffic {traffic!r} is not among the prepared modes {', '.join(prepared.worlds)}; "
                         "prepare the worlds with it")
    return replace(prepared, worlds={traffic: prepared.worlds[traffic]})


def run_policies(prepared: PreparedWorlds, policy: Callable, *, filters: Mapping[str, SafetyFilter],
                 sim: SimConfig | None = None, policy_name: str = "bc", unfiltered: bool = True,
                 progress: bool = False) -> PolicyRuns:
    """Run ``policy`` alone (with ``unfiltered``) and through each of ``filters`` in every world of
    ``prepared``; runs are named ``policy_name`` and ``f"{policy_name}+{filter name}"``. A filter
    without ``statistics()`` is run inside a :class:`~safeopt.merge.filters.base.TimedFilter`."""
    sim = sim or SimConfig()
    rollouts: dict[tuple[str, str], Rollout] = {}
    seconds, stats = {}, {}
    for traffic, w in prepared.worlds.items():
        runs = ([(policy_name, None)] if unfiltered else []) + [
            (f"{policy_name}+{k}", with_statistics(f)) for k, f in filters.items()]
        for name, flt in runs:
            ro = simulate(w, policy, safety_filter=flt, config=sim, progress=progress, name=f"{name} {traffic}")
            rollouts[(name, traffic)] = replace(ro, policy=name)
            seconds[(name, traffic)] = ro.wall_seconds
            if flt is not None:
                # read right after the run: the same filter object serves every traffic mode (reset(n)
                # restarts its statistics at the start of each simulate)
                stats[(name, traffic)] = flt.statistics()
    return PolicyRuns(rollouts=rollouts, sim_seconds=seconds, filter_statistics=stats)
