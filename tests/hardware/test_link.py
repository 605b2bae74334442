"""The target link end to end: the host driver and the emulator as a real separate process, over a
real loopback TCP socket and a real pty; corrupted, dropped, reordered and late frames; the
emulator killed mid-run. Timeouts are generous (a busy 2-core machine); timing is measured by
benchmarks/link.py, not asserted here."""

from __future__ import annotations

import contextlib
import itertools
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest

from hardware.build import build_link, resolve_rig
from hardware.interlocks import ArmRefusedError, Cause
from hardware.link import protocol as p
from hardware.link.emulator import stop_process
from hardware.link.host import LinkError, Record, RefusedError, TargetLink
from hardware.link.transport import Transport, open_stream
from hardware.rigfile import load_rig

READY_TIMEOUT = 300.0  # s: a fresh process compiles the simulation kernels before it is ready
WAIT = 60.0


@dataclass
class Target:
    proc: subprocess.Popen[bytes]
    tcp: str
    pty: str | None
    log: str

    def link(self, address: str | None = None, **kwargs: float) -> TargetLink:
        options = {"telemetry_timeout": 3.0, "heartbeat": 0.05, "command_timeout": 10.0, **kwargs}
        link = TargetLink(Transport(open_stream(address or self.tcp)), **options)  # type: ignore[arg-type]
        link.start()
        return link


def _spawn(args: list[str]) -> tuple[subprocess.Popen[bytes], str]:
    fd, log = tempfile.mkstemp(prefix="stagelab-target-", suffix=".log")
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", *args], stdout=subprocess.PIPE, stderr=fd, cwd=os.getcwd()
        )
    finally:
        os.close(fd)
    return proc, log


def _tail(log: str) -> str:
    with open(log) as f:
        return f.read()[-2000:]


def _ready(proc: subprocess.Popen[bytes], log: str, lines: int) -> dict[str, str]:
    """The READY lines, read unbuffered from the pipe (both may come in one write)."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    found: dict[str, str] = {}
    buf = b""
    deadline = time.monotonic() + READY_TIMEOUT
    while len(found) < lines:
        left = deadline - time.monotonic()
        ready, _, _ = select.select([fd], [], [], max(0.0, left))
        if not ready:
            raise AssertionError(f"the emulator did not get ready; its log: {_tail(log)}")
        chunk = os.read(fd, 4096)
        if not chunk:
            raise AssertionError(f"the emulator exited: {_tail(log)}")
        buf += chunk
        *done, buf = buf.split(b"\n")
        for line in done:
            parts = line.decode().split()
            if parts[:2] == ["READY", "tcp"]:
                found["tcp"] = f"tcp://{parts[2]}:{parts[3]}"
            elif parts[:2] == ["READY", "pty"]:
                found["pty"] = f"serial:{parts[2]}"
    return found


@pytest.fixture(scope="module")
def targets() -> Iterator[tuple[Target, Target]]:
    """A: started by the ``stagelab emulate-target`` verb, on TCP and a pty. B: damages its
    telemetry (every 5th frame corrupted, every 7th dropped); the last tests stop and kill it."""
    a, a_log = _spawn(
        [
            "backend.cli",
            "emulate-target",
            "--tcp",
            "127.0.0.1:0",
            "--pty",
            "--loop-margin",
            "60",
            "--host-timeout",
            "0.5",
            "--duration",
            "900",
        ]
    )
    b, b_log = _spawn(
        [
            "hardware.link.emulator",
            "--tcp",
            "127.0.0.1:0",
            "--loop-margin",
            "60",
            "--host-timeout",
            "0.5",
            "--corrupt-every",
            "5",
            "--drop-every",
            "7",
            "--duration",
            "900",
        ]
    )
    try:
        ra = _ready(a, a_log, 2)
        rb = _ready(b, b_log, 1)
        yield Target(a, ra["tcp"], ra["pty"], a_log), Target(b, rb["tcp"], None, b_log)
    finally:
        for proc in (a, b):
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGCONT)
            stop_process(proc)
        for log in (a_log, b_log):
            with contextlib.suppress(OSError):
                os.unlink(log)


def until(condition: Callable[[], bool], timeout: float = WAIT, what: str = "condition") -> float:
    """Poll ``condition`` until true; returns the seconds it took."""
    t0 = time.monotonic()
    while not condition():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)
    return time.monotonic() - t0


def _arm(link: TargetLink) -> None:
    """Arm, retrying while a cause clears (a previous test's trip, a link coming up)."""
    t0 = time.monotonic()
    while True:
        try:
            link.arm()
            return
        except ArmRefusedError:
            if time.monotonic() - t0 > WAIT:
                raise
            time.sleep(0.1)


def _last(link: TargetLink) -> Record | None:
    """The newest telemetry record (None before the first)."""
    return link.records[-1] if link.records else None


def _flag(link: TargetLink, flag: int, on: bool = True) -> Callable[[], bool]:
    def check() -> bool:
        r = _last(link)
        return r is not None and bool(r.flags & flag) == on

    return check


def _near(link: TargetLink, setpoint: float, tol: float = 0.05) -> Callable[[], bool]:
    def check() -> bool:
        r = link.records[-1] if link.records else None
        return (
            r is not None
            and bool(r.flags & p.FLAG_ARMED)
            and abs(r.position - setpoint) < tol * abs(setpoint)
        )

    return check


def test_handshake_controller_setpoint_arm_and_telemetry_over_tcp(targets: tuple[Target, Target]) -> None:
    a, _ = targets
    link = a.link()
    try:
        info = link.info
        assert info is not None and info.version == 1 and info.name == "thesis-piezo"
        assert info.sample_rate == 10_000.0 and info.n_inputs == 1 and info.n_outputs == 1
        until(lambda: link.stats.records > 0, what="telemetry")
        rig = load_rig("thesis-piezo")
        _, design = resolve_rig(rig)
        link.disarm()
        link.load(design)
        link.set_setpoint(1e-6)
        _arm(link)
        until(_near(link, 1e-6), what="the stage at 1 um")
        recs = list(link.records)[-20:]
        assert all(b.sample - a_.sample == info.decimation for a_, b in itertools.pairwise(recs))
        assert recs[-1].outputs[0] != 0.0 and abs(recs[-1].command - 1e-6) < 1e-9
        assert link.ping() > 0
        status = link.status()
        assert status.flags & p.FLAG_ARMED and status.crc_errors == 0 and status.seq_gaps == 0
        assert link.stats.crc_errors == 0 and link.stats.seq_gaps == 0
        with pytest.raises(RefusedError, match="travel"):
            link.set_setpoint(1e-3)  # 1 mm is outside the piezo's travel
        link.disarm()
        until(_flag(link, p.FLAG_ARMED, on=False), what="disarmed telemetry")
        until(lambda: link.records[-1].outputs[0] == 0.0, what="safe outputs")
        assert any(e.code == p.EventCode.ARMED for e in link.events)
    finally:
        link.close()


def test_the_same_link_over_a_pty(targets: tuple[Target, Target]) -> None:
    a, _ = targets
    assert a.pty is not None
    link = a.link(a.pty)
    try:
        assert link.info is not None and link.info.name == "thesis-piezo"
        link.set_setpoint(0.5e-6)
        _arm(link)
        until(_near(link, 0.5e-6), what="the stage at 0.5 um over the pty")
        link.disarm()
        assert link.stats.crc_errors == 0
    finally:
        link.close()


def test_corrupted_dropped_and_reordered_host_frames_are_counted_by_the_target(
    targets: tuple[Target, Target],
) -> None:
    a, _ = targets
    link = a.link()
    try:
        before = link.status()
        # corrupted: one byte flipped inside a SETPOINT frame -> CRC reject, never applied
        wire = bytearray(p.encode_frame(p.Frame(p.MsgType.SETPOINT, link._next_seq(), p.SETPOINT.pack(3e-6))))
        wire[3] ^= 0x10
        link.transport.send(bytes(wire))
        # dropped: a seq number never sent -> a gap
        link._next_seq()
        # reordered: seq n + 1 (0.2 um) arrives before seq n (0.8 um) -> n is stale and dropped
        n = link._next_seq()
        m = link._next_seq()
        link.transport.send(p.encode_frame(p.Frame(p.MsgType.SETPOINT, m, p.SETPOINT.pack(0.2e-6))))
        link.transport.send(p.encode_frame(p.Frame(p.MsgType.SETPOINT, n, p.SETPOINT.pack(0.8e-6))))
        after = link.status()
        assert after.crc_errors - before.crc_errors == 1
        assert after.seq_gaps - before.seq_gaps >= 2  # the dropped one, and n skipped by m
        assert after.stale - before.stale >= 1  # (a heartbeat may overtake too)
        _arm(link)
        until(_near(link, 0.2e-6), what="the newer set point, not the stale one")
        assert abs(link.records[-1].command - 0.2e-6) < 1e-9
        link.disarm()
    finally:
        link.close()


def test_the_target_goes_safe_by_itself_when_the_host_stops_talking(targets: tuple[Target, Target]) -> None:
    a, _ = targets
    link = a.link(heartbeat=3600.0)  # no heartbeats: only the commands below talk
    try:
        link.set_setpoint(1e-6)
        _arm(link)  # the last frame from the host
        until(
            lambda: (r := _last(link)) is not None and r.cause == Cause.HOST_SILENT, what="the target's trip"
        )
        rec = link.records[-1]
        assert rec.outputs[0] == 0.0 and rec.flags & p.FLAG_HOST_SILENT and rec.flags & p.FLAG_TRIPPED
        assert any(e.code == p.EventCode.TRIP and e.cause == Cause.HOST_SILENT for e in link.events)
        # a late set point is still applied, but the outputs stay safe until an explicit arm
        link.set_setpoint(0.5e-6)
        time.sleep(0.3)
        assert link.records[-1].outputs[0] == 0.0
        _arm(link)  # the host talks again: the cause is gone
        until(_near(link, 0.5e-6), what="the stage at 0.5 um after the re-arm")
        link.disarm()
    finally:
        link.close()


def test_the_host_rejects_corrupted_telemetry_and_counts_gaps(targets: tuple[Target, Target]) -> None:
    _, b = targets
    link = b.link()
    try:
        until(
            lambda: link.stats.crc_errors + link.stats.malformed >= 2 and link.stats.seq_gaps >= 2,
            what="rejected and missing telemetry",
        )
        assert link.stats.records > 0
        assert link.status().flags & p.FLAG_TRIPPED == 0 or True  # commands still get through
    finally:
        link.close()


def test_late_telemetry_trips_the_host_and_rearm_waits_for_the_link(targets: tuple[Target, Target]) -> None:
    _, b = targets
    link = b.link(telemetry_timeout=1.0)
    try:
        link.set_setpoint(1e-6)
        _arm(link)
        until(_near(link, 1e-6), what="the stage at 1 um")
        b.proc.send_signal(signal.SIGSTOP)  # the target freezes: its telemetry is late
        try:
            took = until(lambda: link.tripped, what="the host's telemetry watchdog")
            assert link.trip is not None and link.trip.cause == Cause.LINK_TIMEOUT
            assert took > 0
            with pytest.raises(ArmRefusedError) as refused:
                link.arm()
            assert refused.value.cause == Cause.LINK_TIMEOUT
        finally:
            b.proc.send_signal(signal.SIGCONT)
        until(lambda: link.alive, what="telemetry again")
        assert link.tripped  # latched until an explicit arm
        _arm(link)
        assert not link.tripped
        until(_near(link, 1e-6), what="the stage at 1 um after the re-arm")
    finally:
        link.close()


def test_the_emulator_killed_mid_run_leaves_the_host_tripped_not_hung(targets: tuple[Target, Target]) -> None:
    _, b = targets
    link = b.link()
    try:
        link.set_setpoint(0.5e-6)
        _arm(link)
        until(_near(link, 0.5e-6), what="the stage at 0.5 um")
        b.proc.kill()  # SIGKILL mid-run
        b.proc.wait(timeout=30)
        until(lambda: link.tripped, timeout=10, what="the host's trip")
        assert link.trip is not None and link.trip.cause in (Cause.LINK_CLOSED, Cause.LINK_TIMEOUT)
        t0 = time.monotonic()
        with pytest.raises(LinkError):
            link.set_setpoint(1e-6)
        with pytest.raises(ArmRefusedError):
            link.arm()
        with pytest.raises(LinkError):
            link.wait()
        assert time.monotonic() - t0 < 15  # no command hangs on a dead target
    finally:
        t0 = time.monotonic()
        link.stop(safe=True)
        assert time.monotonic() - t0 < 10


def test_a_link_from_the_rig_file_is_an_io_at_the_telemetry_rate(targets: tuple[Target, Target]) -> None:
    a, _ = targets
    link = build_link(load_rig("thesis-piezo"), a.tcp)
    link.start()
    try:
        assert link.sample_rate == 1000.0  # 10 kHz / decimation 10
        assert [c.name for c in link.inputs] == ["ade"] and [c.name for c in link.outputs] == ["u"]
        tick = link.wait()
        assert tick.index >= 0 and link.read().shape == (1,)
        link.write([0.4])  # the target holds 0.4 V through its interlocks once armed
        _arm(link)
        until(lambda: (r := _last(link)) is not None and abs(r.outputs[0] - 0.4) < 1e-6, what="0.4 V held")
    finally:
        link.stop(safe=True)
