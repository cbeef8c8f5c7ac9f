"""One trial: one whole configuration over the merges of the split; the shared :class:`TrialContext`
and the sweep loop.

What no filter config changes is built once per sweep (:func:`make_context`) and shared by every
trial: the merges, the tracks and the world of each traffic mode over the selection merges and over
the test merges (:func:`~safeopt.merge.prepared.prepare_worlds`), and the policy (BC, trained once).
A trial then runs only the filtered policy (:func:`~safeopt.merge.prepared.run_policies`): not the
human or the unfiltered rows, and the worlds are rebuilt (from the shared tracks) only for a trial
that sets ``world.*`` keys. An executor runs a trial as one task per traffic mode (:class:`Part`,
:func:`run_part`); the driver joins them (:func:`trial_result`), so a trial's row is the same however
its parts ran.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from safeopt.merge.prepared import PreparedWorlds

__all__ = ["TrialContext", "Part", "make_context", "run_part", "parts_of", "trial_result", "test_result", "run_trial",
           "run_sweep", "evaluate", "evaluate_unfiltered", "Progress"]


@dataclass(frozen=True, eq=False)
class TrialContext:
    """What every trial shares (built once; sent once to each worker): the merges (all of them, so that the
    world holds every car), the policy (BC, trained once), the filter's registry name, the traffic modes,
    the merges a trial simulates (``train_ids``: the selection merges), their ``folds`` (k lists of ids;
    one list for no k-fold), the held-out ``test_ids`` (only :func:`evaluate` runs them) and the prepared
    worlds (default world options) of the selection merges (``selection``) and of the test merges (``test``)."""

    merges: tuple
    policy: Callable
    filter: str
    traffic: tuple[str, ...]
    train_ids: tuple[str, ...]
    folds: tuple[tuple[str, ...], ...]
    test_ids: tuple[str, ...]
    selection: PreparedWorlds
    test: PreparedWorlds

    def warm_up(self) -> None:
        """Pay a worker's one-time costs before its first trial, so that no trial's ``cpu_s`` holds them:
        the simulator's and the filter's imports and the solver's compiled kernels (loaded from numba's
        cache, or compiled). One closed-loop step of the defaults on the first selection world; the
        shared worlds are only read, and nothing of the step is kept."""
        from safeopt.merge.sim import ClosedLoop
        from safeopt.sweep.space import build

        flt, sim, _ = build(self.filter, {})
        world = next(iter(self.selection.worlds.values()))
        loop = ClosedLoop(world, config=sim, idm=world.config.idm, human=False)
        scene, features, _ = loop.observe()
        flt.reset(world.n)
        flt(scene, np.asarray(self.policy(features), dtype=float))


def make_context(config, merges: Sequence, policy: Callable | None, split) -> TrialContext:
    """The context of ``config``: selection merges = the split's training and validation merges (at most
    ``max_merges``, spread over them), cut into ``folds`` by merge with the split seed; test = its test
    merges. Builds the tracks once and the world of each traffic mode over each set of merges. ``policy``
    None: set it later (``dataclasses.replace``), e.g. once BC is trained while the worlds are built."""
    from safeopt.errors import ModelError
    from safeopt.merge.prepared import prepare_worlds
    from safeopt.merge.world.tracks import build_tracks

    pool = sorted(set(split.train) | set(split.validation))
    if config.max_merges is not None and config.max_merges < len(pool):
        pool = [pool[i] for i in np.linspace(0, len(pool) - 1, config.max_merges).round().astype(int)]
    if config.folds > len(pool):
        raise ModelError(f"[split] folds = {config.folds} exceeds the {len(pool)} selection merges; use fewer folds")
    if not split.test:
        raise ModelError("the split has no test merges; give [split] fractions a test share that leaves at least one")
    order = np.random.default_rng(config.split_seed).permutation(len(pool))
    folds = tuple(tuple(sorted(pool[i] for i in part)) for part in np.array_split(order, config.folds))
    merges = tuple(merges)
    tracks = build_tracks(merges)
    test_ids = tuple(sorted(split.test))
    prepared = {name: prepare_worlds(merges, traffics=config.traffic, simulate_ids=ids, tracks=tracks)
                for name, ids in (("selection", pool), ("test", test_ids))}
    return TrialContext(merges=merges, policy=policy, filter=config.filter, traffic=tuple(config.traffic),
                        train_ids=tuple(pool), folds=folds, test_ids=test_ids, **prepared)


def _metrics(episodes: pd.DataFrame, subsets: dict) -> dict:
    from safeopt.merge.metrics import summarize
    from safeopt.sweep.config import METRICS

    summary = summarize(episodes, subsets=subsets)
    return {f"{r.subset}.{r.traffic}.{m}": getattr(r, m) for r in summary.itertuples() for m in METRICS}


@dataclass(frozen=True)
class Part:
    """One task of an executor: one configuration (``overrides``; ``filtered=False``: the policy alone) in one
    ``traffic`` mode over the selection merges (``test=False``) or the held-out test merges, with ``policy``
    (None: the context's). ``key`` names what the part belongs to (a trial number, or a held-out run)."""

    key: object
    overrides: dict
    traffic: str
    test: bool = False
    policy: Callable | None = None
    filtered: bool = True


def run_part(context: TrialContext, part: Part) -> tuple[Part, pd.DataFrame, float, float]:
    """``(part, episodes, wall s, CPU s)`` of one part: the policy + the filter of ``part.overrides`` (or
    the policy alone) in the world of ``part.traffic`` (rebuilt from the shared tracks only for ``world.*``
    keys). ``part.policy`` is dropped from the returned part (it is the caller's)."""
    from dataclasses import replace

    from safeopt.merge.metrics import episode_metrics
    from safeopt.merge.prepared import only_traffic, rebuild_worlds, run_policies
    from safeopt.sweep.space import build

    start, cpu = time.perf_counter(), time.process_time()
    flt, sim, world = build(context.filter, part.overrides)
    prepared = only_traffic(context.test if part.test else context.selection, part.traffic)
    prepared = rebuild_worlds(prepared, context.merges, world)
    policy = context.policy if part.policy is None else part.policy
    runs = run_policies(prepared, policy, sim=sim, unfiltered=not part.filtered,
                        filters={context.filter: flt} if part.filtered else {})
    (rollout,) = runs.rollouts.values()
    episodes = episode_metrics(rollout)
    return replace(part, policy=None), episodes, time.perf_counter() - start, time.process_time() - cpu


def parts_of(key, overrides: dict, traffic: Sequence[str], **kw) -> list[Part]:
    """The parts of one configuration, one per traffic mode: the closed mode first (its runs are the
    longer ones, so a queue of parts ends on shorter ones)."""
    return [Part(key, overrides, t, **kw) for t in sorted(traffic, key=lambda t: t != "closed")]


def _joined(context: TrialContext, results: list) -> tuple[pd.DataFrame, float, float]:
    """The episodes of one configuration's parts in the context's traffic order, and their wall and CPU s."""
    by = {part.traffic: (episodes, wall, cpu) for part, episodes, wall, cpu in results}
    episodes = pd.concat([by[t][0] for t in context.traffic if t in by], ignore_index=True)
    return episodes, sum(v[1] for v in by.values()), sum(v[2] for v in by.values())


def _subsets(context: TrialContext) -> dict:
    subsets = {"train": list(context.train_ids)}
    if len(context.folds) > 1:
        subsets.update({f"fold{i}": list(f) for i, f in enumerate(context.folds)})
    return subsets


def trial_result(context: TrialContext, trial: int, results: list) -> tuple[int, dict, pd.DataFrame]:
    """``(trial, row, episodes)`` of a trial from the results of its parts (:func:`run_part`, one per
    traffic mode); ``row``: the metrics per subset ("train", and "fold<i>" with k-fold) and traffic mode,
    ``wall_s`` and ``cpu_s``: the parts' wall and CPU time, summed (s)."""
    episodes, wall, cpu = _joined(context, results)
    metrics = _metrics(episodes, _subsets(context))
    episodes.insert(0, "trial", trial)
    return trial, {**metrics, "wall_s": round(wall, 3), "cpu_s": round(cpu, 3)}, episodes


def run_trial(context: TrialContext, task: tuple[int, dict]) -> tuple[int, dict, pd.DataFrame]:
    """``(trial, row, episodes)`` of ``task = (trial, overrides)`` on the selection merges, its parts run
    here one after the other (:func:`trial_result`)."""
    trial, overrides = task
    return trial_result(context, trial, [run_part(context, p) for p in parts_of(trial, overrides, context.traffic)])


def test_result(context: TrialContext, results: list) -> tuple[dict, pd.DataFrame]:
    """Metrics (subset "test") and episodes of one configuration on the held-out test merges, from the
    results of its parts."""
    episodes, _, _ = _joined(context, results)
    return _metrics(episodes, {"test": list(context.test_ids)}), episodes


def evaluate(context: TrialContext, overrides: dict, policy: Callable | None = None) -> tuple[dict, pd.DataFrame]:
    """Metrics (subset "test") and episodes of ``overrides`` on the held-out test merges, with ``policy``
    (default: the context's; another BC seed for the seed spread)."""
    parts = parts_of("test", overrides, context.traffic, test=True, policy=policy)
    return test_result(context, [run_part(context, p) for p in parts])


def evaluate_unfiltered(context: TrialContext, policy: Callable | None = None) -> tuple[dict, pd.DataFrame]:
    """Metrics (subset "test") and episodes of the policy alone (no filter) on the held-out test merges."""
    parts = parts_of("bc", {}, context.traffic, test=True, policy=policy, filtered=False)
    return test_result(context, [run_part(context, p) for p in parts])


class Progress:
    """Trials done out of the total, with the elapsed time and an ETA; a rewritten line on a terminal,
    one plain line per trial elsewhere (logs, CI)."""

    def __init__(self, total: int, done: int, *, stream=None, enabled: bool = True) -> None:
        self.total, self.done, self.start_done = total, done, done
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def line(self) -> str:
        elapsed = time.perf_counter() - self.t0
        ran = self.done - self.start_done
        eta = elapsed / ran * (self.total - self.done) if ran else float("nan")
        eta_text = "?" if not np.isfinite(eta) else f"{eta:.0f} s"
        return f"trials {self.done}/{self.total}, {elapsed:.0f} s elapsed, ETA {eta_text}"

    def step(self) -> None:
        self.done += 1
        if self.enabled:
            end = "\n" if (not self.tty or self.done == self.total) else ""
            print(("\r" if self.tty else "") + self.line(), end=end, file=self.stream, flush=True)


def run_sweep(config, context: TrialContext, store, executor, *, progress: bool = True, on_trial=None,
              stream=None) -> pd.DataFrame:
    """Run every trial of ``config`` that ``store`` does not hold yet on ``executor``, as one task per
    trial and traffic mode (:func:`parts_of`: the queue's last tasks are half a trial, so the workers
    finish closer together); each trial is written to the store as soon as its parts are in (so an
    interrupted sweep resumes where it stopped). ``on_trial(trial)`` is called after each. Returns the
    store's rows."""
    from safeopt.sweep.space import expand

    trials = expand(config)
    done = store.done()
    todo = [(i, t) for i, t in enumerate(trials) if i not in done]
    bar = Progress(len(trials), len(trials) - len(todo), stream=stream, enabled=progress)
    tasks = [p for i, t in todo for p in parts_of(i, t, context.traffic)]
    waiting: dict[int, list] = {}
    for result in executor.map(run_part, context, tasks):
        trial = result[0].key
        waiting.setdefault(trial, []).append(result)
        if len(waiting[trial]) < len(context.traffic):
            continue
        trial, row, episodes = trial_result(context, trial, waiting.pop(trial))
        store.add(trial, trials[trial], row, episodes)
        bar.step()
        if on_trial is not None:
            on_trial(trial)
    return store.frame()
