"""Where trials run: :class:`SerialExecutor` (default, in this process), :class:`ProcessExecutor` (a local
process pool) and :class:`RayExecutor` (Ray actors: a local Ray, or an existing cluster by ``address``).

Each has ``map(fn, context, tasks)``: it sends ``context`` once to every worker and yields ``fn(context,
task)`` for each task as the tasks finish (in any order; the store sorts them). A trial's result
depends only on its task and the context, so every executor gives the same results. Each worker runs
one thread for BLAS, OpenMP and torch (:func:`pin_threads`): with as many workers as cores, a
library's own threads would only contend with the other workers. A worker pays its one-time costs
(imports, compiled kernels) when it starts (:func:`warm_up`), not in its first task.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

from safeopt.errors import ModelError

__all__ = ["SerialExecutor", "ProcessExecutor", "RayExecutor", "TrialWorker", "make_executor", "pin_threads",
           "start_local_ray", "warm_up", "EXECUTORS", "THREAD_VARS"]

EXECUTORS = ("serial", "process", "ray")


class SerialExecutor:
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


def pin_threads() -> None:
    """One thread per worker for BLAS/OpenMP (threadpoolctl, for libraries already loaded, and the
    environment, for those loaded later) and torch: a worker is one CPU's share, and a trial's
    products are small (n x 64), so more threads only contend with the other workers for the cores."""
    global _LIMITS
    import os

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


def _init(context) -> None:
    global _CONTEXT
    pin_threads()
    warm_up(context)
    _CONTEXT = context


def _call(fn, task):
    return fn(_CONTEXT, task)


class ProcessExecutor:
    """A local pool of ``workers`` processes, one thread each; the context is sent to each once (with
    the fork start method, the default on Linux, it is inherited, not copied)."""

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
    """A Ray actor's state: the context, fetched from the object store and unpickled once per worker
    process (not once per task), and one thread for the numerical libraries."""

    def __init__(self, context) -> None:
        pin_threads()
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


class RayExecutor:
    """Trials on Ray: ``workers`` actors (default: the cluster's CPUs), one CPU each, that hold the
    context (put once into the object store) and run one trial after the other. ``address`` None: a
    local Ray with ``workers`` CPUs (started here, shut down after); else the address of an existing
    cluster (``ray://host:10001`` or ``auto``), whose nodes must have safeopt installed."""

    def __init__(self, workers: int | None = None, address: str | None = None) -> None:
        try:
            import ray  # noqa: F401
        except ImportError as exc:
            raise ModelError("--executor ray needs Ray: pip install 'safeopt-il[ray]' (or -e '.[ray]' in a "
                             "checkout)") from exc
        self.workers, self.address = workers, address

    def _start(self) -> bool:
        import ray

        if ray.is_initialized():
            return False
        if self.address is None:
            start_local_ray(self.workers)
        else:
            ray.init(address=self.address, log_to_driver=False)
        return True

    def map(self, fn, context, tasks) -> Iterator:
        import ray

        queue = list(tasks)
        if not queue:
            return
        started = self._start()
        actors, running = [], {}
        try:
            n = self.workers or max(int(ray.cluster_resources().get("CPU", 1)), 1)
            ctx, fn_ref = ray.put(context), ray.put(fn)
            actors = [ray.remote(num_cpus=1)(TrialWorker).remote(ctx) for _ in range(min(n, len(queue)))]
            for actor in actors:
                running[actor.run.remote(fn_ref, queue.pop(0))] = actor
            while running:
                (ready,), _ = ray.wait(list(running), num_returns=1)
                actor = running.pop(ready)
                result = ray.get(ready)
                if queue:  # the next trial starts before this one is stored
                    running[actor.run.remote(fn_ref, queue.pop(0))] = actor
                yield result
        finally:
            for actor in actors:  # after an error or Ctrl-C too: the trials not finished are dropped
                ray.kill(actor)
            if started:
                ray.shutdown()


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
