"""Drive a sweep: its design, cut into chunks, run on an executor, the rows back in input order."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

from simulation.catalog import resolve
from simulation.scenario import Scenario
from simulation.sweep.design import design
from simulation.sweep.engine import Row, plan_of
from simulation.sweep.executors import Executor, open_executor
from simulation.sweep.spec import SweepSpec

__all__ = ["CHUNK_SECONDS", "chunk_size", "iter_sweep", "run_sweep"]

CHUNK_SECONDS = 0.1
"""Least estimated duration of one chunk (one task), s: keeps the per-task overhead small."""
_ROW_SECONDS = 2e-4
_SUBSTEP_SECONDS = 5e-8
"""Cost of one row besides its kernel, and of one integration sub-step in the kernel, s: low estimates
(measured on the friction oscillator: about 0.3 ms and 75 ns), so chunks rather last longer."""


def chunk_size(spec: SweepSpec, n: int, workers: int) -> int:
    """Scenarios per chunk: at least ``CHUNK_SECONDS`` of estimated work each (from the base's samples
    and sub-steps), as many chunks as a multiple of ``workers`` (no worker idles through a last round)."""
    base = Scenario.model_validate(spec.base)
    plant, _ = resolve(base.plant, base.controller)
    rate = base.sample_rate or plant.default_sample_rate
    seconds = _ROW_SECONDS + base.duration * rate * plant.substeps(rate) * _SUBSTEP_SECONDS
    chunks = max(1, n // max(1, math.ceil(CHUNK_SECONDS / seconds)))
    rounds = math.ceil(chunks / workers)
    return max(1, math.ceil(n / (rounds * workers)))


def iter_sweep(
    spec: SweepSpec,
    executor: Executor,
    *,
    cancelled: Callable[[], bool] | None = None,
    progress: Callable[[int, int], None] | None = None,
    chunk: int | None = None,
) -> Iterator[Row]:
    """The rows of a validated sweep in input order, each as soon as all rows before it are done.

    ``cancelled()`` is checked after each chunk: once it is true, no further chunk starts and the rows
    computed so far follow (in input order, with gaps where chunks did not run). ``progress(done,
    total)`` is called after each chunk; ``chunk`` overrides :func:`chunk_size`.
    """
    values = design(spec)
    size = chunk or chunk_size(spec, len(values), executor.workers)
    chunks = [values[i : i + size] for i in range(0, len(values), size)]
    stop = cancelled or (lambda: False)
    finished: dict[int, list[Row]] = {}
    following, done = 0, 0
    for i, rows in executor.run(plan_of(spec), chunks, stop):
        finished[i] = rows
        done += len(rows)
        if progress is not None:
            progress(done, len(values))
        while following in finished:
            yield from finished.pop(following)
            following += 1
    for i in sorted(finished):
        yield from finished[i]


def run_sweep(
    spec: SweepSpec,
    executor: Executor | None = None,
    *,
    cancelled: Callable[[], bool] | None = None,
    progress: Callable[[int, int], None] | None = None,
    chunk: int | None = None,
) -> list[Row]:
    """All rows of a validated sweep (see :func:`iter_sweep`), on ``executor`` or on the spec's own
    (started and stopped here)."""
    if executor is not None:
        return list(iter_sweep(spec, executor, cancelled=cancelled, progress=progress, chunk=chunk))
    with open_executor(spec.executor, spec.scheduler, spec.workers) as own:
        return list(iter_sweep(spec, own, cancelled=cancelled, progress=progress, chunk=chunk))
