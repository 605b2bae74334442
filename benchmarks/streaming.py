"""Streaming the piezo rig at full rate to many WebSocket clients (the live rig service issue's targets).

A real ``stagelab serve`` runs in its own process; the clients run in another (asyncio, websockets),
so the server's CPU is measured alone from ``/proc``. Sample-to-client latency is the receive time of
a frame minus the wall time its block was due (the rig's pacing anchor + k block periods, from
``GET /api/rigs/{id}``): it includes the block's computation and everything after it.

``python -m benchmarks.streaming [--quick] [--seconds S]`` prints the rows; ``run(quick)`` returns them.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from backend.client import StagelabClient
from benchmarks.common import Row, format_table

RIG = "piezo-x"
ROOT = Path(__file__).resolve().parents[1]
HEADER = 40  # bytes of an SLF1 frame header (docs/stream.md)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """``stagelab serve`` in a child process with a fresh data folder."""

    def __init__(self) -> None:
        self.port = _free_port()
        self.token = secrets.token_urlsafe(16)
        self.dir = tempfile.TemporaryDirectory()
        env = {
            **os.environ,
            "STAGELAB_TOKEN": self.token,
            "STAGELAB_DATA_DIR": self.dir.name,
            "STAGELAB_CLIENT_QUEUE_FRAMES": "256",
        }
        exe = Path(sys.executable).with_name("stagelab")
        self.proc = subprocess.Popen(
            [str(exe), "serve", "--port", str(self.port)],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        self.base = f"http://127.0.0.1:{self.port}"
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            try:
                rigs = httpx.get(f"{self.base}/api/health", timeout=2).json()["rigs"]
                if all(r["ready"] for r in rigs.values()):  # every kernel compiled: none holds the GIL
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        raise RuntimeError("the server did not start")

    def status(self) -> dict[str, Any]:
        return dict(httpx.get(f"{self.base}/api/rigs/{RIG}", timeout=5).json())

    def reset_loop_stats(self) -> None:
        """Restart the rig's loop timing statistics: what the status reports is this measurement's."""
        with StagelabClient(self.base, self.token) as api:
            api.reset_loop_stats(RIG)

    def cpu_seconds(self) -> float:
        fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def rss_bytes(self) -> int:
        for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
        return 0

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.dir.cleanup()


def measure(server: Server, clients: int, seconds: float, stalled: int = 0) -> dict[str, Any]:
    """Stream to ``clients`` readers (and ``stalled`` clients that never read) for ``seconds``."""
    url = f"ws://127.0.0.1:{server.port}/api/rigs/{RIG}/stream"
    out = Path(server.dir.name) / "clients.json"
    clients_proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "benchmarks.ws_clients",
            url,
            str(clients),
            str(seconds),
            str(stalled),
            str(out),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert clients_proc.stdout is not None
    if clients_proc.stdout.readline().strip() != "ready":
        raise RuntimeError("the benchmark clients did not connect")
    server.reset_loop_stats()
    cpu0, wall0, rss0 = server.cpu_seconds(), time.monotonic(), server.rss_bytes()
    clients_proc.communicate(timeout=seconds + 120)
    if clients_proc.returncode:
        raise RuntimeError(f"the benchmark clients failed ({clients_proc.returncode})")
    cpu = (server.cpu_seconds() - cpu0) / (time.monotonic() - wall0)
    status = server.status()
    pacing, after = status["pacing"], status["loop"]
    block = status["block_samples"]
    latencies = []
    frames, dropped = 0, 0
    for result in json.loads(out.read_text()):
        frames += result["frames"]
        dropped += result["dropped"]
        for first, received in result["samples"]:
            k = (first - pacing["anchor_sample"]) // block
            latencies.append(received - (pacing["anchor_time"] + k * pacing["block_period"]))
    lat = np.array(latencies)
    return {
        "clients": clients,
        "stalled": stalled,
        "frames": frames,
        "dropped": dropped,
        "latency_p50": float(np.percentile(lat, 50)),
        "latency_p99": float(np.percentile(lat, 99)),
        "latency_p90": float(np.percentile(lat, 90)),
        "latency_p999": float(np.percentile(lat, 99.9)),
        "cpu_share": cpu,
        "overruns": after["overruns"],
        "lateness_p99": after["lateness_p99"],
        "lateness_max": after["lateness_max"],
        "rss_growth": server.rss_bytes() - rss0,
    }


def run(quick: bool = False, seconds: float | None = None) -> list[Row]:
    """The streaming rows: latency p99 at 10/50/100 clients, CPU at 50, 200 sustained, a stalled client."""
    seconds = seconds or (3.0 if quick else 20.0)
    server = Server()
    rows: list[Row] = []
    try:
        targets = {10: 1e-3, 50: 2.5e-3, 100: 5e-3}
        results = {n: measure(server, n, seconds) for n in ((10, 50) if quick else (10, 50, 100))}
        for n, r in results.items():
            rows.append(
                Row(
                    f"stream_p99_{n}",
                    f"sample-to-client latency p99, {n} clients",
                    r["latency_p99"] * 1e3,
                    "ms",
                    targets[n] * 1e3,
                    "lower",
                )
            )
            rows.append(
                Row(
                    f"stream_overruns_{n}",
                    f"loop overruns while streaming to {n} clients",
                    r["overruns"],
                    "blocks",
                    0,
                    "lower",
                )
            )
        rows.append(
            Row(
                "stream_cpu_50",
                "server CPU with 50 clients",
                results[50]["cpu_share"] * 100,
                "% of a core",
                15,
                "lower",
            )
        )
        rows.append(
            Row(
                "stream_lateness_p99",
                "block lateness p99 while streaming",
                max(r["lateness_p99"] for r in results.values()) * 1e3,
                "ms",
                0.3,
                "lower",
            )
        )
        rows.append(
            Row(
                "stream_lateness_max",
                "block lateness max while streaming",
                max(r["lateness_max"] for r in results.values()) * 1e3,
                "ms",
                2.0,
                "lower",
            )
        )
        if not quick:
            many = measure(server, 200, seconds)
            rows.append(
                Row(
                    "stream_200_drop_share",
                    "frames dropped with 200 clients",
                    100 * many["dropped"] / max(1, many["frames"] + many["dropped"]),
                    "%",
                    1.0,
                    "lower",
                )
            )
        base = results[10]
        stalled = measure(server, 10, seconds, stalled=1)
        change = abs(stalled["latency_p99"] / base["latency_p99"] - 1) * 100
        rows.append(
            Row(
                "stream_stalled_p99_change",
                "p99 change of 10 clients when one more is stalled",
                change,
                "%",
                10,
                "lower",
            )
        )
        rows.append(
            Row(
                "stream_stalled_rss",
                "server memory growth with a stalled client",
                stalled["rss_growth"] / 1e6,
                "MB",
                20,
                "lower",
            )
        )
    finally:
        server.close()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--seconds", type=float, default=None)
    args = parser.parse_args()
    print(format_table(run(args.quick, args.seconds)))


if __name__ == "__main__":
    main()
