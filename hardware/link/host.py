"""TargetLink: the host's driver of a real-time target (the C6416 DSP, a microcontroller, or the
emulator), over TCP or a serial port; the protocol is docs/target-link.md.

The host sends controller images, set points, arm/disarm and heartbeats; the target runs the fast
loop and streams decimated telemetry and events. A reader thread decodes what arrives; a heartbeat
thread pings the target every ``heartbeat`` s and trips the host (``LINK_TIMEOUT``) when no telemetry
came for ``telemetry_timeout`` s; a closed link trips it at once (``LINK_CLOSED``). Every command
waits at most ``command_timeout`` s for its ACK, so nothing hangs when the target dies. A host trip
latches until :meth:`TargetLink.arm`, which is refused while the link is down.

A TargetLink is also an :class:`~hardware.io.Io` at the telemetry rate: :meth:`wait` waits for the
next telemetry record, :meth:`read` returns its input volts, :meth:`write` makes the target hold
the given output volts (through its interlocks).
"""

from __future__ import annotations

import collections
import contextlib
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from hardware.interlocks import ArmRefusedError, Cause, Trip
from hardware.io import FloatArray, InputChannel, IoError, OutputChannel, Tick, check_write
from hardware.link import protocol as p
from hardware.link.transport import LinkClosedError, Transport, open_stream
from simulation.compiled import ControllerImage
from simulation.controllers.base import ControllerDesign


class LinkError(IoError):
    """A command the target did not acknowledge in time, or a link that is down."""


class RefusedError(LinkError):
    """A command the target refused (other than ARM, which raises ArmRefusedError); ``cause`` says why."""

    def __init__(self, cause: Cause, detail: str) -> None:
        super().__init__(f"{cause.name.lower()}: {detail}")
        self.cause = cause
        self.detail = detail


@dataclass(frozen=True)
class Record:
    """One telemetry record: sample index, position, command and model position (m), output and
    input volts, the target's flags and the cause of its latched trip (0: none)."""

    sample: int
    position: float
    command: float
    model_position: float
    outputs: FloatArray
    inputs: FloatArray
    flags: int
    cause: int = 0


@dataclass
class LinkStats:
    """Host-side counters of the link."""

    rx_frames: int = 0
    tx_frames: int = 0
    telemetry_frames: int = 0
    records: int = 0
    events: int = 0
    crc_errors: int = 0
    malformed: int = 0
    seq_gaps: int = 0
    stale: int = 0
    acks_missing: int = 0
    round_trips: collections.deque[float] = field(default_factory=lambda: collections.deque(maxlen=10000))

    def as_dict(self) -> dict[str, float]:
        """Counters, and round-trip p50/p99 in s."""
        rt = np.array(self.round_trips) if self.round_trips else np.full(1, math.nan)
        return {
            **{k: float(v) for k, v in vars(self).items() if isinstance(v, int)},
            "round_trip_p50": float(np.percentile(rt, 50)),
            "round_trip_p99": float(np.percentile(rt, 99)),
        }


class _Pending:
    def __init__(self, echo: bytes = b"") -> None:
        self.done = threading.Event()
        self.frame: p.Frame | None = None
        self.echo = echo


class TargetLink:
    """Host driver of a target (see the module docstring).

    Parameters
    ----------
    transport : Transport or None
        An open byte transport to the target; None: open ``address`` at :meth:`start`.
    telemetry_timeout : float
        Seconds without telemetry before the host trips.
    heartbeat : float
        Seconds between heartbeats (PING); keep it well below the target's host timeout.
    command_timeout : float
        Seconds a command waits for its ACK.
    inputs, outputs : tuple, optional
        Channel descriptions (default: named after the target's counts).
    address : str
        ``tcp://HOST:PORT`` or ``serial:/dev/ttyXXX``, used when ``transport`` is None.
    baudrate : int
        Serial baud rate.
    """

    def __init__(
        self,
        transport: Transport | None = None,
        *,
        telemetry_timeout: float = 0.5,
        heartbeat: float = 0.05,
        command_timeout: float = 1.0,
        inputs: tuple[InputChannel, ...] | None = None,
        outputs: tuple[OutputChannel, ...] | None = None,
        address: str | None = None,
        baudrate: int = 921600,
    ) -> None:
        if transport is None and address is None:
            raise ValueError("transport or address: one is needed")
        self._transport = transport
        self.address = address
        self.baudrate = baudrate
        self.telemetry_timeout = float(telemetry_timeout)
        self.heartbeat = float(heartbeat)
        self.command_timeout = float(command_timeout)
        self._inputs = inputs
        self._outputs = outputs
        self.info: p.TargetInfo | None = None
        self.stats = LinkStats()
        self.trip: Trip | None = None
        self.events: collections.deque[p.Event] = collections.deque(maxlen=1000)
        self.records: collections.deque[Record] = collections.deque(maxlen=100_000)
        self.latest_status: p.Status | None = None
        self.on_record: Callable[[Record], None] | None = None
        self.on_trip: Callable[[Trip], None] | None = None
        self._decoder = p.Decoder()
        self._rx = p.SeqTracker()
        self._seq = 0
        self._seq_lock = threading.Lock()
        self._pending: dict[int, _Pending] = {}
        self._pending_lock = threading.Lock()
        self._stop = threading.Event()
        self._record_ready = threading.Condition()
        self._read_pos = 0
        self._last_telemetry = time.monotonic()
        self._threads: list[threading.Thread] = []
        self._closed_reason: str | None = None
        self._last_record: Record | None = None

    @property
    def transport(self) -> Transport:
        """The open transport; raises LinkError before :meth:`start`."""
        if self._transport is None:
            raise LinkError("the link is not connected")
        return self._transport

    # ---- Io --------------------------------------------------------------------------------------

    @property
    def inputs(self) -> tuple[InputChannel, ...]:
        """The target's inputs."""
        if self._inputs is not None:
            return self._inputs
        n = self.info.n_inputs if self.info else 0
        return tuple(InputChannel(f"in{i}", f"ai{i}") for i in range(n))

    @property
    def outputs(self) -> tuple[OutputChannel, ...]:
        """The target's outputs."""
        if self._outputs is not None:
            return self._outputs
        n = self.info.n_outputs if self.info else 0
        return tuple(OutputChannel(f"out{i}", f"ao{i}") for i in range(n))

    @property
    def sample_rate(self) -> float:
        """Telemetry record rate in Hz (the target's rate over the decimation)."""
        if self.info is None:
            return math.nan
        return self.info.sample_rate / self.info.decimation

    def start(self) -> None:
        """Connect (if built from a rig), start the threads and say HELLO."""
        if self._transport is None:
            assert self.address is not None
            self._transport = Transport(open_stream(self.address, self.baudrate))
        self._stop.clear()
        self._last_telemetry = time.monotonic()
        for target, name in ((self._read_loop, "link-reader"), (self._heartbeat_loop, "link-heartbeat")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        self.hello()

    def wait(self) -> Tick:
        """Wait for the next telemetry record (at most ``telemetry_timeout``)."""
        deadline = time.monotonic() + self.telemetry_timeout
        with self._record_ready:
            if self._closed_reason is not None:
                raise LinkError(self._closed_reason)
            while self._read_pos >= self.stats.records:
                left = deadline - time.monotonic()
                if left <= 0 or self._closed_reason is not None:
                    raise LinkError(self._closed_reason or "no telemetry within the timeout")
                self._record_ready.wait(left)
            self._read_pos = self.stats.records
        rec = self._last_record
        assert rec is not None
        rate = self.info.sample_rate if self.info else 1.0
        return Tick(rec.sample, rec.sample / rate)

    def read(self) -> FloatArray:
        """Input volts of the latest telemetry record."""
        rec = self._last_record
        if rec is None:
            raise LinkError("no telemetry received yet")
        return rec.inputs.copy()

    def write(self, volts: npt.ArrayLike) -> None:
        """Make the target hold these output volts (its interlocks still apply)."""
        v = check_write(self.outputs, volts)
        payload = bytes([v.shape[0]]) + np.asarray(v, dtype="<f4").tobytes()
        self._command(p.MsgType.OUTPUTS, payload)

    def stop(self, *, safe: bool) -> None:
        """Disarm the target (with ``safe``; best effort) and close the link."""
        if safe and self._closed_reason is None:
            with contextlib.suppress(LinkError, ArmRefusedError):
                self.disarm()
        self.close()

    # ---- commands --------------------------------------------------------------------------------

    def _next_seq(self) -> int:
        with self._seq_lock:
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFF
            return seq

    def send(self, mtype: int, payload: bytes = b"") -> int:
        """Send one frame now; returns its seq (no ACK awaited)."""
        seq = self._next_seq()
        self.transport.send(p.encode_frame(p.Frame(mtype, seq, payload)))
        self.stats.tx_frames += 1
        return seq

    def _request(self, mtype: int, payload: bytes, reply: int) -> p.Frame:
        if self._closed_reason is not None:
            raise LinkError(f"the link is down: {self._closed_reason}")
        pending = _Pending(payload[:4] if mtype == p.MsgType.PING else b"")
        seq = self._next_seq()
        with self._pending_lock:
            self._pending[(reply << 16) | seq] = pending
        t0 = time.monotonic()
        self.transport.send(p.encode_frame(p.Frame(mtype, seq, payload)))
        self.stats.tx_frames += 1
        ok = pending.done.wait(self.command_timeout)
        with self._pending_lock:
            self._pending.pop((reply << 16) | seq, None)
        if not ok or pending.frame is None:
            self.stats.acks_missing += 1
            reason = (
                self._closed_reason or f"no reply to {p.MsgType(mtype).name} within {self.command_timeout} s"
            )
            raise LinkError(reason)
        self.stats.round_trips.append(time.monotonic() - t0)
        return pending.frame

    def _command(self, mtype: int, payload: bytes = b"") -> p.Ack:
        ack = p.Ack.decode(self._request(mtype, payload, p.MsgType.ACK).payload)
        if ack.status == p.AckStatus.REFUSED:
            cause = Cause(ack.cause) if ack.cause in Cause._value2member_map_ else Cause.NONE
            if mtype == p.MsgType.ARM:
                raise ArmRefusedError(cause, ack.text)
            raise RefusedError(cause, ack.text)
        if ack.status != p.AckStatus.OK:
            raise LinkError(f"{p.MsgType(mtype).name}: {ack.status.name.lower()}: {ack.text}")
        return ack

    def hello(self) -> p.TargetInfo:
        """HELLO: learn what the target is; resets its view of the host's sequence numbers."""
        frame = self._request(
            p.MsgType.HELLO, p.HELLO.pack(int(time.time()) & 0xFFFFFFFF), p.MsgType.HELLO_ACK
        )
        info = p.TargetInfo.decode(frame.payload)
        if info.version != p.VERSION:
            raise LinkError(f"the target speaks protocol version {info.version}, the host {p.VERSION}")
        self.info = info
        return info

    def ping(self) -> float:
        """Round-trip time of a PING, in s (its PONG is matched by the echoed time)."""
        t0 = time.monotonic()
        self._request(p.MsgType.PING, p.PING.pack((int(t0 * 1e6) | 1) & 0xFFFFFFFF), p.MsgType.PONG)
        return time.monotonic() - t0

    def load(self, controller: ControllerDesign | ControllerImage) -> None:
        """Send a controller (compiled at the target's rate); it takes over at the target's next block,
        bumpless."""
        if isinstance(controller, ControllerDesign):
            if self.info is None:
                raise LinkError("load: say hello first (the target's rate is unknown)")
            controller = ControllerImage.from_design(controller, self.info.sample_rate)
        self._command(p.MsgType.LOAD, p.encode_image(controller))

    def set_setpoint(self, position: float) -> None:
        """New set point in m."""
        if not math.isfinite(position):
            raise ValueError("setpoint: must be a finite number of metres")
        self._command(p.MsgType.SETPOINT, p.SETPOINT.pack(position))

    def arm(self) -> None:
        """Arm the target; clears a host trip first. Raises ArmRefusedError while the link is down or the
        target refuses (a cause persists)."""
        if self._closed_reason is not None:
            raise ArmRefusedError(Cause.LINK_CLOSED, self._closed_reason)
        if time.monotonic() - self._last_telemetry > self.telemetry_timeout:
            raise ArmRefusedError(Cause.LINK_TIMEOUT, "no telemetry from the target")
        self._command(p.MsgType.ARM)
        self.trip = None

    def disarm(self) -> None:
        """Safe outputs on the target."""
        self._command(p.MsgType.DISARM)

    def estop(self) -> None:
        """Trip the target (latched)."""
        self._command(p.MsgType.ESTOP)

    def configure_telemetry(self, decimation: int, records: int) -> None:
        """Keep every ``decimation``-th sample, ``records`` per frame."""
        self._command(p.MsgType.TELEMETRY_CONFIG, p.TELEMETRY_CONFIG.pack(decimation, records))
        if self.info is not None:
            self.info = p.TargetInfo(**{**vars(self.info), "decimation": decimation, "records": records})

    def status(self) -> p.Status:
        """The target's state and receive counters."""
        frame = self._request(p.MsgType.GET_STATUS, b"", p.MsgType.STATUS)
        self.latest_status = p.Status.decode(frame.payload)
        return self.latest_status

    @property
    def tripped(self) -> bool:
        """True while a host-side link trip is latched."""
        return self.trip is not None

    @property
    def alive(self) -> bool:
        """True while telemetry arrives and the link is open."""
        recent = time.monotonic() - self._last_telemetry <= self.telemetry_timeout
        return self._closed_reason is None and recent

    def close(self) -> None:
        """Stop the threads and close the transport."""
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads.clear()
        if self._transport is not None:
            with contextlib.suppress(OSError, IoError):
                self._transport.close()
        if self._closed_reason is None:
            self._closed_reason = "closed by the host"
        self._fail_pending()

    # ---- threads ---------------------------------------------------------------------------------

    def _trip(self, cause: Cause, detail: str) -> None:
        if self.trip is None:
            sample = self._last_record.sample if self._last_record else -1
            self.trip = Trip(cause, detail, sample)
            if self.on_trip is not None:
                self.on_trip(self.trip)

    def _fail_pending(self) -> None:
        with self._pending_lock:
            for pending in self._pending.values():
                pending.done.set()

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.transport.read(0.05)
            except LinkClosedError as e:
                self._closed_reason = str(e)
                self._trip(Cause.LINK_CLOSED, f"the link closed: {e}")
                self._fail_pending()
                with self._record_ready:
                    self._record_ready.notify_all()
                return
            if not data:
                continue
            for frame in self._decoder.feed(data):
                self._handle(frame)
            self.stats.crc_errors = self._decoder.crc_errors
            self.stats.malformed = self._decoder.malformed

    def _handle(self, frame: p.Frame) -> None:
        self.stats.rx_frames += 1
        if frame.version != p.VERSION:
            self.stats.malformed += 1
            return
        if not self._rx.accept(frame.seq):
            self.stats.stale = self._rx.stale
            return
        self.stats.seq_gaps = self._rx.gaps
        try:
            if frame.type == p.MsgType.TELEMETRY:
                self._telemetry(p.Telemetry.decode(frame.payload))
            elif frame.type == p.MsgType.EVENT:
                self.stats.events += 1
                self.events.append(p.Event.decode(frame.payload))
            elif frame.type in (p.MsgType.ACK, p.MsgType.HELLO_ACK, p.MsgType.PONG, p.MsgType.STATUS):
                self._reply(frame)
            else:
                self.stats.malformed += 1
        except (ValueError, IndexError):
            self.stats.malformed += 1

    def _reply(self, frame: p.Frame) -> None:
        if frame.type == p.MsgType.ACK:
            seq = p.Ack.decode(frame.payload).seq
        else:  # HELLO_ACK and STATUS answer the newest request of their kind, a PONG its PING's echo
            with self._pending_lock:
                keys = [
                    k
                    for k, v in self._pending.items()
                    if k >> 16 == frame.type and (frame.type != p.MsgType.PONG or frame.payload[:4] == v.echo)
                ]
            if not keys:
                return
            seq = max(keys) & 0xFFFF
        with self._pending_lock:
            pending = self._pending.get((frame.type << 16) | seq)
        if pending is not None:
            pending.frame = frame
            pending.done.set()

    def _telemetry(self, t: p.Telemetry) -> None:
        info = self.info
        if info is None or t.records.shape[1] != info.n_fields:
            self.stats.malformed += 1
            return
        n_out = info.n_outputs
        self._last_telemetry = time.monotonic()
        self.stats.telemetry_frames += 1
        for k, row in enumerate(t.records):
            rec = Record(
                t.first + k * t.decimation,
                float(row[0]),
                float(row[1]),
                float(row[2]),
                row[3 : 3 + n_out].copy(),
                row[3 + n_out :].copy(),
                t.flags,
                t.cause,
            )
            self.records.append(rec)
            self._last_record = rec
            if self.on_record is not None:
                self.on_record(rec)
        with self._record_ready:
            self.stats.records += t.records.shape[0]
            self._record_ready.notify_all()

    def _heartbeat_loop(self) -> None:
        while not self._stop.wait(self.heartbeat):
            if self._closed_reason is not None:
                return
            with contextlib.suppress(OSError, IoError):  # heartbeats carry an even time, ping() an odd one
                self.send(p.MsgType.PING, p.PING.pack((int(time.monotonic() * 1e6) & ~1) & 0xFFFFFFFF))
            silent = time.monotonic() - self._last_telemetry
            if silent > self.telemetry_timeout and self.trip is None:
                self._trip(Cause.LINK_TIMEOUT, f"no telemetry for {silent * 1e3:.0f} ms")
                with contextlib.suppress(OSError, IoError):
                    self.send(p.MsgType.DISARM)
