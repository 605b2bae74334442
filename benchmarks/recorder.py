"""Benchmark h: the recorder's costs on the built-in ``piezo-x`` rig (10 kHz, 100-sample blocks), run
block by block in this process (no loop thread, no pacing: as fast as the machine goes).

* **Trigger detection**: :meth:`backend.rigs.triggers.Trigger.push` per block (median), a level never
  crossed (the cost of watching). Target: at most 1 % of a block's 10 ms.
* **A firing in the loop thread**: the rig's ``step_block`` plus the loop process's pickling of the
  block and its capture for the service (``backend.rigs.wire.pack``), median over firings, for 0.05,
  0.5 and 2 s windows. Target: a 2 s window's firing within one block (10 ms).
* **Recording throughput**: a recording of every channel fed by ``step_block`` as fast as it runs,
  from the first block to its last part on disk. Target: at least 10 times the loop's 10 kHz.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from backend.records.recording import RecordingManager, RecordingSpec
from backend.records.store import Store
from backend.rigs import wire
from backend.rigs.config import load_rigs
from backend.rigs.simulated import SimulatedRig
from backend.rigs.triggers import Trigger, TriggerConfig
from benchmarks.common import Row

RIG = "piezo-x"


def _rig() -> SimulatedRig:
    rig = SimulatedRig(next(c for c in load_rigs() if c.id == RIG))
    for _ in range(3):  # compile and settle
        rig.step_block()
    return rig


def _firing_cost(rig: SimulatedRig, window: float) -> float:
    """Median s of a block that fires a ``window`` s trigger (auto mode, every 10 ms)."""
    config = TriggerConfig(channel="error", level=1e9, mode="auto", auto_timeout=0.01, pre=0.0, post=window)
    rig.set_trigger(config, "benchmark")
    firing = []
    for _ in range(int(window * 100 * 6 + 20)):
        start = time.perf_counter()
        block = rig.step_block()
        captures = [rig.capture(int(e["id"])) for e in block.events if e["type"] == "capture"]
        wire.pack(
            (
                "block",
                block.first,
                block.data.shape[0],
                block.data.tobytes(),
                block.events,
                True,
                False,
                captures,
                None,
            )
        )
        if captures:
            firing.append(time.perf_counter() - start)
    rig.set_trigger(None, "benchmark")
    return statistics.median(firing)


def run(quick: bool) -> tuple[list[Row], dict[str, Any]]:
    """Run benchmark h; the table rows and the details for the JSON report."""
    rig = _rig()
    blocks = [rig.step_block() for _ in range(200)]
    watch = Trigger(TriggerConfig(channel="error", level=1e9), rig.channels, rig.rate, rig.block_samples, 0)
    pushes = []
    for block in blocks:
        start = time.perf_counter()
        watch.push(block.first, block.data)
        pushes.append(time.perf_counter() - start)
    detect = statistics.median(pushes)
    period = rig.block_samples / rig.rate
    rows = [Row("h", f"{RIG}: trigger detection per block", detect, "s", 0.01 * period, "lower")]
    firings = {w: _firing_cost(rig, w) for w in ((0.05, 2.0) if quick else (0.05, 0.5, 2.0))}
    rows += [Row("h", f"{RIG}: a block that fires a {w:g} s window", s, "s") for w, s in firings.items()]
    rows[-1] = Row("h", rows[-1].name, rows[-1].measured, "s", period, "lower")
    seconds = 10.0 if quick else 60.0
    with tempfile.TemporaryDirectory() as folder:
        store = Store(f"sqlite:///{Path(folder) / 'bench.db'}")
        recordings = RecordingManager(store, {rig.id: rig}, Path(folder) / "recordings")
        row = recordings.start(rig, RecordingSpec(max_duration=seconds, part_duration=1.0), "benchmark")
        recording = recordings.active[row.id]
        start = time.perf_counter()
        while not recording.done.is_set():
            rig.step_block()
        recording.done.wait(300)
        elapsed = time.perf_counter() - start
        written = store.recording(row.id)
        store.engine.dispose()
    assert written is not None
    rate = written.samples / elapsed
    rows.append(
        Row(
            "h", f"{RIG}: recording every channel, samples/s over the loop's rate", rate / rig.rate, "x", 10.0
        )
    )
    details = {
        "detect_s_per_block": detect,
        "firing_s": firings,
        "recording": {
            "samples": written.samples,
            "gaps": written.gaps,
            "bytes": written.size_bytes,
            "s": elapsed,
        },
    }
    return rows, details


if __name__ == "__main__":
    import argparse

    from benchmarks.common import format_table

    parser = argparse.ArgumentParser(prog="python -m benchmarks.recorder", description=__doc__)
    parser.add_argument("--quick", action="store_true")
    print(format_table(run(parser.parse_args().quick)[0]))
