"""Offline sweeps as jobs of the service: validate, run on the spec's executor, store the rows as they come.

A sweep (:mod:`simulation.sweep`) is validated up front (a bad spec is refused naming its field), stored
as 'running' and run in a thread of its own. Its rows are stored in input order, a batch at least every
``SAVE_INTERVAL`` s, so a crash of the service keeps every row stored before it (the sweep is then
'interrupted' at the next start). It ends ``completed``; ``cancelled`` (the rows computed so far are
kept); ``failed`` (the executor failed: a Dask scheduler out of reach, a local pool that kept breaking).

One sweep runs at a time: the service's cores also run its rigs' real-time loops, so the local pool's
workers run ``WORKER_NICE`` steps below the service's priority, and a second sweep is refused (409
naming ``sweep``) until the first ends. The local pool is kept from sweep to sweep (of as many workers),
so its workers compile the loop kernel once in the service's life, not once per sweep.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from typing import Any

from backend.records.store import Store
from backend.rigs.commands import CommandError
from simulation.catalog import ScenarioError
from simulation.sweep import Executor, LocalExecutor, Row, SweepSpec, iter_sweep, open_executor, parse_spec

log = logging.getLogger(__name__)

SAVE_INTERVAL = 0.5
"""s between stores of a running sweep's new rows."""
WORKER_NICE = 10
"""How far below the service's priority the local pool's workers run."""
SERVICE_MAX_SCENARIOS = 1_000_000
"""Largest sweep the service runs (its design is held in the service's memory, beside the rigs'
loops); the CLI and the library take up to ``simulation.sweep.MAX_SCENARIOS``."""


class SweepJob:
    """One sweep in its own thread (see the module docstring)."""

    def __init__(self, store: Store, spec: SweepSpec, sweep_id: int, executor: Executor | None) -> None:
        self.store, self.spec, self.id = store, spec, sweep_id
        self.executor = executor
        """The service's local pool, or None: the job opens (and closes) the spec's Dask executor."""
        self.total = spec.size
        self.computed = 0
        """Rows computed so far (stored ones and those waiting for the next store)."""
        self._cancel = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"sweep-{sweep_id}", daemon=True)

    def start(self) -> None:
        """Run the sweep in the background."""
        self._thread.start()

    def cancel(self) -> None:
        """Stop after the chunks that are running; their rows are kept."""
        self._cancel.set()

    def join(self, timeout: float | None = None) -> None:
        """Wait for the sweep to end."""
        self._thread.join(timeout)

    @property
    def running(self) -> bool:
        """Whether the sweep's thread still runs."""
        return self._thread.is_alive()

    def _progress(self, done: int, total: int) -> None:
        self.computed = done

    def _run(self) -> None:
        status, message = "completed", None
        stored, batch, saved_at = 0, list[Row](), time.monotonic()
        spec = self.spec
        try:
            with contextlib.ExitStack() as stack:
                executor = self.executor or stack.enter_context(
                    open_executor(spec.executor, spec.scheduler, spec.workers)
                )
                for row in iter_sweep(spec, executor, cancelled=self._cancel.is_set, progress=self._progress):
                    batch.append(row)
                    if time.monotonic() - saved_at >= SAVE_INTERVAL:
                        self.store.add_sweep_rows(self.id, stored, batch)
                        stored, batch, saved_at = stored + len(batch), [], time.monotonic()
            computed = stored + len(batch)
            if self._cancel.is_set() and computed < self.total:
                status, message = "cancelled", f"cancelled after {computed} of {self.total} scenarios"
        except Exception as e:  # the executor, not a scenario (those give error rows): the sweep fails
            log.exception("sweep %d failed", self.id)
            status, message = "failed", f"{type(e).__name__}: {e}"
        finally:
            if batch:
                self.store.add_sweep_rows(self.id, stored, batch)
            self.store.finish_sweep(self.id, status, message)


class SweepManager:
    """The service's sweeps: at most one running (see the module docstring)."""

    def __init__(self, store: Store, scheduler: str | None = None) -> None:
        self.store = store
        self.scheduler = scheduler
        """The Dask scheduler of sweeps on the dask executor whose spec names none (None: a LocalCluster)."""
        self._jobs: dict[int, SweepJob] = {}
        self._pool: LocalExecutor | None = None
        self._lock = threading.Lock()

    def start(self, data: Any, who: str) -> int:
        """Validate and start a sweep; its id. ScenarioError names a bad spec field; CommandError
        ``sweep`` (conflict) while another sweep runs."""
        spec = parse_spec(data)
        if spec.size > SERVICE_MAX_SCENARIOS:
            field = "random.n" if spec.random is not None and not spec.grid else "grid"
            raise ScenarioError(
                field,
                f"{spec.size} scenarios exceed the service's {SERVICE_MAX_SCENARIOS}: use stagelab sweep",
            )
        with self._lock:
            running = [job.id for job in self._jobs.values() if job.running]
            if running:
                busy = f"sweep {running[0]} is running: cancel it or wait"
                raise CommandError("sweep", busy, kind="conflict", details={"sweep": running[0]})
            executor: Executor | None = None
            if spec.executor == "dask":
                spec = spec.model_copy(update={"scheduler": spec.scheduler or self.scheduler})
            else:
                executor = self._local(spec.workers)
            row = self.store.create_sweep(who, spec.model_dump(mode="json"), spec.size)
            job = self._jobs[row.id] = SweepJob(self.store, spec, row.id, executor)
            job.start()
        return row.id

    def _local(self, workers: int | None) -> LocalExecutor:
        """The service's local pool of ``workers`` processes (a new one when the count changes)."""
        wanted = LocalExecutor(workers, WORKER_NICE)  # starts no process until its first sweep
        if self._pool is None or self._pool.workers != wanted.workers:
            if self._pool is not None:
                self._pool.close()
            self._pool = wanted
        return self._pool

    def job(self, sweep_id: int) -> SweepJob | None:
        """The sweep's job while it runs (None once it ended)."""
        job = self._jobs.get(sweep_id)
        return job if job is not None and job.running else None

    def stop(self) -> None:
        """Cancel every running sweep, wait for it and stop the local pool (the service stops)."""
        for job in list(self._jobs.values()):
            job.cancel()
        for job in list(self._jobs.values()):
            job.join(30.0)
        if self._pool is not None:
            self._pool.close()
