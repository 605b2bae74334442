"""Benchmark b: a 1000-scenario sweep through ``simulation.sweep`` against the bare compiled loop.

The scenarios are the MRZV step of benchmark a (friction oscillator, 1 mm, 1 s at 10 kHz, metrics only)
on a grid of Coulomb friction F_c in [0, 3] m/s^2 (40 values) and gain k_mp in [0, 3] (25 values); every
k_mp up to 3 is stable at 10 kHz. Side by side in one run:

* the bare kernel: ``Loop.run`` of loops built beforehand (the compiled loop and its set-point shaper),
  samples/s on one core, timed like the sweeps (the mean over a batch of as many runs, best batch);
* the sweep on a local pool of 1 and of 2 worker processes, and on a Dask ``LocalCluster`` of 2 worker
  processes: samples/s, warm (each executor first runs a small sweep, so its workers have compiled the
  kernel; the start-up of a pool is reported apart), timed in turn with the kernel in each repeat (the
  best repeat of each), so that a change of the machine's load touches all: first the two local pools,
  then (the pools closed) the Dask cluster, whose idle processes would otherwise take CPU from the
  2-worker pool;
* the kernel's samples/s over the 1-worker sweep's (target <= 1.5) and the 2-worker speed-up (>= 1.9);
* ``run_scenario`` one by one, as before.

All executors' tables must be equal.
"""

from __future__ import annotations

import contextlib
import itertools
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

from benchmarks.common import Row, best_of
from benchmarks.versus_control import scenario
from simulation.loop import Loop, Measurement
from simulation.scenario import prepare, run_scenario
from simulation.sweep import DaskExecutor, Executor, LocalExecutor, SweepSpec, parse_spec, run_sweep

WORKERS = 2


def scenarios(n_coulomb: int, n_gain: int) -> list[dict[str, Any]]:
    """The sweep as scenario dicts: ``n_coulomb x n_gain`` scenarios, F_c and k_mp each over [0, 3]."""
    out = []
    for fc, k in itertools.product(np.linspace(0.0, 3.0, n_coulomb), np.linspace(0.0, 3.0, n_gain)):
        sc = scenario(1.0)
        sc["plant"]["params"]["coulomb"] = float(fc)
        sc["controller"]["params"]["k_mp"] = float(k)
        sc["include_traces"] = False
        out.append(sc)
    return out


def sweep_spec(n_coulomb: int, n_gain: int) -> SweepSpec:
    """The same sweep as a spec."""
    return parse_spec(
        {
            "base": scenario(1.0),
            "grid": {
                "plant.params.coulomb": {"linspace": [0.0, 3.0, n_coulomb]},
                "controller.params.k_mp": {"linspace": [0.0, 3.0, n_gain]},
            },
        }
    )


def kernel_seconds(batch: int, repeats: int) -> tuple[float, int]:
    """Time (s) per ``Loop.run`` over the benchmark's scenario, and its samples: the best of ``repeats``
    batches of ``batch`` runs, timed like a sweep (the mean over a batch; the loops are built outside
    the timer)."""
    prepared = prepare(scenario(1.0))
    s = prepared.scenario
    setpoints = np.full(round(s.duration * prepared.sample_rate), s.setpoint)

    def loop() -> Loop:
        return Loop(
            prepared.plant, prepared.design, prepared.sample_rate, s.initial_position, Measurement(), 10.0
        )

    loop().run(setpoints)  # compile
    best = float("inf")
    for _ in range(repeats):
        loops = [loop() for _ in range(batch)]
        start = time.perf_counter()
        for each in loops:
            each.run(setpoints)
        best = min(best, (time.perf_counter() - start) / batch)
    return best, len(setpoints)


def run(quick: bool) -> tuple[list[Row], dict[str, Any]]:
    """Run benchmark b; the table rows and the details for the JSON report."""
    grid = (10, 10) if quick else (40, 25)
    spec, warm = sweep_spec(*grid), sweep_spec(2, 2)
    n = spec.size
    repeats = 2 if quick else 3
    walls: dict[str, float] = {}
    tables: dict[str, Any] = {}
    starts: dict[str, float] = {}
    # the local pools first, without the Dask cluster: its idle scheduler, nannies and workers take about
    # a tenth of a core, which a 2-worker sweep on 2 cores loses and a 1-worker sweep does not
    groups: tuple[dict[str, Callable[[], Executor]], ...] = (
        {"local1": lambda: LocalExecutor(1), "local2": lambda: LocalExecutor(WORKERS)},
        {"dask2": lambda: DaskExecutor(workers=WORKERS)},
    )
    t_kernel, samples = float("inf"), 0
    for group in groups:
        with contextlib.ExitStack() as stack:
            executors: dict[str, Executor] = {}
            for name, make in group.items():
                start = time.perf_counter()
                executors[name] = stack.enter_context(make())
                run_sweep(warm, executors[name])
                starts[name] = time.perf_counter() - start
            # the kernel and the executors in turn, each repeat, so that a change of load touches them all
            for _ in range(repeats):
                one, samples = kernel_seconds(100 if quick else 1000, 1)
                t_kernel = min(t_kernel, one)
                for name, executor in executors.items():
                    wall, tables[name] = best_of(partial(run_sweep, spec, executor), 1)
                    walls[name] = min(walls.get(name, float("inf")), wall)
    kernel_rate = samples / t_kernel
    total = n * samples
    t_serial, serial = best_of(lambda: [run_scenario(s) for s in scenarios(*grid)], repeats)
    if not tables["local1"] == tables["local2"] == tables["dask2"]:
        raise RuntimeError("the executors' tables differ")
    by_metrics = [r["metrics"] for r in serial]
    if [{m: row[m] for m in spec.metrics} for row in tables["local1"]] != [
        {m: row[m] for m in spec.metrics} for row in by_metrics
    ]:
        raise RuntimeError("the sweep and run_scenario disagree")
    rate = {name: total / wall for name, wall in walls.items()}
    ratio = kernel_rate / rate["local1"]
    speedup = walls["local1"] / walls["local2"]
    rows = [
        Row("b", "bare kernel (Loop.run, 1 s at 10 kHz), 1 core", kernel_rate, "samples/s"),
        Row("b", f"{n} scenarios via sweep, 1 local worker", rate["local1"], "samples/s"),
        Row("b", f"{n} scenarios via sweep, {WORKERS} local workers", rate["local2"], "samples/s"),
        Row("b", f"{n} scenarios via sweep, dask {WORKERS} workers", rate["dask2"], "samples/s"),
        Row("b", "kernel samples/s over the 1-worker sweep's", ratio, "x", 1.5, "lower"),
        Row("b", f"speed-up of the sweep, {WORKERS} local workers over 1", speedup, "x", 1.9, "higher"),
        Row(
            "b",
            f"speed-up of the sweep, dask {WORKERS} workers over 1 local",
            walls["local1"] / walls["dask2"],
            "x",
        ),
        Row(
            "b",
            f"{n} scenarios via sweep, {WORKERS} local workers: wall time",
            walls["local2"],
            "s",
            2.0 * n / 1000,
            "lower",
        ),
        Row("b", f"{n} scenarios one by one (run_scenario): wall time", t_serial, "s"),
    ]
    details = {
        "scenarios": n,
        "samples_per_scenario": samples,
        "grid": {"coulomb": [0.0, 3.0, grid[0]], "k_mp": [0.0, 3.0, grid[1]]},
        "kernel_s": t_kernel,
        "kernel_samples_per_s": kernel_rate,
        "wall_s": walls,
        "samples_per_s": rate,
        "executor_start_s": starts,
        "kernel_over_sweep_1_worker": ratio,
        "speedup_2_over_1": speedup,
        "serial_s": t_serial,
        "per_scenario_serial_ms": 1e3 * t_serial / n,
        "stable": sum(1 for r in tables["local1"] if r["stable"]),
        "errors": sum(1 for r in tables["local1"] if r["error"]),
    }
    return rows, details
