"""Drive a sweep: its design, cut into chunks, run on an executor, the rows back in input order."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator

from simulation.catalog import resolve
from simulation.scenario import Scenario
from simulation.sweep.design import design
from simulation.sweep.engine import Row, plan_of
from simulation.sweep.executors import Executor, open_executor
from simulation.sweep.spec import SweepSpec

__all__ = ["CHUNK_SECONDS", "TAIL_SPLIT", "chunk_size", "chunk_spans", "iter_sweep", "run_sweep"]

CHUNK_SECONDS = 0.1
"""Least estimated duration of one chunk (one task), s: keeps the per-task overhead small."""
_ROW_SECONDS = 2e-4
_SUBSTEP_SECONDS = 5e-8
"""Cost of one row besides its kernel, and of one integration sub-step in the kernel, s: low estimates
(measured on the friction oscillator: about 0.3 ms and 75 ns), so chunks rather last longer."""
TAIL_SPLIT = 4
"""The last round (one chunk per worker) is cut into this many times as many chunks: the workers then
finish within about a quarter chunk of each other instead of one idling through up to a whole chunk."""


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


def chunk_spans(n: int, size: int, workers: int, tail_split: int = TAIL_SPLIT) -> list[tuple[int, int]]:
    """``[start, stop)`` of each chunk of ``n`` scenarios: equal chunks of at most ``size``, except (with
    several workers) the last ``workers x size`` scenarios, which go into ``tail_split`` times as many."""
    tail = min(n, workers * size) if workers > 1 and tail_split > 1 else 0
    head, tail_parts = n - tail, min(tail, workers * tail_split)
    head_parts = math.ceil(head / size)
    bounds = [round(i * head / head_parts) for i in range(head_parts + 1)] if head else [0]
    bounds += [head + round(i * tail / tail_parts) for i in range(1, tail_parts + 1)]
    return list(itertools.pairwise(bounds))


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
    total)`` is called after each chunk; ``chunk`` fixes the chunks' size (else :func:`chunk_size`, with
    the last round cut finer: :func:`chunk_spans`).
    """
    values = design(spec)
    if chunk is not None:
        spans = chunk_spans(len(values), chunk, executor.workers, tail_split=1)
    else:
        spans = chunk_spans(len(values), chunk_size(spec, len(values), executor.workers), executor.workers)
    chunks = [values[a:b] for a, b in spans]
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
