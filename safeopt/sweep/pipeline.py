"""What a sweep runs before its trials, arranged so that the workers share it: the BC networks (the
selection's and the held-out report's seeds) trained as tasks on the executor while the driver builds
the shared worlds.

``safeopt sweep`` starts its executor first (Ray's actors start while the driver reads the data), then
:func:`start_up`: every BC network the sweep needs and the store does not hold yet is one task
(:func:`train_task`, one thread, ``BCConfig.threads``); with more than one worker they run on the
workers, and on Ray a thread of the driver builds the tracks and worlds meanwhile (numpy, no torch),
so that the two cores do the trainings and the worlds side by side instead of one after the other (a
process pool forks this process, which must not happen beside another thread: there the worlds
follow the trainings). A network is the
same wherever it is trained (one torch thread, the config's seed; a test compares them), and each
is saved in the store as it arrives, so a resumed sweep trains none again.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

__all__ = ["BCJobs", "train_task", "start_up"]


@dataclass(frozen=True, eq=False)
class BCJobs:
    """The context of the BC tasks: the merges and what :class:`~safeopt.merge.bc.BCConfig` takes from the
    sweep's config (``epochs``, the split's ``fractions``)."""

    merges: tuple
    epochs: int
    fractions: tuple

    def warm_up(self) -> None:
        import torch  # noqa: F401 - a worker's torch import, before its first training


def train_task(jobs: BCJobs, seed: int):
    """``(seed, BCResult)``: BC trained on ``jobs.merges`` with ``seed``."""
    from safeopt.merge.bc import BCConfig, train_bc

    return seed, train_bc(jobs.merges, BCConfig(epochs=jobs.epochs, seed=seed, fractions=tuple(jobs.fractions)))


def _missing(store_path: Path, config, seeds: Sequence[int]) -> list[int]:
    from safeopt.merge.bc import CONFIG_FILE
    from safeopt.sweep.heldout import bc_folder

    return [s for s in dict.fromkeys(int(s) for s in seeds)
            if not (bc_folder(store_path, config, s) / CONFIG_FILE).is_file()]


def start_up(config, merges: Sequence, split, store_path: Path, seeds: Sequence[int], executor, *,
             checksums: dict | None = None, log=print):
    """``(context, policies)``: the shared :class:`~safeopt.sweep.trial.TrialContext` (its policy: BC with
    ``config.seed``) and seed -> BC policy for ``config.seed`` and every seed of ``seeds``. The networks
    the store does not hold are trained on ``executor`` (saved in the store as each arrives); with more
    than one worker that is not forked from here (Ray), the worlds are built meanwhile in a thread."""
    from concurrent.futures import ThreadPoolExecutor

    from safeopt.merge.bc import save_bc
    from safeopt.sweep.heldout import bc_folder, bc_policies
    from safeopt.sweep.trial import make_context

    merges = tuple(merges)
    todo = _missing(store_path, config, [config.seed, *seeds])
    if todo:
        log(f"training BC, seed(s) {', '.join(map(str, todo))} ({config.epochs} epochs), "
            f"{type(executor).__name__} with {getattr(executor, 'workers', None) or 'all'} worker(s)")
    jobs = BCJobs(merges=merges, epochs=config.epochs, fractions=tuple(config.fractions))
    workers = getattr(executor, "workers", 1)
    # None: all of a cluster's CPUs; a pool that forks this process gets no thread beside its start
    parallel = bool(todo) and (workers is None or workers > 1) and not getattr(executor, "forks", False)
    with ThreadPoolExecutor(max_workers=1) as thread:
        worlds = thread.submit(make_context, config, merges, None, split) if parallel else None
        for seed, bc in executor.map(train_task, jobs, todo):
            save_bc(bc, bc_folder(store_path, config, seed), data_checksums=checksums)
        context = worlds.result() if parallel else make_context(config, merges, None, split)
    policies = bc_policies(merges, store_path, config, [config.seed, *seeds], checksums=checksums, log=log)
    return replace(context, policy=policies[config.seed]), policies
