"""Where trials run: :class:`SerialExecutor` (default, in this process), :class:`ProcessExecutor` (a local
process pool) and :class:`RayExecutor` (Ray actors: a local Ray, or an existing cluster by ``address``).

Each has ``map(fn, context, tasks)``: it sends ``context`` once to every worker and yields ``fn(context,
task)`` for each task as the tasks finish (in any order; the store sorts them). A trial's result
depends only on its task and the context, so every executor gives the same results. Each worker runs
one thread for BLAS, OpenMP and torch (:func:`pin_threads`): with as many workers as cores, a
library's own threads would only contend with the other workers. A worker pays its one-time costs
(imports, compiled kernels) when it starts (:func:`warm_up`), not in its first task.

An executor can be started before its first ``map`` (``start()``, or ``with executor:``) and then serves
several maps until ``close()``: ``safeopt sweep`` starts Ray's actors first, so that their start (the
interpreter, imports) runs while the driver reads the data and trains BC, and runs the held-out report
on the same actors as the trials. Without ``start()`` a ``map`` starts the executor and closes it after.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

from safeopt.errors import ModelError

__all__ = ["SerialExecutor", "ProcessExecutor", "RayExecutor", "TrialWorker", "make_executor", "pin_threads",
           "preload", "start_local_ray", "warm_up", "EXECUTORS", "THREAD_VARS"]

EXECUTORS = ("serial", "process", "ray")


class _Lifecycle:
    """``start()`` / ``close()`` (both idempotent) and ``with executor:``; neither does anything here."""

    def start(self):
        return self

    def close(self) -> None:
        return None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


class SerialExecutor(_Lifecycle):
    """One trial after the other, in this process."""

    workers = 1

    def map(self, fn, context, tasks) -> Iterator:
        for task in tasks:
            yield fn(context, task)


#: Environment variables that cap the threads of the numerical libraries (set in every worker).
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
               "NUMBA_NUM_THREADS")

_CONTEXT = None
_LIMITS = None


def pin_threads(cpu: int | None = None) -> None:
    """One thread per worker for BLAS/OpenMP (threadpoolctl, for libraries already loaded, and the
    environment, for those loaded later) and torch: a worker is one CPU's share, and a trial's
    products are small (n x 64), so more threads only contend with the other workers for the cores.
    ``cpu``: also bind this process to that CPU (modulo the CPUs it may use; Linux only, else ignored)."""
    global _LIMITS
    import os

    if cpu is not None and hasattr(os, "sched_setaffinity"):
        allowed = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {allowed[cpu % len(allowed)]})
    for name in THREAD_VARS:
        os.environ[name] = "1"
    from threadpoolctl import threadpool_limits

    _LIMITS = threadpool_limits(limits=1)  # kept: the limit holds for the worker's life
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def warm_up(context) -> None:
    """The context's own ``warm_up()`` where it has one (a worker's one-time imports and compiled kernels,
    paid at its start rather than in its first task)."""
    warm = getattr(context, "warm_up", None)
    if callable(warm):
        warm()


def preload() -> None:
    """Import what every trial uses (the simulator, the filters, the metrics, pandas), so that a worker
    started before its context pays the imports while it waits, not when the context arrives."""
    import pandas  # noqa: F401

    import safeopt.merge.filters.registry  # noqa: F401
    import safeopt.merge.metrics  # noqa: F401
    import safeopt.merge.sim  # noqa: F401
    import safeopt.sweep.space  # noqa: F401


def _init(context) -> None:
    global _CONTEXT
    pin_threads()
    warm_up(context)
    _CONTEXT = context


def _call(fn, task):
    return fn(_CONTEXT, task)


class ProcessExecutor(_Lifecycle):
    """A local pool of ``workers`` processes, one thread each, per ``map``; the context is sent to each
    once (with the fork start method, the default on Linux, it is inherited, not copied, and so are the
    parent's imports: a forked worker starts in milliseconds, so the pool is not kept between maps).
    ``forks``: its workers are forked from this process, so no other thread may run while a map starts
    (a lock held by that thread would be held forever in the child)."""

    forks = True

    def __init__(self, workers: int) -> None:
        self.workers = workers

    def map(self, fn, context, tasks) -> Iterator:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        tasks = list(tasks)
        if not tasks:
            return
        pool = ProcessPoolExecutor(max_workers=min(self.workers, len(tasks)), initializer=_init,
                                   initargs=(context,))
        try:
            futures = [pool.submit(_call, fn, t) for t in tasks]
            for fut in as_completed(futures):
                yield fut.result()
        finally:  # after an error or Ctrl-C: drop the trials not started yet
            pool.shutdown(wait=True, cancel_futures=True)


class TrialWorker:
    """A Ray actor's state: one thread for the numerical libraries (``cpu``: bound to that CPU too), the
    imports every trial needs (paid at the actor's start, :func:`preload`) and the context, fetched from
    the object store and unpickled once per worker process and map (not once per task)."""

    def __init__(self, cpu: int | None = None) -> None:
        pin_threads(cpu)
        preload()
        self.context = None

    def load(self, context) -> None:
        warm_up(context)
        self.context = context

    def run(self, fn, task):
        return fn(self.context, task)


def start_local_ray(cpus: int | None = None) -> None:
    """Start a local Ray with ``cpus`` CPUs (default: all) whose workers import this safeopt and run one
    thread each. A :class:`RayExecutor` without ``address`` calls it (and shuts Ray down after its trials)
    unless Ray is already running; the benchmark calls it once for both of its sides."""
    import ray

    root = str(Path(__file__).resolve().parents[2])  # so that local workers import this safeopt
    env = {"PYTHONPATH": root, **{name: "1" for name in THREAD_VARS}}
    ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": env})


class RayExecutor(_Lifecycle):
    """Trials on Ray: ``workers`` actors (default: the cluster's CPUs), one CPU each, that hold the
    context (put once per map into the object store) and run one task after the other, the next sent as
    one finishes. ``address`` None: a local Ray with ``workers`` CPUs (started here, shut down on
    ``close``); else the address of an existing cluster (``ray://host:10001`` or ``auto``), whose nodes
    must have safeopt installed. ``pin_cpus``: bind actor i to CPU i (a local Ray on an otherwise idle
    machine; off by default, as a bound worker cannot move off a core that another job is using)."""

    def __init__(self, workers: int | None = None, address: str | None = None, *, pin_cpus: bool = False) -> None:
        try:
            import ray  # noqa: F401
        except ImportError as exc:
            raise ModelError("--executor ray needs Ray: pip install 'safeopt-il[ray]' (or -e '.[ray]' in a "
                             "checkout)") from exc
        self.workers, self.address, self.pin_cpus = workers, address, pin_cpus
        self._actors, self._started_ray, self._loaded = [], False, None

    def start(self):
        """Start Ray (unless it is running) and the actors; returns at once, while the actors start."""
        import ray

        if self._actors:
            return self
        if not ray.is_initialized():
            if self.address is None:
                start_local_ray(self.workers)
            else:
                ray.init(address=self.address, log_to_driver=False)
            self._started_ray = True
        n = self.workers or max(int(ray.cluster_resources().get("CPU", 1)), 1)
        worker = ray.remote(num_cpus=1)(TrialWorker)
        self._actors = [worker.remote(i if self.pin_cpus else None) for i in range(n)]
        return self

    def close(self) -> None:
        """Stop the actors (the tasks not finished are dropped) and the Ray this executor started."""
        import ray

        for actor in self._actors:
            ray.kill(actor)
        self._actors, self._loaded = [], None
        if self._started_ray:
            ray.shutdown()
            self._started_ray = False

    def _load(self, context) -> None:
        import ray

        if self._loaded is not context:  # the same context object: the actors hold it already
            ref = ray.put(context)
            ray.get([a.load.remote(ref) for a in self._actors])
            self._loaded = context

    def map(self, fn, context, tasks) -> Iterator:
        import ray

        queue = list(tasks)
        if not queue:
            return
        auto = not self._actors
        self.start()
        try:
            self._load(context)
            fn_ref, running = ray.put(fn), {}
            for actor in self._actors[: len(queue)]:
                running[actor.run.remote(fn_ref, queue.pop(0))] = actor
            while running:
                (ready,), _ = ray.wait(list(running), num_returns=1)
                actor = running.pop(ready)
                result = ray.get(ready)
                if queue:  # the next task starts before this one is stored
                    running[actor.run.remote(fn_ref, queue.pop(0))] = actor
                yield result
        except BaseException:  # an error or Ctrl-C: the tasks not finished are dropped with the actors
            self.close()
            raise
        finally:
            if auto:
                self.close()


def make_executor(name: str, *, workers: int | None = None, address: str | None = None):
    """The executor called ``name`` (:data:`EXECUTORS`)."""
    if address is not None and name != "ray":
        raise ModelError("--address is the address of a Ray cluster; use it with --executor ray")
    if name == "serial":
        return SerialExecutor()
    if name == "process":
        import os

        return ProcessExecutor(workers or os.cpu_count() or 1)
    if name == "ray":
        return RayExecutor(workers, address)
    raise ModelError(f"unknown executor {name!r}; choose one of {', '.join(EXECUTORS)}")
