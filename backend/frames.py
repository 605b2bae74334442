"""The ``SLF1`` binary frame of the live stream: header, encoder and decoder (docs/stream.md).

A frame is a 40-byte little-endian header and ``samples x channels`` float32 values in SI units;
:func:`encode_frame` and :func:`decode_frame` are the format's reference implementation.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FORMAT = "SLF1"
MAGIC = FORMAT.encode("ascii")
VERSION = 1
FLAG_ARMED = 1
FLAG_TRIPPED = 2
HEADER = struct.Struct("<4sHHHHIIIQd")
"""magic, version, flags, channels, header_size, samples, decimation, dropped, first, sample_rate."""
HEADER_SIZE = HEADER.size
DROPPED_OFFSET = 20
_U32 = 2**32 - 1
_F32_MAX = float(np.finfo(np.float32).max)
assert HEADER_SIZE == 40 and struct.calcsize("<4sHHHHII") == DROPPED_OFFSET


class FrameError(ValueError):
    """Bytes that are not a valid SLF1 frame."""


@dataclass(frozen=True)
class FrameHeader:
    """The fixed header of an SLF1 frame (40 bytes, little-endian; docs/stream.md has the offsets)."""

    first: int
    """Absolute index of the first sample since the rig started (uint64); time = first / sample_rate."""
    sample_rate: float
    """The rig's full sample rate in Hz (float64), not divided by the decimation."""
    channels: int
    """Number of channels (uint16): the columns, named and in the order of the hello message."""
    samples: int
    """Number of samples (rows) in this frame (uint32)."""
    decimation: int = 1
    """Every ``decimation``-th sample is sent (uint32, >= 1): row k is sample first + k * decimation."""
    armed: bool = False
    """Flag bit 0: the rig's controller was driving the outputs during this block."""
    tripped: bool = False
    """Flag bit 1: a trip was latched (outputs safe) during this block."""
    dropped: int = 0
    """Frames dropped for this client so far because it read too slowly (uint32, cumulative, saturates)."""
    version: int = VERSION
    """Minor version of the SLF1 format (uint16); readers accept any version with magic ``SLF1``."""
    header_size: int = HEADER_SIZE
    """Bytes before the samples (uint16, 40 in version 1); readers must skip to this offset."""

    @property
    def flags(self) -> int:
        """The flag bits as sent (bit 0 armed, bit 1 tripped)."""
        return (FLAG_ARMED if self.armed else 0) | (FLAG_TRIPPED if self.tripped else 0)

    def indices(self) -> NDArray[np.int64]:
        """Absolute sample index of every row."""
        return self.first + self.decimation * np.arange(self.samples, dtype=np.int64)

    def times(self) -> NDArray[np.float64]:
        """Time of every row in seconds since the rig started (index / sample_rate)."""
        return self.indices() / self.sample_rate


def encode_frame(
    data: NDArray[Any],
    *,
    first: int,
    sample_rate: float,
    decimation: int = 1,
    armed: bool = False,
    tripped: bool = False,
    dropped: int = 0,
) -> bytes:
    """One SLF1 frame of ``data`` (samples x channels, SI units) whose first row has absolute index ``first``.

    Values go out as little-endian float32, row by row; non-finite values become 0 (never NaN on the
    wire) and values beyond the float32 range are clipped to it.
    """
    values = np.asarray(data, dtype=np.float64)
    if values.ndim != 2:
        raise ValueError(f"data must be samples x channels, got shape {values.shape}")
    n, channels = values.shape
    if not 1 <= channels <= 0xFFFF:
        raise ValueError(f"channels must be 1 to 65535, got {channels}")
    if n > _U32 or not 0 <= first < 2**64 or not 1 <= decimation <= _U32:
        raise ValueError("samples, first or decimation out of range")
    if not (math.isfinite(sample_rate) and sample_rate > 0):
        raise ValueError(f"sample_rate must be a positive number of Hz, got {sample_rate}")
    if values.size and not (values.min() >= -_F32_MAX and values.max() <= _F32_MAX):  # NaN fails too
        values = np.nan_to_num(values, nan=0.0, posinf=_F32_MAX, neginf=-_F32_MAX)
        values = np.clip(values, -_F32_MAX, _F32_MAX)
    samples = values.astype("<f4", order="C")
    flags = (FLAG_ARMED if armed else 0) | (FLAG_TRIPPED if tripped else 0)
    head = HEADER.pack(
        MAGIC,
        VERSION,
        flags,
        channels,
        HEADER_SIZE,
        n,
        decimation,
        min(max(dropped, 0), _U32),
        first,
        float(sample_rate),
    )
    return head + samples.tobytes()


def decode_frame(frame: bytes | bytearray | memoryview) -> tuple[FrameHeader, NDArray[np.float64]]:
    """The header and samples (samples x channels, float64 copies of the float32 values) of an SLF1 frame."""
    buf = memoryview(frame).cast("B")
    if len(buf) < HEADER_SIZE:
        raise FrameError(f"a frame has at least {HEADER_SIZE} bytes, got {len(buf)}")
    magic, version, flags, channels, header_size, n, decimation, dropped, first, rate = HEADER.unpack_from(
        buf
    )
    if magic != MAGIC:
        raise FrameError(f"bad magic {bytes(magic)!r}, expected {MAGIC!r}")
    if header_size < HEADER_SIZE:
        raise FrameError(f"header_size {header_size} is below {HEADER_SIZE}")
    expected = header_size + 4 * n * channels
    if len(buf) != expected:
        raise FrameError(f"frame of {n} x {channels} samples needs {expected} bytes, got {len(buf)}")
    samples = np.frombuffer(buf, dtype="<f4", count=n * channels, offset=header_size).reshape(n, channels)
    header = FrameHeader(
        first=first,
        sample_rate=rate,
        channels=channels,
        samples=n,
        decimation=decimation,
        armed=bool(flags & FLAG_ARMED),
        tripped=bool(flags & FLAG_TRIPPED),
        dropped=dropped,
        version=version,
        header_size=header_size,
    )
    return header, samples.astype(np.float64)


def with_dropped(frame: bytes, dropped: int) -> bytes:
    """A copy of ``frame`` with its ``dropped`` field set (the shared frame itself is never changed)."""
    return frame[:DROPPED_OFFSET] + struct.pack("<I", min(dropped, _U32)) + frame[DROPPED_OFFSET + 4 :]
