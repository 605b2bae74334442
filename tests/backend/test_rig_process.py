"""Each rig's loop runs in a process of its own: real servers, real child processes, real signals, and
the socket pair between them."""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import pytest

from backend.rigs import wire
from tests.backend.conftest import RunningServer
from tests.backend.helpers import wait_for


def _rigs(server: RunningServer) -> dict[str, dict[str, Any]]:
    return {r["id"]: r for r in httpx.get(f"{server.base_url}/api/rigs", timeout=10).json()}


def _stat(pid: int) -> list[str] | None:
    """The fields of /proc/<pid>/stat after the command name; None once the process is gone (or a zombie)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return None
    return None if fields[0] in ("Z", "X") else fields


def test_every_rig_loops_in_a_child_process_of_the_service(stagelab_process: RunningServer) -> None:
    rigs = _rigs(stagelab_process)
    pids = {rig_id: r["loop"]["process"] for rig_id, r in rigs.items()}
    assert len(set(pids.values())) == len(rigs) == 2
    for pid in pids.values():
        stat = _stat(pid)
        assert stat is not None and int(stat[1]) == stagelab_process.process.pid  # field 4: the parent


def test_a_killed_loop_process_trips_its_rig_and_the_service_goes_on(
    stagelab_server_factory: Callable[..., RunningServer],
) -> None:
    server = stagelab_server_factory(STAGELAB_SCENE="false")
    auth = {"Authorization": f"Bearer {server.token}"}
    pid = _rigs(server)["piezo-x"]["loop"]["process"]
    os.kill(pid, signal.SIGKILL)

    def health() -> dict[str, Any]:
        return dict(httpx.get(f"{server.base_url}/api/health", timeout=10).json())

    wait_for(lambda: health()["rigs"]["piezo-x"]["tripped"], 10.0, "the rig to read as tripped")
    assert health()["status"] == "ok" and health()["rigs"]["piezo-x"]["ready"] is False
    status = httpx.get(f"{server.base_url}/api/rigs/piezo-x", timeout=10).json()
    assert status["trip"]["cause"] == "process_exit" and "exit code -9" in status["trip"]["reason"]
    assert status["armed"] is False  # (its restart: test_loop_supervision.py)
    # the other rig's loop never noticed
    before = _rigs(server)["solenoid-x"]["samples"]
    wait_for(
        lambda: _rigs(server)["solenoid-x"]["samples"] > before + 100, 10.0, "the solenoid rig to run on"
    )
    r = httpx.post(f"{server.base_url}/api/rigs/solenoid-x/arm", headers=auth, timeout=10)
    assert r.status_code == 200, r.text
    server.stop()
    assert server.process.returncode in (0, -signal.SIGTERM), server.log()


def test_the_loop_processes_end_when_the_service_is_killed(
    stagelab_server_factory: Callable[..., RunningServer],
) -> None:
    server = stagelab_server_factory(STAGELAB_SCENE="false")
    pids = [r["loop"]["process"] for r in _rigs(server).values()]
    assert all(_stat(pid) is not None for pid in pids)
    server.process.send_signal(signal.SIGKILL)  # no shutdown: the loops see their socket close
    server.process.wait(10)
    wait_for(lambda: all(_stat(pid) is None for pid in pids), 15.0, "the loop processes to end")


def test_without_loop_processes_the_loops_are_threads_of_the_service(
    stagelab_server_factory: Callable[..., RunningServer],
) -> None:
    server = stagelab_server_factory(STAGELAB_LOOP_PROCESS="false", STAGELAB_SCENE="false")
    auth = {"Authorization": f"Bearer {server.token}"}
    rigs = _rigs(server)
    assert {r["loop"]["process"] for r in rigs.values()} == {server.process.pid}
    with httpx.Client(base_url=server.base_url, headers=auth, timeout=10) as http:
        assert http.post("/api/rigs/piezo-x/arm").status_code == 200
        sample = http.post("/api/rigs/piezo-x/setpoint", json={"position": 2e-6}).json()["sample"]
        captures = wait_for(lambda: http.get("/api/rigs/piezo-x/captures").json(), 10.0, "the step's capture")
        assert captures[0]["trigger"] == sample and captures[0]["metrics"]["overshoot_percent"] is not None
    server.stop()
    assert server.process.returncode in (0, -signal.SIGTERM), server.log()


def test_the_outlet_never_waits_for_its_reader_and_keeps_every_message_in_order() -> None:
    service, rig = wire.pair()
    outlet = wire.Outlet(rig)
    chunk = bytes(64 * 1024)
    count = (wire.BACKLOG_BYTES // len(chunk)) + 200  # past the socket buffers and the backlog mark
    sender = threading.Thread(target=lambda: [outlet.send((i, chunk)) for i in range(count)], daemon=True)
    sender.start()
    sender.join(30.0)
    assert not sender.is_alive(), "the outlet blocked on a reader that does not read"
    assert outlet.full
    received: list[int] = []

    def read() -> None:
        while len(received) < count and (message := wire.receive(service)) is not None:
            assert message[1] == chunk
            received.append(message[0])

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    assert outlet.drain(30.0)
    reader.join(30.0)
    assert received == list(range(count)) and not outlet.full
    service.close()
    outlet.send(("after", "close"))  # the service's end is gone: dropped, never raised
    assert outlet.closed
    rig.close()


@pytest.mark.parametrize("value", [b"", b"\x00" * 3])
def test_a_truncated_message_reads_as_the_end(value: bytes) -> None:
    service, rig = wire.pair()
    rig.sendall(wire.HEADER.pack(10) + value)
    rig.close()
    assert wire.receive(service) is None
    service.close()
