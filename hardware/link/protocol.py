"""The target-link wire protocol, version 1 (the byte-level reference is docs/target-link.md).

A frame is ``version (u8) | type (u8) | seq (u16) | payload | crc (u16)``, little-endian, the CRC
being CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over everything before it. Each frame is COBS
encoded and followed by one 0x00 delimiter, so a receiver resynchronises at the next zero byte
after any corruption. Each side numbers its frames with its own sequence counter; a receiver counts
the frames a jump in ``seq`` skipped (gaps) and drops frames older than the last accepted (stale).
Commands are acknowledged by an ``ACK`` carrying the command's ``seq`` and a status.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from hardware.io import FloatArray
from simulation import kernel
from simulation.compiled import ControllerImage
from simulation.filters import MAX_STAGES

VERSION = 1
MAX_FRAME = 1024  # bytes of a decoded frame, header and CRC included
HEADER = struct.Struct("<BBH")
CRC = struct.Struct("<H")


class MsgType(IntEnum):
    """Message types: host -> target below 0x80, target -> host from 0x81."""

    HELLO = 0x01
    PING = 0x02
    LOAD = 0x03
    SETPOINT = 0x04
    ARM = 0x05
    DISARM = 0x06
    ESTOP = 0x07
    GET_STATUS = 0x08
    TELEMETRY_CONFIG = 0x09
    OUTPUTS = 0x0A
    HELLO_ACK = 0x81
    PONG = 0x82
    ACK = 0x83
    TELEMETRY = 0x84
    EVENT = 0x85
    STATUS = 0x86


class AckStatus(IntEnum):
    """Status of an ACK."""

    OK = 0
    REFUSED = 1
    MALFORMED = 2
    UNKNOWN_TYPE = 3
    BAD_VERSION = 4


class EventCode(IntEnum):
    """Codes of EVENT messages."""

    TRIP = 1
    ARMED = 2
    DISARMED = 3
    CONTROLLER = 4
    HOST = 5


FLAG_ARMED = 0x01
FLAG_TRIPPED = 0x02
FLAG_HOST_SILENT = 0x04


class FrameError(ValueError):
    """A frame that cannot be decoded (bad COBS, too short or long, wrong CRC)."""


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data``: ``crc16(b"123456789") == 0x29B1``."""
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """Consistent overhead byte stuffing: the result has no zero byte."""
    out = bytearray()
    block = bytearray()
    for b in data:
        if b == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(b)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises :class:`FrameError` on a malformed block."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise FrameError("zero byte inside a COBS block")
        end = i + code
        if end > n:
            raise FrameError("COBS block runs past the frame")
        out += data[i + 1 : end]
        i = end
        if code < 255 and i < n:
            out.append(0)
    return bytes(out)


@dataclass(frozen=True)
class Frame:
    """A decoded frame: message type, sender's sequence number (0..65535) and payload bytes."""

    type: int
    seq: int
    payload: bytes = b""
    version: int = VERSION


def encode_frame(frame: Frame) -> bytes:
    """The bytes on the wire: COBS(header + payload + CRC) + 0x00."""
    body = HEADER.pack(frame.version, frame.type, frame.seq & 0xFFFF) + frame.payload
    if len(body) + CRC.size > MAX_FRAME:
        raise ValueError(f"frame of {len(body) + CRC.size} bytes exceeds {MAX_FRAME}")
    body += CRC.pack(crc16(body))
    return cobs_encode(body) + b"\x00"


def decode_body(encoded: bytes) -> Frame:
    """One frame from its COBS bytes (without the delimiter); raises :class:`FrameError`."""
    body = cobs_decode(encoded)
    if len(body) < HEADER.size + CRC.size:
        raise FrameError(f"frame of {len(body)} bytes is shorter than header and CRC")
    if len(body) > MAX_FRAME:
        raise FrameError(f"frame of {len(body)} bytes exceeds {MAX_FRAME}")
    (crc,) = CRC.unpack_from(body, len(body) - CRC.size)
    if crc != crc16(body[: -CRC.size]):
        raise FrameError("CRC mismatch")
    version, mtype, seq = HEADER.unpack_from(body)
    return Frame(mtype, seq, body[HEADER.size : -CRC.size], version)


@dataclass
class Decoder:
    """Splits a byte stream into frames; counts what it rejects."""

    crc_errors: int = 0
    malformed: int = 0
    overruns: int = 0
    _buf: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes) -> list[Frame]:
        """Frames completed by ``data`` (bad ones are counted and skipped)."""
        frames: list[Frame] = []
        self._buf += data
        while True:
            end = self._buf.find(0)
            if end < 0:
                if len(self._buf) > 2 * MAX_FRAME:  # garbage without a delimiter: drop it
                    self._buf.clear()
                    self.overruns += 1
                return frames
            chunk = bytes(self._buf[:end])
            del self._buf[: end + 1]
            if not chunk:
                continue
            try:
                frames.append(decode_body(chunk))
            except FrameError as e:
                if "CRC" in str(e):
                    self.crc_errors += 1
                else:
                    self.malformed += 1


@dataclass
class SeqTracker:
    """Receiver side of one sender's sequence numbers."""

    last: int | None = None
    gaps: int = 0
    stale: int = 0

    def reset(self) -> None:
        """Forget the sender (a new session): the next frame sets the baseline."""
        self.last = None

    def accept(self, seq: int) -> bool:
        """True if ``seq`` is new (counting skipped frames as gaps); False for a duplicate or a frame
        older than the last accepted one (stale, to be dropped)."""
        if self.last is None:
            self.last = seq
            return True
        delta = (seq - self.last) & 0xFFFF
        if delta == 0 or delta >= 0x8000:
            self.stale += 1
            return False
        self.gaps += delta - 1
        self.last = seq
        return True


# ---- payloads ---------------------------------------------------------------------------------------

HELLO = struct.Struct("<I")
HELLO_ACK = struct.Struct("<BBBBdHHBHB")
PING = struct.Struct("<I")
PONG = struct.Struct("<II")
SETPOINT = struct.Struct("<d")
ACK = struct.Struct("<HBB")
LOAD = struct.Struct("<BBBBBB")
TELEMETRY = struct.Struct("<IHBBBB")
TELEMETRY_CONFIG = struct.Struct("<HB")
EVENT = struct.Struct("<IBBbf")
STATUS = struct.Struct("<IBBIIIIIII")


@dataclass(frozen=True)
class TargetInfo:
    """HELLO_ACK: what the target is."""

    version: int
    n_inputs: int
    n_outputs: int
    flags: int
    sample_rate: float
    host_timeout_ms: int
    decimation: int
    records: int
    block: int
    name: str

    def encode(self) -> bytes:
        """Payload bytes."""
        raw = self.name.encode("utf-8")[:64]
        return (
            HELLO_ACK.pack(
                self.version,
                self.n_inputs,
                self.n_outputs,
                self.flags,
                self.sample_rate,
                self.host_timeout_ms,
                self.decimation,
                self.records,
                self.block,
                len(raw),
            )
            + raw
        )

    @classmethod
    def decode(cls, payload: bytes) -> TargetInfo:
        """From payload bytes."""
        version, n_in, n_out, flags, rate, timeout, dec, rec, block, n_name = HELLO_ACK.unpack_from(payload)
        name = payload[HELLO_ACK.size : HELLO_ACK.size + n_name].decode("utf-8", "replace")
        return cls(version, n_in, n_out, flags, rate, timeout, dec, rec, block, name)

    @property
    def n_fields(self) -> int:
        """Values per telemetry record."""
        return 3 + self.n_outputs + self.n_inputs


@dataclass(frozen=True)
class Ack:
    """ACK: the acknowledged command's seq, a status, an interlock cause (of a refusal) and text."""

    seq: int
    status: AckStatus
    cause: int = 0
    text: str = ""

    def encode(self) -> bytes:
        """Payload bytes."""
        return ACK.pack(self.seq, int(self.status), self.cause) + self.text.encode("utf-8")[:200]

    @classmethod
    def decode(cls, payload: bytes) -> Ack:
        """From payload bytes."""
        seq, status, cause = ACK.unpack_from(payload)
        return cls(seq, AckStatus(status), cause, payload[ACK.size :].decode("utf-8", "replace"))


@dataclass(frozen=True)
class Telemetry:
    """TELEMETRY: ``records`` (records x fields, float32 on the wire) from sample ``first`` every
    ``decimation`` samples; fields are position (m), command (m), model position (m), the outputs
    (V) and the inputs (V)."""

    first: int
    decimation: int
    flags: int
    cause: int
    records: FloatArray

    def encode(self) -> bytes:
        """Payload bytes."""
        n, f = self.records.shape
        head = TELEMETRY.pack(self.first & 0xFFFFFFFF, self.decimation, n, f, self.flags, self.cause)
        return head + np.ascontiguousarray(self.records, dtype="<f4").tobytes()

    @classmethod
    def decode(cls, payload: bytes) -> Telemetry:
        """From payload bytes; raises ``ValueError`` when the sizes disagree."""
        first, dec, n, f, flags, cause = TELEMETRY.unpack_from(payload)
        data = payload[TELEMETRY.size :]
        if len(data) != 4 * n * f:
            raise ValueError(f"telemetry: {n} x {f} records need {4 * n * f} bytes, got {len(data)}")
        records = np.frombuffer(data, dtype="<f4").astype(np.float64).reshape(n, f)
        return cls(first, dec, flags, cause, records)


@dataclass(frozen=True)
class Event:
    """EVENT: something happened at ``sample``: a code, an interlock cause, a channel (-1: none), a
    value and a sentence."""

    sample: int
    code: EventCode
    cause: int = 0
    channel: int = -1
    value: float = float("nan")
    text: str = ""

    def encode(self) -> bytes:
        """Payload bytes."""
        head = EVENT.pack(self.sample & 0xFFFFFFFF, int(self.code), self.cause, self.channel, self.value)
        return head + self.text.encode("utf-8")[:200]

    @classmethod
    def decode(cls, payload: bytes) -> Event:
        """From payload bytes."""
        sample, code, cause, channel, value = EVENT.unpack_from(payload)
        return cls(
            sample, EventCode(code), cause, channel, value, payload[EVENT.size :].decode("utf-8", "replace")
        )


@dataclass(frozen=True)
class Status:
    """STATUS: the target's state and its receive counters."""

    sample: int
    flags: int
    cause: int
    rx_frames: int
    crc_errors: int
    malformed: int
    seq_gaps: int
    stale: int
    tx_frames: int
    tx_dropped: int

    def encode(self) -> bytes:
        """Payload bytes."""
        return STATUS.pack(
            self.sample & 0xFFFFFFFF,
            self.flags,
            self.cause,
            self.rx_frames,
            self.crc_errors,
            self.malformed,
            self.seq_gaps,
            self.stale,
            self.tx_frames,
            self.tx_dropped,
        )

    @classmethod
    def decode(cls, payload: bytes) -> Status:
        """From payload bytes."""
        return cls(*STATUS.unpack_from(payload))


_ARRAYS = ("cp", "times", "amplitudes", "ad", "bd", "cm")


def encode_image(image: ControllerImage) -> bytes:
    """LOAD payload of a compiled controller (float64 arrays, ``ad`` row-major)."""
    raw = image.name.encode("ascii", "replace")[:32]
    n = image.order
    head = LOAD.pack(0, image.kind, image.cp.shape[0], image.times.shape[0], n, len(raw)) + raw
    body = b"".join(np.ascontiguousarray(getattr(image, a), dtype="<f8").tobytes() for a in _ARRAYS)
    return head + body


def decode_image(payload: bytes) -> ControllerImage:
    """A ControllerImage from a LOAD payload; raises ``ValueError`` on a malformed one."""
    if len(payload) < LOAD.size:
        raise ValueError("load: payload shorter than its header")
    _mode, kind, n_cp, n_imp, n, n_name = LOAD.unpack_from(payload)
    name = payload[LOAD.size : LOAD.size + n_name].decode("ascii", "replace")
    values = payload[LOAD.size + n_name :]
    sizes = (n_cp, n_imp, n_imp, n * n, n, n)
    if len(values) != 8 * sum(sizes):
        raise ValueError(f"load: expected {8 * sum(sizes)} bytes of arrays, got {len(values)}")
    flat = np.frombuffer(values, dtype="<f8").astype(np.float64)
    if not np.all(np.isfinite(flat)):
        raise ValueError("load: non-finite controller values")
    parts: list[npt.NDArray[np.float64]] = []
    start = 0
    for size in sizes:
        parts.append(flat[start : start + size].copy())
        start += size
    cp, times, amps, ad, bd, cm = parts
    if kind not in (0, 1, 2, 3) or n_imp < 1:
        raise ValueError(f"load: unknown kernel kind {kind} or no shaper impulse")
    if times[0] != 0 or np.any(np.diff(times) < 0) or abs(float(amps.sum()) - 1.0) > 1e-9:
        raise ValueError("load: shaper impulses must start at 0 s, ascend and sum to 1")
    slot = kernel.FILTER_SLOTS.get(kind)
    if slot is not None and n_cp > slot:
        count = float(cp[slot])
        if count not in range(MAX_STAGES + 1) or n_cp != slot + 1 + 5 * int(count):
            raise ValueError(
                f"load: {n_cp} kernel values do not hold whole filter stages (at most {MAX_STAGES})"
            )
    return ControllerImage(name, kind, cp, times, amps, ad.reshape(n, n), bd, cm)
