"""``python -m benchmarks [--quick] [--out PATH]``: run the benchmarks, print the table, write the JSON.

See ``benchmarks/README.md``.
"""

from __future__ import annotations

import os

# Before numpy is imported: one OpenBLAS thread. The benchmarks use the cores themselves (the sweep's
# workers), and scipy's bundled OpenBLAS turns the tiny expm in Loop() into milliseconds when it may
# use threads (see benchmarks/blas_probe.py, which measures that case in a child process).
_PINNED = "OPENBLAS_NUM_THREADS" not in os.environ
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from benchmarks.common import Row, environment, format_table  # noqa: E402


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def warm_up() -> dict[str, float]:
    """Compile the loop kernels that the benchmarks use (first use costs about 2 s per plant)."""
    from benchmarks import rig, versus_control
    from simulation.scenario import run_scenario

    out = {}
    short = versus_control.scenario(0.01)
    piezo = {
        "plant": {"model": "piezo_cruciform"},
        "controller": rig.CONTROLLER,
        "setpoint": rig.STEP,
        "duration": 0.01,
        "sample_rate": rig.RATE,
        "sensor": {"bandwidth": 1000.0, "noise_std": 0.5e-9, "resolution": 1e-9},
    }
    for name, sc in (("friction_oscillator", short), ("piezo_cruciform", piezo)):
        start = time.perf_counter()
        run_scenario(sc)
        out[name] = time.perf_counter() - start
    return out


def blas_probe() -> tuple[list[Row], dict[str, Any]]:
    """A 200-scenario sweep with one OpenBLAS thread (here) and with the default (a child process)."""
    from benchmarks.blas_probe import sweep_cost

    pinned = sweep_cost()
    env = dict(os.environ)
    env.pop("OPENBLAS_NUM_THREADS", None)
    child = subprocess.run(
        [sys.executable, "-m", "benchmarks.blas_probe"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=Path(__file__).resolve().parent.parent,
    )
    default = json.loads(child.stdout.strip().splitlines()[-1])
    n = pinned["scenarios"]
    rows = [
        Row("-", f"{n}-scenario run_batch, OpenBLAS 1 thread: wall time", pinned["batch_s"], "s"),
        Row("-", f"{n}-scenario run_batch, OpenBLAS default threads: wall time", default["batch_s"], "s"),
    ]
    return rows, {"pinned": pinned, "default": default}


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m benchmarks``."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="smaller sizes, a smoke test (about 30 s)")
    parser.add_argument("--out", default="reports/benchmarks.json", help="JSON report path")
    parser.add_argument("--strict", action="store_true", help="exit with status 1 if a target is missed")
    args = parser.parse_args(argv)

    from benchmarks import arrays, rig, sweep, versus_control

    report: dict[str, Any] = {"quick": args.quick, "environment": environment()}
    report["environment"]["openblas_pinned_by_benchmarks"] = _PINNED
    _log("warming up (numba compiles the loop kernels) ...")
    report["warm_up_s"] = warm_up()
    rows: list[Row] = []
    for key, title, module in (
        ("a", "stagelab vs python-control", versus_control),
        ("b", "sweep: kernel vs local and dask executors", sweep),
        ("c", "piezo rig in real time", rig),
        ("g", "simulate: arrays in process vs the bare loop and python-control", arrays),
    ):
        _log(f"{key}. {title} ...")
        new_rows, details = module.run(args.quick)
        rows += new_rows
        report[key] = details
    _log("OpenBLAS threading probe ...")
    probe_rows, report["blas_probe"] = blas_probe()
    rows += probe_rows
    report["table"] = [row.as_dict() for row in rows]

    table = format_table(rows)
    print(table)
    start_load = report["environment"]["load_average_1_5_15min"][0]
    end_load = os.getloadavg()[0]
    print(f"(load average at start {start_load:.2f}, at end {end_load:.2f}, on {os.cpu_count()} cores)")
    if args.quick:
        print("(--quick: reduced sizes; the targets are those of the full run, so misses are expected)")
    if _PINNED:
        print("(OPENBLAS_NUM_THREADS=1 was set for this run; see benchmarks/README.md)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    print(f"written {out}")
    failed = [row for row in rows if row.passed is False]
    return 1 if failed and args.strict else 0


if __name__ == "__main__":
    sys.exit(main())
