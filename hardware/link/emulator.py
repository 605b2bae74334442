"""The target emulator: a separate process that plays the real-time target over the target link.

It runs a rig's simulated plant (:class:`~hardware.simdaq.SimulatedDaq`) with the controllers and
the interlocks of :class:`~hardware.station.Station`, sample by sample at the rig's rate (10 kHz for
``thesis-piezo``), paced against the wall clock in blocks, and speaks the protocol of
docs/target-link.md over TCP or a pty. It goes safe on its own (``HOST_SILENT``) when no frame came
from the host for ``host_timeout``; an arm is refused until the host talks again.

Run it as ``stagelab emulate-target --tcp 127.0.0.1:0`` or ``python -m hardware.link.emulator --pty``;
it prints ``READY tcp HOST PORT`` and/or ``READY pty /dev/pts/N`` (one line each, both when given
``--tcp`` and ``--pty``) once its kernels are compiled and it accepts a host.
``--corrupt-every N`` and ``--drop-every N`` damage its outgoing frames, for tests of the host.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import math
import os
import queue
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hardware.build import build_station, simulated_io
from hardware.interlocks import ArmRefusedError, Cause, Trip
from hardware.link import protocol as p
from hardware.link.transport import FdStream, LinkClosedError, SocketStream, Transport, set_raw
from hardware.rigfile import ConfigError, RigFile, load_rig
from hardware.station import Sample
from simulation.compiled import ControllerImage


@dataclass
class _Connection:
    """One host connection: its transport and its own receive counters."""

    transport: Transport
    decoder: p.Decoder
    rx: p.SeqTracker
    tx_seq: int = 0


@dataclass
class Faults:
    """Damage to outgoing telemetry: every ``corrupt_every``-th TELEMETRY frame is corrupted, every
    ``drop_every``-th is not sent (0: never); replies and events are left intact."""

    corrupt_every: int = 0
    drop_every: int = 0


class TargetEmulator:
    """The emulated target (see the module docstring).

    Parameters
    ----------
    rig : RigFile
        The rig whose plant, channels, limits and default controller the target has.
    host_timeout : float, optional
        Seconds without a host frame before going safe (default: the rig's ``io.target``).
    faults : Faults, optional
        Damage to outgoing frames.
    """

    def __init__(
        self, rig: RigFile, *, host_timeout: float | None = None, faults: Faults | None = None
    ) -> None:
        self.rig = rig
        t = rig.io.target
        self.rate = rig.sample_rate
        self.block = t.block
        self.host_timeout = t.host_timeout if host_timeout is None else host_timeout
        self.decimation = t.decimation
        self.records_per_frame = t.records
        self.faults = faults or Faults()
        self.daq = simulated_io(rig, realtime=False)
        self.station = build_station(rig, self.daq)
        self.station.interlocks.on_trip = self._on_trip
        self.station.interlocks.add_condition(
            Cause.HOST_SILENT, lambda: "the host is silent" if self.host_silent else None
        )
        self.stop_event = threading.Event()
        # queue.Queue, not SimpleQueue: its timed get returns on time when a signal (SIGTERM) arrives
        self._inbox: queue.Queue[p.Frame] = queue.Queue()
        self._events: queue.SimpleQueue[p.Event] = queue.SimpleQueue()
        self._active: _Connection | None = None
        self.rx_frames = 0
        self._tx_count = 0
        self._telemetry_count = 0
        self._tx_lock = threading.Lock()
        self._last_rx = time.monotonic()
        self._host_seen = False
        self.host_silent = False
        self._buffer: list[list[float]] = []
        self._first = 0
        self.overruns = 0
        self.max_lateness = 0.0

    # ---- sending ---------------------------------------------------------------------------------

    def _send(self, mtype: int, payload: bytes) -> None:
        """Number, encode and queue one frame to the active connection (under one lock, so frames
        from the I/O thread and the loop leave in the order of their sequence numbers)."""
        with self._tx_lock:
            conn = self._active
            self._tx_count += 1
            if conn is None:
                return
            seq = conn.tx_seq
            conn.tx_seq = (seq + 1) & 0xFFFF
            f = self.faults
            telemetry = mtype == p.MsgType.TELEMETRY
            if telemetry:
                self._telemetry_count += 1
            n = self._telemetry_count
            if telemetry and f.drop_every and n % f.drop_every == 0:
                return
            data = p.encode_frame(p.Frame(mtype, seq, payload))
            if telemetry and f.corrupt_every and n % f.corrupt_every == 0:
                i = len(data) // 2
                flipped = data[i] ^ 0x55 or data[i] ^ 0xAA
                data = data[:i] + bytes([flipped]) + data[i + 1 :]
            conn.transport.send(data)

    def _ack(self, frame: p.Frame, status: p.AckStatus, cause: int = 0, text: str = "") -> None:
        self._send(p.MsgType.ACK, p.Ack(frame.seq, status, cause, text).encode())

    def _flags(self) -> int:
        il = self.station.interlocks
        return (
            (p.FLAG_ARMED if il.armed else 0)
            | (p.FLAG_TRIPPED if il.tripped else 0)
            | (p.FLAG_HOST_SILENT if self.host_silent else 0)
        )

    def _on_trip(self, trip: Trip) -> None:
        names = self.station.interlocks.config.output_names + self.station.interlocks.config.input_names
        channel = names.index(trip.channel) if trip.channel in names else -1
        value = trip.value if math.isfinite(trip.value) else math.nan
        self._events.put(p.Event(trip.sample, p.EventCode.TRIP, int(trip.cause), channel, value, trip.detail))

    def info(self) -> p.TargetInfo:
        """What HELLO_ACK says."""
        return p.TargetInfo(
            p.VERSION,
            len(self.daq.inputs),
            len(self.daq.outputs),
            0,
            self.rate,
            round(self.host_timeout * 1000),
            self.decimation,
            self.records_per_frame,
            self.block,
            self.rig.id,
        )

    def status(self) -> p.Status:
        """The STATUS reply."""
        trip = self.station.interlocks.trip
        c = self._active
        return p.Status(
            max(self.daq.samples, 0),
            self._flags(),
            int(trip.cause) if trip else 0,
            self.rx_frames,
            c.decoder.crc_errors if c else 0,
            c.decoder.malformed if c else 0,
            c.rx.gaps if c else 0,
            c.rx.stale if c else 0,
            self._tx_count,
            c.transport.dropped if c else 0,
        )

    # ---- receiving (I/O thread) ------------------------------------------------------------------

    def serve(self, transport: Transport) -> None:
        """Read frames from ``transport`` until it closes: the I/O thread of one connection. Each
        connection has its own receive counters; replies and telemetry go to the connection that
        last sent a valid frame."""
        conn = _Connection(transport, p.Decoder(), p.SeqTracker())
        if self._active is None:
            self._active = conn
        while not self.stop_event.is_set():
            try:
                data = transport.read(0.05)
            except LinkClosedError:
                break
            for frame in conn.decoder.feed(data):
                self._receive(conn, frame)
        if self._active is conn:
            self._active = None
        transport.close()

    def _receive(self, conn: _Connection, frame: p.Frame) -> None:
        self.rx_frames += 1
        self._active = conn
        if frame.version != p.VERSION:
            self._ack(frame, p.AckStatus.BAD_VERSION, 0, f"this target speaks version {p.VERSION}")
            return
        if frame.type == p.MsgType.HELLO:
            conn.rx.reset()
        if not conn.rx.accept(frame.seq):
            return
        self._last_rx = time.monotonic()
        self._host_seen = True
        if frame.type == p.MsgType.HELLO:
            self._send(p.MsgType.HELLO_ACK, self.info().encode())
            self._events.put(p.Event(max(self.daq.samples, 0), p.EventCode.HOST, text="host said hello"))
        elif frame.type == p.MsgType.PING:
            echo = frame.payload[:4] if len(frame.payload) >= 4 else b"\0\0\0\0"
            self._send(p.MsgType.PONG, echo + p.PING.pack(max(self.daq.samples, 0) & 0xFFFFFFFF))
        else:
            self._inbox.put(frame)

    # ---- the real-time loop (main thread) --------------------------------------------------------

    def _apply(self, frame: p.Frame) -> None:
        st = self.station
        t = frame.type
        try:
            if t == p.MsgType.LOAD:
                st.load(p.decode_image(frame.payload))
                self._events.put(p.Event(self.daq.samples, p.EventCode.CONTROLLER, text="controller loaded"))
            elif t == p.MsgType.SETPOINT:
                (r,) = p.SETPOINT.unpack_from(frame.payload)
                travel = self.rig.interlocks.travel
                if not math.isfinite(r) or (travel is not None and not travel[0] <= r <= travel[1]):
                    self._ack(
                        frame, p.AckStatus.REFUSED, int(Cause.TRAVEL), f"set point {r} m outside the travel"
                    )
                    return
                st.set_setpoint(r)
            elif t == p.MsgType.ARM:
                try:
                    st.arm()
                except ArmRefusedError as e:
                    self._ack(frame, p.AckStatus.REFUSED, int(e.cause), e.detail)
                    return
                self._events.put(p.Event(self.daq.samples, p.EventCode.ARMED))
            elif t == p.MsgType.DISARM:
                st.disarm()
                self._events.put(p.Event(self.daq.samples, p.EventCode.DISARMED))
            elif t == p.MsgType.ESTOP:
                st.estop()
            elif t == p.MsgType.GET_STATUS:
                self._send(p.MsgType.STATUS, self.status().encode())
                return
            elif t == p.MsgType.TELEMETRY_CONFIG:
                dec, rec = p.TELEMETRY_CONFIG.unpack_from(frame.payload)
                if not (dec >= 1 and 1 <= rec <= 64):
                    raise ValueError("decimation >= 1 and 1 <= records <= 64")
                self.decimation, self.records_per_frame = int(dec), int(rec)
                self._buffer = []
            elif t == p.MsgType.OUTPUTS:
                n = frame.payload[0]
                volts = np.frombuffer(frame.payload[1 : 1 + 4 * n], dtype="<f4").astype(np.float64)
                if volts.shape != (len(self.daq.outputs),) or not np.all(np.isfinite(volts)):
                    raise ValueError(f"outputs: expected {len(self.daq.outputs)} finite volts")
                st.load(ControllerImage.hold(st.channels.plant_inputs(volts)))
            else:
                self._ack(frame, p.AckStatus.UNKNOWN_TYPE, 0, f"unknown message type 0x{t:02x}")
                return
        except (ValueError, IndexError, struct.error) as e:
            self._ack(frame, p.AckStatus.MALFORMED, 0, str(e))
            return
        self._ack(frame, p.AckStatus.OK)

    def _watch_host(self) -> None:
        silent = time.monotonic() - self._last_rx > self.host_timeout
        if silent and self._host_seen and not self.host_silent:
            self.host_silent = True
            if self.station.interlocks.armed:
                self.station.interlocks.trip_now(
                    Cause.HOST_SILENT, f"no frame from the host for {self.host_timeout * 1e3:.0f} ms"
                )
        elif not silent and self.host_silent:
            self.host_silent = False

    def _record(self, s: Sample) -> None:
        if s.index % self.decimation:
            return
        if not self._buffer:
            self._first = s.index
        self._buffer.append([s.position, s.command, s.model_position, *s.outputs, *s.inputs])
        if len(self._buffer) >= self.records_per_frame:
            records = np.array(self._buffer, dtype=np.float64)
            self._buffer = []
            trip = self.station.interlocks.trip
            tel = p.Telemetry(
                self._first, self.decimation, self._flags(), int(trip.cause) if trip else 0, records
            )
            self._send(p.MsgType.TELEMETRY, tel.encode())

    def warm_up(self) -> None:
        """Start the station and run one block disarmed: the first samples compile the simulation
        kernels (seconds), which must not count as a late block."""
        self.station.start()
        for _ in range(self.block + 1):
            self.station.step()

    def run(self, duration: float | None = None) -> None:
        """The paced loop: commands at block boundaries, then ``block`` samples, until stopped."""
        st = self.station
        if self.daq.tick.index < 0:
            self.warm_up()
        period = self.block / self.rate
        t0 = time.monotonic()
        end = math.inf if duration is None else t0 + duration
        k = 0
        while not self.stop_event.is_set() and time.monotonic() < end:
            deadline = t0 + k * period
            while (wait := deadline - time.monotonic()) > 0:  # between blocks: serve commands at once
                try:
                    self._apply(self._inbox.get(timeout=wait))
                except queue.Empty:
                    break
            lateness = max(0.0, time.monotonic() - deadline)
            self.max_lateness = max(self.max_lateness, lateness)
            while True:
                try:
                    self._apply(self._inbox.get_nowait())
                except queue.Empty:
                    break
            self._watch_host()
            for i in range(self.block):
                self._record(st.step(lateness if i == 0 else 0.0))
            while True:
                try:
                    self._send(p.MsgType.EVENT, self._events.get_nowait().encode())
                except queue.Empty:
                    break
            k += 1
            if time.monotonic() > t0 + (k + 50) * period:  # far behind (suspended): re-anchor
                self.overruns += 1
                t0, k = time.monotonic(), 0
        st.stop()


def _listen_tcp(emulator: TargetEmulator, host: str, port: int) -> tuple[socket.socket, int]:
    server = socket.create_server((host, port))
    server.settimeout(0.2)

    def accept_loop() -> None:
        while not emulator.stop_event.is_set():
            try:
                conn, _ = server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.settimeout(None)
            threading.Thread(
                target=emulator.serve, args=(Transport(SocketStream(conn)),), name="target-io", daemon=True
            ).start()

    threading.Thread(target=accept_loop, name="target-accept", daemon=True).start()
    return server, int(server.getsockname()[1])


def serve(
    rig: str = "thesis-piezo",
    tcp: str | None = None,
    pty: bool = False,
    host_timeout: float | None = None,
    loop_margin: float | None = None,
    duration: float | None = None,
    faults: Faults | None = None,
) -> int:
    """Run an emulated target until SIGTERM/SIGINT (or ``duration`` s); the ``emulate-target`` verb."""
    try:
        config = load_rig(rig)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if loop_margin is not None:
        config = config.model_copy(
            update={"interlocks": config.interlocks.model_copy(update={"loop_margin": loop_margin})}
        )
    emulator = TargetEmulator(config, host_timeout=host_timeout, faults=faults)
    sys.setswitchinterval(2e-4)  # let the I/O thread answer within a fraction of a block
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: emulator.stop_event.set())
    faulthandler.register(signal.SIGUSR1)  # kill -USR1 dumps every thread's stack to stderr
    emulator.warm_up()
    server: socket.socket | None = None
    slave = -1
    ready = []
    if tcp is not None or not pty:
        host, _, port = (tcp or "127.0.0.1:7700").rpartition(":")
        try:
            server, bound = _listen_tcp(emulator, host or "127.0.0.1", int(port))
        except (OSError, ValueError) as e:
            print(f"error: --tcp: cannot listen on {tcp}: {e}", file=sys.stderr)
            return 2
        ready.append(f"READY tcp {host or '127.0.0.1'} {bound}")
    if pty:
        master, slave = os.openpty()
        set_raw(slave)
        threading.Thread(
            target=emulator.serve, args=(Transport(FdStream(master)),), name="target-io", daemon=True
        ).start()
        ready.append(f"READY pty {os.ttyname(slave)}")
    print("\n".join(ready), flush=True)
    try:
        emulator.run(duration)
    finally:
        emulator.stop_event.set()
        if server is not None:
            server.close()
        if slave >= 0:
            with contextlib.suppress(OSError):
                os.close(slave)
    return 0


def stop_process(proc: subprocess.Popen[bytes], timeout: float = 10.0) -> None:
    """Stop an emulator started as a child process: SIGTERM, SIGKILL after ``timeout`` s, close its pipe."""
    proc.terminate()
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hardware.link.emulator``: see :func:`serve`."""
    parser = argparse.ArgumentParser(prog="python -m hardware.link.emulator", description=__doc__)
    parser.add_argument("--tcp", default=None, help="listen on HOST:PORT (port 0: any free port)")
    parser.add_argument("--pty", action="store_true", help="also (or only) open a pty, print its path")
    parser.add_argument("--rig", default="thesis-piezo", help="built-in rig name or rig TOML path")
    parser.add_argument("--host-timeout", type=float, default=None, help="s without a host frame -> safe")
    parser.add_argument("--loop-margin", type=float, default=None, help="s a block may be late")
    parser.add_argument("--duration", type=float, default=None, help="exit after this many s")
    parser.add_argument("--corrupt-every", type=int, default=0, help="corrupt every n-th outgoing frame")
    parser.add_argument("--drop-every", type=int, default=0, help="drop every n-th outgoing frame")
    a = parser.parse_args(argv)
    return serve(
        a.rig, a.tcp, a.pty, a.host_timeout, a.loop_margin, a.duration, Faults(a.corrupt_every, a.drop_every)
    )


if __name__ == "__main__":
    sys.exit(main())
