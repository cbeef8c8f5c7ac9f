"""The chapter-5 comparison: human drivers, a policy alone and the policy + each safety filter, in each
traffic mode.

Pure (no files): takes the merges and a policy, builds the world's tracks once (or takes them), and
returns every rollout and the per-episode metrics. :mod:`safeopt.experiments.merge` runs it as the ``safeopt merge``
experiment; the sweep (:mod:`safeopt.sweep`) runs it once per trial.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import pandas as pd

from safeopt.merge.data import Merge
from safeopt.merge.filters.base import SafetyFilter
from safeopt.merge.metrics import episode_metrics, summarize
from safeopt.merge.prepared import PreparedWorlds, run_policies
from safeopt.merge.rollout import Rollout
from safeopt.merge.sim import SimConfig, human_rollout
from safeopt.merge.world.fill import cached_fill
from safeopt.merge.world.past import dropped_in_episode
from safeopt.merge.world.tracks import Tracks, build_tracks
from safeopt.merge.world.traffic import WorldConfig, episode_world, overlapping_pairs, past_start_counts
from safeopt.progress import heartbeat

__all__ = ["ComparisonResult", "run_comparison", "fill_comparison"]


@dataclass(frozen=True, eq=False)
class ComparisonResult:
    """``rollouts[(policy, traffic)]``; ``episodes``: one row per (policy, traffic, merge);
    ``summary``: :func:`~safeopt.merge.metrics.summarize` over the subsets "all" and "test", plus
    ``filter_ms_per_step`` (the filter's wall time per call, i.e. per simulated step of the running merges
    at once, ms; NaN for unfiltered rows); ``sim_seconds`` and ``filter_seconds``: (policy, traffic) ->
    s and -> (total filter seconds, filter calls); ``filter_statistics``: (policy, traffic) -> the
    filter's :class:`~safeopt.merge.filters.base.FilterStatistics` of that run; ``world_overlaps``:
    traffic -> :func:`~safeopt.merge.world.traffic.overlapping_pairs` at the first state (n,) x 2 and
    :func:`~safeopt.merge.world.traffic.past_start_counts`."""

    rollouts: dict
    tracks: Tracks
    episodes: pd.DataFrame
    summary: pd.DataFrame
    sim_seconds: dict
    filter_seconds: dict
    filter_statistics: dict
    world_overlaps: dict


def run_comparison(
    merges: Sequence[Merge],
    policy: Callable,
    *,
    test_ids: Sequence[str],
    filters: Mapping[str, SafetyFilter],
    traffics: Sequence[str] = ("replay", "closed"),
    world: WorldConfig | None = None,
    sim: SimConfig | None = None,
    simulate_ids: Sequence[str] | None = None,
    progress: bool = False,
    policy_name: str = "bc",
    tracks: Tracks | None = None,
    human: bool = True,
) -> ComparisonResult:
    """Run the human row, ``policy`` alone and ``policy`` + each filter in each traffic mode.

    Policies are named ``"human"``, ``policy_name`` and ``f"{policy_name}+{filter name}"``; the
    human row's traffic is "recorded" (the replayed world). The tracks are built from every merge
    given (so that every car of the files is in the world); ``simulate_ids`` (default: all) picks the
    episodes. ``world`` gives the traffic options (its ``traffic`` is replaced by each of
    ``traffics``). Aggregates are over the simulated merges and over those among ``test_ids``.
    Every filter reports its statistics: one without ``statistics()`` (a user's own, not derived from
    :class:`~safeopt.merge.filters.base.FilterBase`) is run inside a
    :class:`~safeopt.merge.filters.base.TimedFilter`, which times its calls.

    ``tracks``: the tracks already built from these ``merges`` (a second comparison on the same merges,
    e.g. :func:`fill_comparison`), else built here. ``human`` False: no human row (nor, without
    "replay" in ``traffics``, the replayed world it needs).
    """
    world = world or WorldConfig()
    sim = sim or SimConfig()
    ids = [m.merge_id for m in merges]
    chosen = ids if simulate_ids is None else [i for i in ids if i in set(simulate_ids)]
    index = [ids.index(i) for i in chosen]
    if tracks is None:
        if progress:
            print(f"world: building the tracks of {len(merges)} merges", flush=True)
        with heartbeat("world: building the tracks", enabled=progress):
            tracks = build_tracks(merges)
    if "closed" in traffics and world.fill != "none":  # the synthetic lane-5 traffic, built once (cached)
        with heartbeat("world: the lane-5 fill", enabled=progress):
            cached_fill(tracks, merges, world.fill, seed=world.fill_seed, idm=world.idm, progress=progress)
    rollouts: dict[tuple[str, str], Rollout] = {}
    replay = None
    if human or "replay" in traffics:
        with heartbeat("world: the replayed world", enabled=progress):
            replay = episode_world(tracks, merges, replace(world, traffic="replay"), merge_index=index)
    if human:
        if progress:
            print(f"human: replaying {len(index)} recorded merges", flush=True)
        with heartbeat("human: replaying", enabled=progress):
            rollouts[("human", "recorded")] = human_rollout(replay, config=sim)
    seconds = {}
    stats = {}
    overlaps = {}
    for traffic in traffics:
        if traffic == "replay":
            w = replay
        else:
            if progress:
                print(f"world: {traffic} traffic (every vehicle's lead-in from the upstream edge)", flush=True)
            with heartbeat(f"world: {traffic} traffic", enabled=progress):
                w = episode_world(tracks, merges, replace(world, traffic=traffic), merge_index=index)
        overlaps[traffic] = (*overlapping_pairs(w, 0), {**past_start_counts(w), "leave": dropped_in_episode(w)})
        one = PreparedWorlds(tracks=tracks, merge_ids=tuple(chosen), world=world, worlds={traffic: w})
        runs = run_policies(one, policy, filters=filters, sim=sim, policy_name=policy_name, unfiltered=True,
                            progress=progress)
        rollouts.update(runs.rollouts)
        seconds.update(runs.sim_seconds)
        stats.update(runs.filter_statistics)
    if progress:
        print(f"metrics: {len(rollouts)} runs", flush=True)
    with heartbeat("metrics", enabled=progress):
        episodes = pd.concat([episode_metrics(r) for r in rollouts.values()], ignore_index=True)
    test = set(test_ids)
    episodes["test_merge"] = episodes.merge_id.isin(test)
    summary = summarize(episodes, subsets={"all": chosen, "test": [i for i in chosen if i in test]})
    summary["filter_ms_per_step"] = [
        1e3 * stats[k].seconds / max(stats[k].calls, 1) if k in stats else float("nan")
        for k in zip(summary.policy, summary.traffic)
    ]
    filter_time = {k: (float(st.seconds), int(st.calls)) for k, st in stats.items()}
    return ComparisonResult(rollouts=rollouts, tracks=tracks, episodes=episodes, summary=summary,
                            sim_seconds=seconds, filter_seconds=filter_time, filter_statistics=stats,
                            world_overlaps=overlaps)


def fill_comparison(merges: Sequence[Merge], policy: Callable, *, test_ids: Sequence[str],
                    filters: Mapping[str, SafetyFilter], world: WorldConfig, seeds: Sequence[int],
                    simulate_ids: Sequence[str] | None = None, done: ComparisonResult | None = None,
                    tracks: Tracks | None = None, progress: bool = False) -> pd.DataFrame:
    """Closed traffic with the synthetic lane-5 traffic off (``fill`` "none") and on ("measured",
    each fill seed of ``seeds``): the "all" rows of the summary, with columns ``fill`` and ``seed``
    (0 with the fill off). ``done``, a comparison already run with ``world``, stands for its own
    setting instead of running it again, and lends its tracks (or ``tracks``, built from ``merges``);
    the other settings run the policy rows only (no human row: it is no closed-traffic row)."""
    tracks = tracks if tracks is not None else (done.tracks if done is not None else None)
    rows = []
    for fill, seed in [("none", 0)] + [("measured", int(s)) for s in seeds]:
        if done is not None and (fill, seed) == (world.fill, int(world.fill_seed) if world.fill != "none" else 0):
            summary = done.summary
        else:
            summary = run_comparison(merges, policy, test_ids=test_ids, filters=filters, traffics=("closed",),
                                     world=replace(world, fill=fill, fill_seed=seed), simulate_ids=simulate_ids,
                                     progress=progress, tracks=tracks, human=False).summary
        part = summary[(summary.subset == "all") & (summary.traffic == "closed")]
        rows.append(part.assign(fill=fill, seed=seed))
    return pd.concat(rows, ignore_index=True)
