"""Where the chunks of a sweep run: a process pool on this machine, or a Dask cluster.

Both run :func:`~simulation.sweep.engine.run_chunk` on long-lived worker processes (each compiles the
loop kernel once) and yield ``(chunk index, rows)`` as chunks complete; the caller restores the order.
Both check ``cancelled()`` between chunks: chunks not started are dropped, the rows computed are kept.
A worker process that dies loses nothing: Dask reschedules its tasks on the others (its nanny restarts
it), the local executor resubmits the unfinished chunks to a fresh pool.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

import psutil

from simulation.sweep.engine import Plan, Row, run_chunk
from simulation.sweep.spec import Value

__all__ = ["DaskExecutor", "Executor", "LocalExecutor", "open_executor"]

Chunk = Sequence[Sequence[Value]]
MAX_POOL_RESTARTS = 3
"""A sweep gives up (BrokenProcessPool) after its local pool broke this many times in a row."""
PARENT_POLL = 0.5
"""s between a local worker's checks that the process whose pool it serves is still alive."""


class Executor(Protocol):
    """Runs the chunks of a plan; usable for several sweeps between ``__enter__`` and ``__exit__``."""

    workers: int

    def __enter__(self) -> Executor: ...

    def __exit__(self, *exc: object) -> None: ...

    def run(
        self, plan: Plan, chunks: Sequence[Chunk], cancelled: Callable[[], bool]
    ) -> Iterator[tuple[int, list[Row]]]: ...


def _one_blas_thread() -> None:
    """Worker processes started from here on use one OpenBLAS thread, unless the environment says
    otherwise: with more, the tiny ``expm`` of each scenario's ``Loop`` waits for busy cores and takes
    milliseconds (benchmarks/blas_probe.py)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _start_worker(nice: int, owner: int) -> None:
    """A worker ignores Ctrl-C (SIGINT reaches the whole process group: the parent decides, cancel), runs
    ``nice`` steps below its parent's priority and ends when process ``owner`` (the pool's) has died."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if nice:
        os.nice(nice)
    threading.Thread(target=_end_with, args=(psutil.Process(owner),), name="owner-watch", daemon=True).start()


def _end_with(owner: psutil.Process) -> None:
    """Exit this process once ``owner`` has died (killed: no shutdown reached the pool). A worker's parent
    is the forkserver, which itself lives as long as any worker does, so the owner is watched directly."""
    while True:
        time.sleep(PARENT_POLL)
        try:
            alive = owner.is_running() and owner.status() != psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            alive = False
        if not alive:
            os._exit(1)


class LocalExecutor:
    """A pool of ``workers`` processes (default: all cores), started from a forkserver (no fork of a
    process with threads), kept for every sweep run until ``close``; ``nice`` lowers their priority (a
    service's sweeps leave its real-time loops the cores they need)."""

    def __init__(self, workers: int | None = None, nice: int = 0) -> None:
        _one_blas_thread()
        self.workers = workers or os.cpu_count() or 1
        self.nice = nice
        self._pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the worker processes."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _fresh_pool(self) -> ProcessPoolExecutor:
        self.close()
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(["simulation.sweep.engine"])
        self._pool = ProcessPoolExecutor(
            self.workers, mp_context=context, initializer=_start_worker, initargs=(self.nice, os.getpid())
        )
        return self._pool

    def run(
        self, plan: Plan, chunks: Sequence[Chunk], cancelled: Callable[[], bool]
    ) -> Iterator[tuple[int, list[Row]]]:
        """Yield ``(index, rows)`` of every chunk as it completes (all of them unless cancelled)."""
        pending = set(range(len(chunks)))
        restarts = 0
        while pending:
            pool = self._pool or self._fresh_pool()
            futures: dict[Future[list[Row]], int] = {
                pool.submit(run_chunk, plan, chunks[i]): i for i in sorted(pending)
            }
            try:
                running = set(futures)
                while running:
                    finished, running = wait(running, return_when=FIRST_COMPLETED)
                    for future in finished:
                        rows = future.result()
                        pending.discard(futures[future])
                        yield futures[future], rows
                    if cancelled():
                        for future in running:
                            future.cancel()
                        for future in wait(running).done:
                            if not future.cancelled() and future.exception() is None:
                                yield futures[future], future.result()
                        return
                restarts = 0
            except BrokenProcessPool:
                restarts += 1
                if restarts > MAX_POOL_RESTARTS:
                    raise
                for future, i in futures.items():
                    if i in pending and future.done() and future.exception() is None:
                        pending.discard(i)
                        yield i, future.result()
                self._fresh_pool()


class DaskExecutor:
    """A ``distributed.Client`` on the scheduler at ``scheduler``, or on a ``LocalCluster`` of
    ``workers`` single-threaded worker processes (default: all cores) that it starts and stops."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None) -> None:
        import dask
        import distributed

        dd: Any = distributed  # untyped
        self._cluster: Any = None
        if scheduler is None:
            _one_blas_thread()
            # the nannies' MALLOC_TRIM_THRESHOLD_ (returning freed memory to the system at once) made
            # a chunk about 35 % slower here: each scenario allocates and frees its sample arrays; the
            # workers' statistical profiler samples the task's stack every 10 ms, holding the GIL
            settings = {
                "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                "distributed.worker.profile.enabled": False,
            }
            with dask.config.set(settings):
                self._cluster = dd.LocalCluster(
                    n_workers=workers or os.cpu_count() or 1,
                    threads_per_worker=1,
                    processes=True,
                    # the scheduler always serves HTTP (/health, /metrics): on a free loopback port, never
                    # the dashboard's 8787, which another cluster (or a notebook's) may hold
                    dashboard_address="127.0.0.1:0",
                )
            self.client: Any = dd.Client(self._cluster)
        else:
            self.client = dd.Client(scheduler)
        self.workers = workers or max(1, len(self.client.scheduler_info()["workers"]))

    def __enter__(self) -> DaskExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the client, and the cluster if this executor started it."""
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()

    def run(
        self, plan: Plan, chunks: Sequence[Chunk], cancelled: Callable[[], bool]
    ) -> Iterator[tuple[int, list[Row]]]:
        """Yield ``(index, rows)`` of every chunk as it completes (all of them unless cancelled)."""
        import distributed

        as_completed: Any = distributed.as_completed
        futures = [self.client.submit(run_chunk, plan, chunk, pure=False) for chunk in chunks]
        index = {f.key: i for i, f in enumerate(futures)}
        remaining = set(index)
        try:
            for future in as_completed(futures):
                remaining.discard(future.key)
                yield index[future.key], future.result()
                future.release()
                if cancelled():
                    return
        finally:
            self.client.cancel([f for f in futures if f.key in remaining])


def open_executor(
    kind: str, scheduler: str | None = None, workers: int | None = None, nice: int = 0
) -> Executor:
    """The executor ``kind`` (``"local"`` or ``"dask"``); ``scheduler`` only for Dask, ``nice`` (the
    workers' priority below this process's) only for the local pool."""
    if kind == "dask":
        return DaskExecutor(scheduler, workers)
    return LocalExecutor(workers, nice)
