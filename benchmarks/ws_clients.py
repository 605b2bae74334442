"""Many lean WebSocket stream readers in one process, for the streaming benchmark.

Each reader does the RFC 6455 handshake itself and parses frames straight from the socket buffer
(answering pings), so a received frame costs the measuring process a few microseconds and the
latency measured is the server's, not a client library's. A stalled client completes the handshake
and then never reads.

``python -m benchmarks.ws_clients URL CLIENTS SECONDS STALLED OUT`` connects, prints ``ready`` once
every client is connected and settled, reads for SECONDS, prints ``done``, disconnects when a line
arrives on stdin (so the caller reads the server's statistics of the streaming alone, without the
connection storms), and writes to the file OUT, as JSON, one result per reader: ``samples`` ([first
sample index, UNIX receive time] of every frame), ``frames``, ``dropped`` (the server's count in the
last frame) and ``errors``.
"""

from __future__ import annotations

import array
import asyncio
import base64
import json
import os
import socket
import struct
import sys
import time
from pathlib import Path
from typing import Any, cast
from urllib.parse import urlsplit

import uvloop

SETTLE = 1.0
"""Seconds between the last handshake and the start of the measurement (the connection storm is left out)."""
SLF1_FIELDS = struct.Struct("<IIIQ")  # samples, decimation, dropped, first: SLF1 header offsets 12-32


class Reader(asyncio.Protocol):
    """One stream reader: handshake, then frames parsed from the socket buffer as they arrive."""

    def __init__(self, request: bytes, stall: bool) -> None:
        self.request = request
        self.stall = stall
        self.buffer = bytearray()
        self.handshaken = False
        self.firsts = array.array("q")  # not lists of tuples: millions of them would make this
        self.times = array.array("d")  # process spend hundreds of ms in garbage collection
        self.dropped = 0
        self.errors: list[str] = []
        self.transport: asyncio.Transport | None = None
        self.closed = asyncio.get_running_loop().create_future()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.Transport, transport)  # uvloop's transports do not subclass it
        self.transport.write(self.request)

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.closed.done():
            self.closed.set_result(None)

    def data_received(self, data: bytes) -> None:
        now = time.time()
        self.buffer += data
        if not self.handshaken:
            end = self.buffer.find(b"\r\n\r\n")
            if end < 0:
                return
            if not self.buffer.startswith(b"HTTP/1.1 101"):
                self.errors.append(bytes(self.buffer[:end]).decode(errors="replace"))
                assert self.transport is not None
                self.transport.close()
                return
            del self.buffer[: end + 4]
            self.handshaken = True
            if self.stall:
                assert self.transport is not None
                self.transport.pause_reading()
                return
        self._frames(now)

    def _frames(self, now: float) -> None:
        buf = self.buffer
        pos = 0
        while len(buf) - pos >= 2:
            opcode, length = buf[pos] & 0x0F, buf[pos + 1] & 0x7F
            head = 2
            if length == 126:
                if len(buf) - pos < 4:
                    break
                length, head = struct.unpack_from(">H", buf, pos + 2)[0], 4
            elif length == 127:
                if len(buf) - pos < 10:
                    break
                length, head = struct.unpack_from(">Q", buf, pos + 2)[0], 10
            if len(buf) - pos < head + length:
                break
            start = pos + head
            if opcode == 2:
                _, _, dropped, first = SLF1_FIELDS.unpack_from(buf, start + 12)
                self.firsts.append(first)
                self.times.append(now)
                self.dropped = dropped
            elif opcode == 9:  # ping: answer with a masked pong carrying the same payload
                assert self.transport is not None
                payload = bytes(buf[start : start + length])
                self.transport.write(bytes((0x8A, 0x80 | length)) + b"\0\0\0\0" + payload)
            elif opcode == 8:
                assert self.transport is not None
                self.transport.close()
            pos = start + length
        del buf[:pos]


def handshake(url: str) -> tuple[str, int, bytes]:
    """Host, port and the HTTP upgrade request for ``url``."""
    parts = urlsplit(url)
    key = base64.b64encode(os.urandom(16)).decode()
    path = parts.path + (f"?{parts.query}" if parts.query else "")
    request = (
        f"GET {path} HTTP/1.1\r\nHost: {parts.netloc}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
    ).encode()
    return parts.hostname or "127.0.0.1", parts.port or 80, request


async def main(url: str, clients: int, seconds: float, stalled: int) -> list[dict[str, Any]]:
    """Connect the readers and the stalled clients, read for ``seconds``, return the readers' results."""
    loop = asyncio.get_running_loop()
    host, port, request = handshake(url)
    readers: list[Reader] = []
    for i in range(clients + stalled):
        sock = socket.create_connection((host, port))
        if i >= clients:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        reader = Reader(request, stall=i >= clients)
        await loop.create_connection(lambda r=reader: r, sock=sock)  # type: ignore[misc]
        readers.append(reader)
    await asyncio.sleep(SETTLE)
    for reader in readers:
        del reader.firsts[:], reader.times[:]
    print("ready", flush=True)
    await asyncio.sleep(seconds)
    results = [
        {
            "samples": list(zip(r.firsts, r.times, strict=True)),
            "frames": len(r.firsts),
            "dropped": r.dropped,
            "errors": r.errors,
        }
        for r in readers[:clients]
    ]
    print("done", flush=True)
    await loop.run_in_executor(None, sys.stdin.readline)  # the caller has read the server's statistics
    for reader in readers:
        assert reader.transport is not None
        reader.transport.close()
    return results


if __name__ == "__main__":
    url, n, secs, stall, out = (
        sys.argv[1],
        int(sys.argv[2]),
        float(sys.argv[3]),
        int(sys.argv[4]),
        sys.argv[5],
    )
    Path(out).write_text(json.dumps(uvloop.run(main(url, n, secs, stall))))
