"""Benchmarks of the hardware layer: the target link on loopback, and the software-timed loop.

``run(quick)`` returns rows ``{name, measured, unit, target, ratio, ok}``; ``ratio`` is scaled so
that ``ratio <= 1`` meets the target for every row (measured / target for times, target / measured
for rates). The emulator runs as a real separate process on a loopback TCP socket, as in the tests.
Run alone with ``python -m benchmarks.link [--quick]``.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np

from hardware.build import build_station, simulated_io
from hardware.link.emulator import stop_process
from hardware.link.host import TargetLink
from hardware.link.transport import Transport, open_stream
from hardware.rigfile import load_rig


def _row(
    name: str, measured: float, unit: str, target: float, lower_is_better: bool = True
) -> dict[str, Any]:
    ratio = measured / target if lower_is_better else target / max(measured, 1e-300)
    return {
        "name": name,
        "measured": measured,
        "unit": unit,
        "target": target,
        "ratio": ratio,
        "ok": ratio <= 1.0,
    }


def _spawn_emulator() -> tuple[subprocess.Popen[bytes], str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "hardware.link.emulator", "--tcp", "127.0.0.1:0", "--loop-margin", "60"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    buf = b""
    deadline = time.monotonic() + 300
    while b"\n" not in buf:
        ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
        chunk = os.read(fd, 4096) if ready else b""
        if not chunk:
            proc.kill()
            raise RuntimeError("the emulator did not start")
        buf += chunk
    parts = buf.split(b"\n")[0].decode().split()
    return proc, f"tcp://{parts[2]}:{parts[3]}"


def link_rows(quick: bool) -> list[dict[str, Any]]:
    """Round trips (PING; a set point applied at the target's next block) and sustained telemetry."""
    proc, address = _spawn_emulator()
    link = TargetLink(Transport(open_stream(address)), telemetry_timeout=5.0, command_timeout=10.0)
    try:
        link.start()
        n = 200 if quick else 2000
        pings = np.array([link.ping() for _ in range(n)])
        commands = []
        for k in range(n // 4):
            t0 = time.perf_counter()
            link.set_setpoint(1e-7 * (k % 5))
            commands.append(time.perf_counter() - t0)
        link.configure_telemetry(1, 50)  # every sample, 50 records per frame
        time.sleep(0.5)
        seconds = 2.0 if quick else 10.0
        r0, f0, t0 = link.stats.records, link.stats.telemetry_frames, time.perf_counter()
        time.sleep(seconds)
        dt = time.perf_counter() - t0
        records = (link.stats.records - r0) / dt
        frames = (link.stats.telemetry_frames - f0) / dt
        lost = link.stats.seq_gaps + link.stats.crc_errors
    finally:
        link.close()
        stop_process(proc)
    cmd = np.array(commands)
    return [
        _row("link: PING round trip p50 (loopback TCP)", float(np.percentile(pings, 50)) * 1e3, "ms", 1.0),
        _row("link: PING round trip p99", float(np.percentile(pings, 99)) * 1e3, "ms", 5.0),
        _row(
            "link: set point acknowledged p50 (applied at a 1 ms block)",
            float(np.percentile(cmd, 50)) * 1e3,
            "ms",
            3.0,
        ),
        # the target's 10 kHz at decimation 1, with 5 % slack for a Python emulator on a busy machine
        _row(
            "link: sustained telemetry, records/s (decimation 1)",
            records,
            "1/s",
            9500.0,
            lower_is_better=False,
        ),
        _row("link: telemetry frames/s (50 records each)", frames, "1/s", 190.0, lower_is_better=False),
        _row("link: frames lost or rejected on loopback", float(lost), "frames", 0.5),
    ]


def jitter_rows(quick: bool) -> list[dict[str, Any]]:
    """Lateness of the software-timed 500 Hz loop (thesis-solenoid on a real-time SimulatedDaq)."""
    rig = load_rig("thesis-solenoid")
    rig = rig.model_copy(update={"interlocks": rig.interlocks.model_copy(update={"loop_margin": None})})
    daq = simulated_io(rig, realtime=True)
    st = build_station(rig, daq)
    st.start()
    st.run(5)  # kernels compiled
    st.arm()
    st.set_setpoint(0.3e-3)
    lateness: list[float] = []
    cpu0, wall0 = time.thread_time(), time.perf_counter()
    stop = threading.Event()
    seconds = 2.0 if quick else 10.0
    timer = threading.Timer(seconds, stop.set)
    timer.start()
    daq.clock.start()
    st.run_until(stop, lambda s: lateness.append(daq.tick.lateness))
    cpu = (time.thread_time() - cpu0) / (time.perf_counter() - wall0)
    st.stop()
    late = np.array(lateness) * 1e3
    return [
        _row("500 Hz software-timed loop: lateness p50", float(np.percentile(late, 50)), "ms", 0.5),
        _row("500 Hz software-timed loop: lateness p99", float(np.percentile(late, 99)), "ms", 2.0),
        _row("500 Hz software-timed loop: lateness max", float(late.max()), "ms", 10.0),
        _row("500 Hz software-timed loop: CPU share of one core", cpu, "1", 0.5),
    ]


def pipeline_rows(quick: bool) -> list[dict[str, Any]]:
    """Cost of one sample of the Station pipeline at 10 kHz (the emulator's budget is 100 us)."""
    rig = load_rig("thesis-piezo")
    st = build_station(rig, simulated_io(rig))
    st.start()
    st.run(20)
    st.arm()
    st.set_setpoint(1e-6)
    n = 5000 if quick else 50_000
    t0 = time.perf_counter()
    st.run(n)
    per = (time.perf_counter() - t0) / n
    return [
        _row("10 kHz pipeline (SimulatedDaq + controller + interlocks) per sample", per * 1e6, "us", 100.0)
    ]


def run(quick: bool) -> list[dict[str, Any]]:
    """All rows (see the module docstring)."""
    return [*pipeline_rows(quick), *jitter_rows(quick), *link_rows(quick)]


if __name__ == "__main__":
    for row in run("--quick" in sys.argv):
        flag = "ok " if row["ok"] else "MISS"
        value = f"{row['measured']:.4g} {row['unit']}"
        print(f"{flag} {row['name']}: {value} (target {row['target']:g}, ratio {row['ratio']:.2f})")
