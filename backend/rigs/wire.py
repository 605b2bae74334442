"""Messages between the service and a rig's loop process: length-prefixed pickles on a socket pair.

The service end writes blocking (:func:`send`) and reads when its event loop finds data
(:class:`Parser`); :func:`receive` is the blocking read. The rig's end writes through
an :class:`Outlet`, which never blocks its caller, the loop thread: what the socket does not take at
once waits in a backlog and goes out with the next message. Both ends are processes of one
installation, started by the service, so pickle is safe here; nothing else speaks on these sockets.
"""

from __future__ import annotations

import pickle
import socket
import struct
import threading
import time
from typing import Any

HEADER = struct.Struct("<I")
"""Each message: its length in bytes (little-endian uint32), then its pickle."""
BACKLOG_BYTES = 64 * 1024 * 1024
"""Backlog beyond which the outlet reports itself full (about two minutes of a 10 kHz rig's blocks)."""
BUFFER_BYTES = 4 * 1024 * 1024
"""Kernel buffer asked for each direction of the socket pair, bytes."""


def pack(message: Any) -> bytes:
    """``message`` framed for the socket."""
    body = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    return HEADER.pack(len(body)) + body


def send(sock: socket.socket, message: Any) -> None:
    """Write ``message`` whole (blocking)."""
    sock.sendall(pack(message))


def receive(sock: socket.socket) -> Any | None:
    """The next message (blocking); None once the other end has closed."""
    header = _exactly(sock, HEADER.size)
    if header is None:
        return None
    body = _exactly(sock, HEADER.unpack(header)[0])
    return None if body is None else pickle.loads(body)


def _exactly(sock: socket.socket, n: int) -> bytes | None:
    chunks, left = [], n
    while left:
        try:
            chunk = sock.recv(min(left, 1 << 20))
        except OSError:
            return None
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


class Parser:
    """Messages out of a byte stream that arrives in pieces (a non-blocking reader's)."""

    def __init__(self) -> None:
        self._buffer = bytearray()

    def feed(self, data: bytes) -> list[Any]:
        """Every message completed by ``data``, in order."""
        self._buffer += data
        messages, at = [], 0
        while len(self._buffer) - at >= HEADER.size:
            (length,) = HEADER.unpack_from(self._buffer, at)
            end = at + HEADER.size + length
            if len(self._buffer) < end:
                break
            messages.append(pickle.loads(self._buffer[at + HEADER.size : end]))
            at = end
        del self._buffer[:at]
        return messages


def pair() -> tuple[socket.socket, socket.socket]:
    """A connected socket pair with large kernel buffers: (the service's end, the rig's end)."""
    a, b = socket.socketpair()
    for s in (a, b):
        for option in (socket.SO_SNDBUF, socket.SO_RCVBUF):
            s.setsockopt(socket.SOL_SOCKET, option, BUFFER_BYTES)
    return a, b


class Outlet:
    """The rig process's writer: messages in order, from any thread, never waiting for the reader."""

    def __init__(self, sock: socket.socket) -> None:
        self._sock = sock
        self._backlog = bytearray()
        self._lock = threading.Lock()
        self.closed = False
        """True once the service's end is gone (nothing more is sent)."""

    @property
    def full(self) -> bool:
        """True while the backlog exceeds :data:`BACKLOG_BYTES` (the service is not reading)."""
        return len(self._backlog) > BACKLOG_BYTES

    def send(self, message: Any) -> None:
        """Queue ``message`` after every earlier one and send what the socket takes now."""
        data = pack(message)
        with self._lock:
            if self.closed:
                return
            self._backlog += data
            self._flush()

    def _flush(self) -> None:
        while self._backlog:
            try:
                n = self._sock.send(self._backlog, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return
            except OSError:  # the service's end closed
                self.closed = True
                self._backlog.clear()
                return
            del self._backlog[:n]

    def drain(self, timeout: float) -> bool:
        """Send the backlog, waiting up to ``timeout`` s for the reader; True when all went out."""
        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                self._flush()
                if not self._backlog:
                    return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
