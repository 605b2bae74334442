"""Where a 2-worker sweep loses against 1 (benchmark b's grid, side by side in one run).

``python -m benchmarks.sweep_probe [repeats]`` prints, per repeat and in turn:

* the machine's own ceiling: the bare kernel (benchmark b's ``kernel_seconds``) in one worker process,
  then in two at once (the 2-over-1 that two busy cores give to code that shares nothing);
* the sweep on 1 local worker, and on 2 with equal chunks (the chunk size alone, as before the last
  round was cut finer) and with the driver's chunks: wall time and the idle tail (from the last chunk's
  completion back to the one before: how long one worker had nothing left while the other finished);

and then the CPU that an idle Dask ``LocalCluster`` of 2 workers burns (its scheduler and nannies run in
this process, its workers in two processes), over 5 s.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import psutil

from benchmarks.sweep import kernel_seconds, sweep_spec
from simulation.sweep import DaskExecutor, LocalExecutor, SweepSpec, run_sweep
from simulation.sweep.driver import chunk_size


def _kernel(batch: int) -> float:
    """Mean s per bare ``Loop.run`` over ``batch`` runs (in a worker process)."""
    return kernel_seconds(batch, 1)[0]


def _timed(spec: SweepSpec, pool: LocalExecutor, chunk: int | None) -> tuple[float, float]:
    """Wall time (s) of the sweep and its idle tail (s between its last two chunk completions)."""
    done: list[float] = []
    start = time.perf_counter()
    run_sweep(spec, pool, chunk=chunk, progress=lambda *_: done.append(time.perf_counter()))
    return done[-1] - start, done[-1] - done[-2]


def _cpu(processes: list[psutil.Process]) -> float:
    total = 0.0
    for p in processes:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return total


def main(repeats: int) -> None:
    spec, warm = sweep_spec(40, 25), sweep_spec(2, 2)
    with LocalExecutor(1) as one, LocalExecutor(2) as two:  # OPENBLAS_NUM_THREADS=1 for the kernels' too
        context = multiprocessing.get_context("forkserver")
        with ProcessPoolExecutor(2, mp_context=context) as kernels:
            list(kernels.map(_kernel, [10, 10]))
            for pool in (one, two):
                run_sweep(warm, pool)
            equal = chunk_size(spec, spec.size, 2)
            for r in range(repeats):
                alone = kernels.submit(_kernel, 300).result()
                both = max(kernels.map(_kernel, [300, 300]))
                w1, _ = _timed(spec, one, None)
                w_equal, idle_equal = _timed(spec, two, equal)
                w2, idle = _timed(spec, two, None)
                print(
                    f"repeat {r} (load {os.getloadavg()[0]:.1f}): kernel ceiling {2 * alone / both:.2f}x; "
                    f"1 worker {w1:.3f} s; 2 workers, equal chunks of {equal}: {w_equal:.3f} s "
                    f"({w1 / w_equal:.2f}x, idle tail {idle_equal:.3f} s); 2 workers, the driver's chunks: "
                    f"{w2:.3f} s ({w1 / w2:.2f}x, idle tail {idle:.3f} s)",
                    flush=True,
                )
    me = psutil.Process()
    with DaskExecutor(workers=2) as dask:
        run_sweep(warm, dask)
        time.sleep(1.0)
        processes = [me, *me.children(recursive=True)]
        c0, t0 = _cpu(processes), time.perf_counter()
        time.sleep(5.0)
        busy = (_cpu(processes) - c0) / (time.perf_counter() - t0)
    print(f"an idle Dask LocalCluster of 2 workers (with this process): {100 * busy:.1f} % of a core")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
