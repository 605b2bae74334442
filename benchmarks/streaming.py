"""Streaming the piezo rig at full rate to many WebSocket clients (the live rig service issue's targets).

A real ``stagelab serve`` runs in its own process (its rigs' loops in processes of their own); the
clients (:mod:`benchmarks.ws_clients`) run in another, so the server's CPU (its loop processes' with
it) is measured alone from ``/proc``. Measurements start once every client
is connected (the connection storm is left out) with the loop statistics reset. Sample-to-client
latency is the receive time of a frame minus the wall time its block was due (the rig's pacing anchor
+ k block periods, from ``GET /api/rigs/{id}``): it includes the block's computation and everything
after it.

The same clients measure a plain FastAPI broadcaster (:mod:`benchmarks.plain_broadcaster`) in the
same run, so every figure also comes as a ratio to that floor.

The loop's lateness is also measured under back-to-back simulation and linearisation requests, beside
the same server with its loops as threads (``STAGELAB_LOOP_PROCESS=false``).

``python -m benchmarks.streaming [--quick] [--seconds S]`` prints the rows (``run`` returns them);
``--soak S`` streams to 100 clients for S seconds instead (the 10-minute test is ``--soak 600``), beside
a lone paced loop (:mod:`benchmarks.reference_pacer`) that measures the machine's own stalls.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from backend.client import StagelabClient
from benchmarks.common import Row, format_table

RIG = "piezo-x"
ROOT = Path(__file__).resolve().parents[1]
WARM_UP = 3.0
"""s between a server's readiness and the first measurement (first requests, first frames)."""


def steal_seconds() -> float:
    """CPU time the hypervisor took from this machine's virtual CPUs since boot, s (``/proc/stat``)."""
    fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
    return int(fields[8]) / os.sysconf("SC_CLK_TCK") if len(fields) > 8 else 0.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """A streaming server in a child process with a fresh data folder: ``stagelab serve``, or with
    ``plain=True`` the plain FastAPI broadcaster of :mod:`benchmarks.plain_broadcaster`."""

    def __init__(self, plain: bool = False, env: dict[str, str] | None = None) -> None:
        self.plain = plain
        self.port = _free_port()
        self.token = secrets.token_urlsafe(16)
        self.dir = tempfile.TemporaryDirectory()
        env = {
            **os.environ,
            "STAGELAB_TOKEN": self.token,
            "STAGELAB_DATA_DIR": self.dir.name,
            "STAGELAB_CLIENT_QUEUE_FRAMES": "256",
            "STAGELAB_SCENE": "false",
            **(env or {}),
        }
        if plain:
            command = [sys.executable, "-m", "benchmarks.plain_broadcaster", str(self.port)]
            self.url = f"ws://127.0.0.1:{self.port}/stream"
        else:
            command = [str(Path(sys.executable).with_name("stagelab")), "serve", "--port", str(self.port)]
            self.url = f"ws://127.0.0.1:{self.port}/api/rigs/{RIG}/stream"
        self.proc = subprocess.Popen(
            command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        self.base = f"http://127.0.0.1:{self.port}"
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            try:
                if self._ready():
                    time.sleep(WARM_UP)
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        raise RuntimeError("the server did not start")

    def _ready(self) -> bool:
        if self.plain:
            return bool(httpx.get(f"{self.base}/pacing", timeout=2).json()["pacing"])
        rigs = httpx.get(f"{self.base}/api/health", timeout=2).json()["rigs"]
        return all(r["ready"] for r in rigs.values())  # every kernel compiled: none holds the GIL

    def status(self) -> dict[str, Any]:
        """``pacing``, ``block_samples`` and (stagelab) ``loop``: the rig's loop statistics."""
        path = "/pacing" if self.plain else f"/api/rigs/{RIG}"
        return dict(httpx.get(f"{self.base}{path}", timeout=5).json())

    def reset_loop_stats(self) -> None:
        """Restart the rig's loop timing statistics: what the status reports is this measurement's."""
        if not self.plain:
            with StagelabClient(self.base, self.token) as api:
                api.reset_loop_stats(RIG)

    def _pids(self) -> list[int]:
        """The server's process and its children (the rigs' loop processes)."""
        children = []
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == self.proc.pid:
                children.append(int(stat.parent.name))
        return [self.proc.pid, *children]

    def cpu_seconds(self, loops: bool = True) -> float:
        """CPU time of the server process and (``loops``) its loop processes, s."""
        total = 0
        for pid in self._pids() if loops else [self.proc.pid]:
            with contextlib.suppress(OSError):
                fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
                total += int(fields[11]) + int(fields[12])
        return total / os.sysconf("SC_CLK_TCK")

    def rss_bytes(self) -> int:
        """Resident memory of the server and its loop processes, bytes."""
        total = 0
        for pid in self._pids():
            with contextlib.suppress(OSError):
                for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1]) * 1024
        return total

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.dir.cleanup()


def measure(
    server: Server,
    clients: int,
    seconds: float,
    stalled: int = 0,
    beside: list[subprocess.Popen[str]] | None = None,
) -> dict[str, Any]:
    """Stream to ``clients`` readers (and ``stalled`` clients that never read) for ``seconds``; the
    :mod:`benchmarks.reference_pacer` processes ``beside`` them count the same window."""
    url = server.url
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
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert clients_proc.stdout is not None
    if clients_proc.stdout.readline().strip() != "ready":
        raise RuntimeError("the benchmark clients did not connect")
    server.reset_loop_stats()
    for reference in beside or []:
        reference.send_signal(signal.SIGUSR1)
    cpu0, service0, steal0 = server.cpu_seconds(), server.cpu_seconds(loops=False), steal_seconds()
    wall0, rss0 = time.monotonic(), server.rss_bytes()
    if clients_proc.stdout.readline().strip() != "done":
        raise RuntimeError("the benchmark clients failed")
    wall, steal = time.monotonic() - wall0, steal_seconds() - steal0
    cpu, service = (server.cpu_seconds() - cpu0) / wall, (server.cpu_seconds(loops=False) - service0) / wall
    status, rss = server.status(), server.rss_bytes()
    for reference in beside or []:  # after the loop statistics: both count the same window
        reference.terminate()
    clients_proc.communicate("close\n", timeout=120)
    if clients_proc.returncode:
        raise RuntimeError(f"the benchmark clients failed ({clients_proc.returncode})")
    pacing, after = status["pacing"], status.get("loop", {})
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
        "latencies": lat,
        "latency_p50": float(np.percentile(lat, 50)),
        "latency_p99": float(np.percentile(lat, 99)),
        "latency_p90": float(np.percentile(lat, 90)),
        "latency_p999": float(np.percentile(lat, 99.9)),
        "cpu_share": cpu,
        "cpu_service": service,
        "steal": steal,
        "overruns": after.get("overruns"),
        "lateness_p99": after.get("lateness_p99"),
        "lateness_max": after.get("lateness_max"),
        "rss_growth": rss - rss0,
    }


SIMULATION = {
    "plant": {"model": "dual_solenoid"},
    "controller": {"name": "mrzvb"},
    "setpoint": 5e-4,
    "duration": 1.0,
    "sample_rate": 10_000,
}
LINEARIZE = {"plant": {"model": "piezo_cruciform"}, "controller": {"name": "zvp"}}


def under_requests(server: Server, seconds: float) -> dict[str, Any]:
    """The piezo rig's loop statistics while two clients send simulation and linearisation requests
    back to back for ``seconds`` (no stream clients); ``requests``: how many were answered."""
    stop = threading.Event()
    answered = [0, 0]

    def send(i: int, path: str, body: dict[str, Any]) -> None:
        headers = {"Authorization": f"Bearer {server.token}"}
        with httpx.Client(base_url=server.base, headers=headers, timeout=60) as http:
            while not stop.is_set():
                http.post(path, json=body).raise_for_status()
                answered[i] += 1

    server.reset_loop_stats()
    threads = [
        threading.Thread(target=send, args=(0, "/api/simulations", SIMULATION)),
        threading.Thread(target=send, args=(1, "/api/analysis/linearize", LINEARIZE)),
    ]
    _run_for(threads, seconds, stop)
    return {**server.status()["loop"], "requests": sum(answered)}


def _run_for(threads: list[threading.Thread], seconds: float, stop: threading.Event) -> None:
    """Run ``threads`` for ``seconds``, then set ``stop`` and wait for them."""
    for t in threads:
        t.start()
    time.sleep(seconds)
    stop.set()
    for t in threads:
        t.join()


def under_polling(server: Server, seconds: float, clients: int = 16) -> dict[str, Any]:
    """The piezo rig's loop statistics while ``clients`` anonymous clients poll ``GET /api/rigs`` back
    to back for ``seconds``; ``answered`` and ``limited`` (429) count their requests."""
    stop = threading.Event()
    counts = collections.Counter[int]()

    def poll() -> None:
        with httpx.Client(base_url=server.base, timeout=30) as http:
            while not stop.is_set():
                counts[http.get("/api/rigs").status_code] += 1

    server.reset_loop_stats()
    _run_for([threading.Thread(target=poll) for _ in range(clients)], seconds, stop)
    return {**server.status()["loop"], "answered": counts[200], "limited": counts[429]}


def at_rest(server: Server, seconds: float) -> dict[str, Any]:
    """The piezo rig's loop statistics over ``seconds`` with no client: the baseline of
    :func:`under_polling`, measured beside it."""
    server.reset_loop_stats()
    time.sleep(seconds)
    return dict(server.status()["loop"])


def idle_cpu(server: Server, seconds: float) -> float:
    """The server's CPU share of one core with no client."""
    cpu0, wall0 = server.cpu_seconds(), time.monotonic()
    time.sleep(seconds)
    return (server.cpu_seconds() - cpu0) / (time.monotonic() - wall0)


def retune_delays(server: Server, count: int = 20) -> list[float]:
    """Seconds from a retune request to the due time of the sample where it took effect (the first
    sample of the next block), less the round trip of a status request sent just before it."""
    delays = []
    with StagelabClient(server.base, server.token) as api:
        pacing = api.rig(RIG)["pacing"]
        rate = api.rig(RIG)["sample_rate"]
        original = api.rig(RIG)["controller"]["params"]["k_mp"]
        for i in range(count):
            start = time.time()
            api.rig(RIG)
            sent = time.time()
            record = api.patch_params(RIG, {"k_mp": original * (1.1 if i % 2 == 0 else 1.0)})
            due = pacing["anchor_time"] + (record["sample"] - pacing["anchor_sample"]) / rate
            delays.append(due - sent - (sent - start))
            time.sleep(0.05)
        api.patch_params(RIG, {"k_mp": original})
    return delays


def _row(name: str, what: str, value: float, unit: str, target: float) -> Row:
    return Row(name, what, value, unit, target, "lower")


def run(quick: bool = False, seconds: float | None = None) -> list[Row]:
    """The streaming rows: latency p99, overruns and lateness at 10/50/100 clients, CPU at 50, the
    plain broadcaster side by side, 200 clients, a stalled client, and the retune delay."""
    seconds = seconds or (3.0 if quick else 20.0)
    counts = (10, 50) if quick else (10, 50, 100)
    targets = {10: 1e-3, 50: 2.5e-3, 100: 5e-3}
    rows: list[Row] = []
    plain = Server(plain=True)
    try:
        floor = {n: measure(plain, n, seconds) for n in counts}
        plain_idle = idle_cpu(plain, seconds / 2)
    finally:
        plain.close()
    server = Server()
    try:
        idle = idle_cpu(server, seconds / 2)
        results = {n: measure(server, n, seconds) for n in counts}
        for n, r in results.items():
            rows.append(
                _row(
                    f"stream_p99_{n}",
                    f"sample-to-client latency p99, {n} clients",
                    r["latency_p99"] * 1e3,
                    "ms",
                    targets[n] * 1e3,
                )
            )
            rows.append(
                _row(
                    f"stream_p99_{n}_vs_plain",
                    f"that p99 / a plain FastAPI broadcaster's ({floor[n]['latency_p99'] * 1e3:.2f} ms)",
                    r["latency_p99"] / floor[n]["latency_p99"],
                    "x",
                    1.0,
                )
            )
            rows.append(
                _row(f"stream_overruns_{n}", f"loop overruns, {n} clients", r["overruns"], "blocks", 0)
            )
            rows.append(
                _row(
                    f"stream_lateness_p99_{n}",
                    f"block lateness p99, {n} clients",
                    r["lateness_p99"] * 1e3,
                    "ms",
                    0.3,
                )
            )
            rows.append(
                _row(
                    f"stream_lateness_max_{n}",
                    f"block lateness max, {n} clients (the hypervisor took {r['steal'] * 1e3:.0f} ms of CPU)",
                    r["lateness_max"] * 1e3,
                    "ms",
                    2.0,
                )
            )
        cpu = results[50]["cpu_share"] * 100
        rows.append(
            _row(
                "stream_cpu_50",
                "service process CPU with 50 clients (the rigs' loop processes apart)",
                results[50]["cpu_service"] * 100,
                "% of a core",
                15,
            )
        )
        rows.append(
            Row(
                "stream_cpu_50_total",
                "with the two loop processes (both rigs' simulated plants at 10 kHz)",
                cpu,
                "% of a core",
            )
        )
        ours, theirs = cpu - idle * 100, (floor[50]["cpu_share"] - plain_idle) * 100
        rows.append(
            _row(
                "stream_cpu_50_vs_plain",
                f"streaming CPU above idle ({ours:.1f} %) / the plain broadcaster's ({theirs:.1f} %)",
                ours / theirs,
                "x",
                1.0,
            )
        )
        if not quick:
            many = measure(server, 200, seconds)
            rows.append(
                _row(
                    "stream_200_drop_share",
                    "frames dropped with 200 clients",
                    100 * many["dropped"] / max(1, many["frames"] + many["dropped"]),
                    "%",
                    1.0,
                )
            )
        # the p99 of 10 clients varies by +-20 % between runs of 10 s: pool 5 interleaved pairs
        pairs = [
            (measure(server, 10, seconds / 2), measure(server, 10, seconds / 2, stalled=1)) for _ in range(5)
        ]
        base = float(np.percentile(np.concatenate([b["latencies"] for b, _ in pairs]), 99))
        with_stalled = float(np.percentile(np.concatenate([s["latencies"] for _, s in pairs]), 99))
        rows.append(
            _row(
                "stream_stalled_p99_change",
                "p99 change of 10 clients beside a stalled one (5 interleaved pairs, pooled)",
                abs(with_stalled / base - 1) * 100,
                "%",
                10,
            )
        )
        growth = max(s["rss_growth"] for _, s in pairs)
        rows.append(
            _row("stream_stalled_rss", "server memory growth with a stalled client", growth / 1e6, "MB", 20)
        )
        busy = under_requests(server, seconds)
        rest = at_rest(server, seconds)
        polled = under_polling(server, seconds)
        delays = retune_delays(server)
        period = server.status()["pacing"]["block_period"]
        rows.append(
            _row(
                "stream_retune_delay",
                "retune: request to effect less an HTTP round trip, max of 20",
                max(delays) * 1e3,
                "ms",
                period * 1e3,
            )
        )
    finally:
        server.close()
    threaded = Server(env={"STAGELAB_LOOP_PROCESS": "false"})
    try:
        busy_threaded = under_requests(threaded, seconds)
    finally:
        threaded.close()
    what = f"during {seconds:g} s of simulation and linearisation requests"
    thread_max, thread_p99 = busy_threaded["lateness_max"] * 1e3, busy_threaded["lateness_p99"] * 1e3
    rows += [
        _row("requests_lateness_p99", f"block lateness p99 {what}", busy["lateness_p99"] * 1e3, "ms", 0.3),
        _row("requests_lateness_max", f"block lateness max {what}", busy["lateness_max"] * 1e3, "ms", 2.0),
        _row(
            "polling_lateness_p99",
            f"block lateness p99 while 16 anonymous clients poll GET /api/rigs for {seconds:g} s "
            f"({polled['answered']} answered, {polled['limited']} refused 429)",
            polled["lateness_p99"] * 1e3,
            "ms",
            0.3,
        ),
        _row(
            "polling_lateness_p99_vs_rest",
            f"that p99 / the p99 of the {seconds:g} s at rest just before it "
            f"({rest['lateness_p99'] * 1e3:.3f} ms)",
            polled["lateness_p99"] / max(rest["lateness_p99"], 1e-9),
            "x",
            2.0,
        ),
        _row(
            "requests_lateness_max_vs_thread",
            f"that max / the loop's as a thread of the service's process ({thread_max:.2f} ms, "
            f"p99 {thread_p99:.2f} ms)",
            busy["lateness_max"] / busy_threaded["lateness_max"],
            "x",
            1.0,
        ),
    ]
    return rows


def soak(seconds: float, clients: int = 100) -> list[Row]:
    """``clients`` readers on the piezo rig for ``seconds``: overruns, lateness max, frames dropped; and
    beside them a lone paced loop pinned to each CPU (:mod:`benchmarks.reference_pacer`): the machine's
    own stalls, the worse CPU's reported."""
    server = Server()
    period = server.status()["pacing"]["block_period"]
    outs = [Path(server.dir.name) / f"reference-{cpu}.json" for cpu in sorted(os.sched_getaffinity(0))]
    references = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "benchmarks.reference_pacer",
                str(period),
                out.stem.split("-")[1],
                str(out),
            ],
            cwd=ROOT,
            text=True,
        )
        for out in outs
    ]
    try:
        r = measure(server, clients, seconds, beside=references)
        for reference in references:
            reference.wait(30)
        lone = [json.loads(out.read_text()) for out in outs]
    finally:
        server.close()
        for reference in references:
            if reference.poll() is None:
                reference.kill()
    machine = {key: max(x[key] for x in lone) for key in ("overruns", "lateness_max")}
    minutes = seconds / 60
    return [
        _row(
            "soak_overruns", f"loop overruns, {clients} clients, {minutes:g} min", r["overruns"], "blocks", 0
        ),
        _row(
            "soak_reference_overruns",
            "the same window: overruns of a lone paced loop pinned to a CPU, the worse CPU's (the machine's)",
            machine["overruns"],
            "blocks",
            0,
        ),
        _row(
            "soak_lateness_max",
            f"block lateness max, {minutes:g} min (the hypervisor took {r['steal']:.1f} s of CPU)",
            r["lateness_max"] * 1e3,
            "ms",
            2.0,
        ),
        _row(
            "soak_lateness_max_vs_reference",
            f"that max / the lone loop's ({machine['lateness_max'] * 1e3:.2f} ms)",
            r["lateness_max"] / max(machine["lateness_max"], 1e-9),
            "x",
            1.0,
        ),
        _row("soak_lateness_p99", "block lateness p99, last 2000 blocks", r["lateness_p99"] * 1e3, "ms", 0.3),
        _row(
            "soak_p99", f"sample-to-client latency p99, {clients} clients", r["latency_p99"] * 1e3, "ms", 5.0
        ),
        _row("soak_dropped", "frames dropped", r["dropped"], "frames", 0),
        _row("soak_rss", "server memory growth", r["rss_growth"] / 1e6, "MB", 20),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--seconds", type=float, default=None, help="s per measurement (default 20)")
    parser.add_argument("--soak", type=float, default=None, help="instead: 100 clients for this many s")
    args = parser.parse_args()
    rows = soak(args.soak) if args.soak else run(args.quick, args.seconds)
    print(format_table(rows))


if __name__ == "__main__":
    main()
