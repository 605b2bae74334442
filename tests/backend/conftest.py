"""Fixtures of the backend tests: a REAL uvicorn server (``stagelab_server``) in a subprocess.

``stagelab_server`` yields ``(base_url, token)`` of one server shared by the whole session: its
rigs are live and shared, so a test that arms, moves or trips a rig puts it back (disarm, set point
back) before it ends. ``stagelab_process`` gives the same server with its data folder and log;
``stagelab_server_factory`` starts further servers with other settings (e.g. ``STAGELAB_ANONYMOUS=none``),
stopped at the end of the test (``module_server_factory``: of the module), since every live server's
loops take CPU time from the rest of the run.

The server runs the built-in simulated rigs from a temporary data folder with ``STAGELAB_TOKEN``
set, ``ws_per_message_deflate=False`` (as in production) and a small stream queue
(``STAGELAB_CLIENT_QUEUE_FRAMES=64``, 0.64 s at 100 frames/s). It listens on a socket bound here
(port 0, handed to the child: no race for a free port) whose send buffer is 32 kB, so that a
stalled stream client reaches its drop-oldest queue within about a second instead of after the
several MB of an autotuned kernel buffer. It is ready once every rig's loop runs (its numba kernels
compile in the child, about 2 s per plant). If the test run dies without stopping it, the server
notices that its parent is gone and shuts itself down.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import httpx
import pytest

from tests.backend.postgres import postgres_cluster, postgres_url  # noqa: F401 (fixtures)

REPO = Path(__file__).resolve().parents[2]
START_TIMEOUT = 240.0
"""s a test server may take to be ready: each loop process compiles its kernels (tens of s of CPU each,
minutes on a loaded 2-core machine)."""
STOP_TIMEOUT = 15.0
SNDBUF = 32 * 1024

_LAUNCH = """
import os, signal, socket, sys, threading, time, uvicorn
from backend.app import create_app

def orphaned(parent=os.getppid()):  # the test run died without stopping us: shut down gracefully
    while os.getppid() == parent:
        time.sleep(0.5)
    os.kill(os.getpid(), signal.SIGTERM)

threading.Thread(target=orphaned, daemon=True).start()
sock = socket.socket(fileno=int(sys.argv[1]))
config = uvicorn.Config(create_app(), ws_per_message_deflate=False, log_level="warning", lifespan="on")
uvicorn.Server(config).run(sockets=[sock])
"""


@dataclass
class RunningServer:
    """A stagelab server in a child process."""

    base_url: str
    token: str
    data_dir: Path
    log_path: Path
    process: subprocess.Popen[bytes]
    env: dict[str, str] = field(default_factory=dict)
    _log: IO[bytes] | None = None

    def log(self, start: int = 0) -> str:
        """The server's stderr and stdout from byte ``start`` on."""
        with self.log_path.open("rb") as f:
            f.seek(start)
            return f.read().decode(errors="replace")

    def log_size(self) -> int:
        """Bytes logged so far (an offset for :meth:`log`)."""
        return self.log_path.stat().st_size

    def stop(self) -> None:
        """SIGTERM (uvicorn's graceful shutdown: rigs stopped, sockets closed), then SIGKILL if it hangs."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(STOP_TIMEOUT)
        if self._log is not None:
            self._log.close()
            self._log = None


def start_server(directory: Path, env: dict[str, str] | None = None) -> RunningServer:
    """Start a server with its data in ``directory``, ``env`` (``STAGELAB_*``) on top of the test defaults."""
    directory.mkdir(parents=True, exist_ok=True)
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SNDBUF)  # inherited by accepted sockets
    listener.bind(("127.0.0.1", 0))
    listener.listen(256)
    port = listener.getsockname()[1]
    base_url = f"http://127.0.0.1:{port}"
    token = secrets.token_urlsafe(24)
    settings = {
        "STAGELAB_TOKEN": token,
        "STAGELAB_DATA_DIR": str(directory / "data"),
        "STAGELAB_CLIENT_QUEUE_FRAMES": "64",
        "STAGELAB_ALLOWED_ORIGINS": json.dumps([base_url, f"http://localhost:{port}"]),
        **(env or {}),
    }
    child_env = {k: v for k, v in os.environ.items() if not k.startswith("STAGELAB_")}
    child_env.update(settings)
    child_env.setdefault("PYTHONUNBUFFERED", "1")
    log_path = directory / "server.log"
    log = log_path.open("wb")
    try:
        process = subprocess.Popen(
            [sys.executable, "-c", _LAUNCH, str(listener.fileno())],
            pass_fds=(listener.fileno(),),
            cwd=REPO,
            env=child_env,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    except BaseException:
        log.close()
        raise
    finally:
        listener.close()
    server = RunningServer(base_url, token, directory / "data", log_path, process, settings, log)
    try:
        _wait_ready(server)
    except BaseException:
        server.stop()
        raise
    return server


def _wait_ready(server: RunningServer) -> None:
    deadline = time.monotonic() + START_TIMEOUT
    headers = {"Authorization": f"Bearer {server.token}"}
    with httpx.Client(base_url=server.base_url, headers=headers, timeout=5.0) as http:
        while True:
            if server.process.poll() is not None:
                raise RuntimeError(
                    f"the test server exited with {server.process.returncode}:\n{server.log()}"
                )
            try:
                rigs: list[dict[str, Any]] = http.get("/api/rigs").json()
                if rigs and all(r["samples"] > 0 and r["loop"]["blocks"] > 1 for r in rigs):
                    return
            except (httpx.TransportError, ValueError, KeyError, TypeError):
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"the test server was not ready within {START_TIMEOUT} s:\n{server.log()}")
            time.sleep(0.05)


@contextmanager
def _servers(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Callable[..., RunningServer]]:
    """A server factory whose servers are all stopped when the block ends."""
    servers: list[RunningServer] = []

    def factory(**env: str) -> RunningServer:
        server = start_server(tmp_path_factory.mktemp("stagelab"), env)
        servers.append(server)
        return server

    try:
        yield factory
    finally:
        for server in servers:
            server.stop()


@pytest.fixture
def stagelab_server_factory(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[Callable[..., RunningServer]]:
    """Start servers with extra ``STAGELAB_*`` settings for one test (``factory(STAGELAB_SCENE="false")``)."""
    with _servers(tmp_path_factory) as factory:
        yield factory


@pytest.fixture(scope="module")
def module_server_factory(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[Callable[..., RunningServer]]:
    """Like ``stagelab_server_factory``, for the module's tests: stopped after the module's last test."""
    with _servers(tmp_path_factory) as factory:
        yield factory


@pytest.fixture(scope="session")
def stagelab_process(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningServer]:
    """The session's shared server, with its data folder, log and process."""
    with _servers(tmp_path_factory) as factory:
        yield factory()


@pytest.fixture(scope="session")
def stagelab_server(stagelab_process: RunningServer) -> tuple[str, str]:
    """``(base_url, token)`` of the session's shared live server."""
    return stagelab_process.base_url, stagelab_process.token
