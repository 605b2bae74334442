"""Delivery of one stream client's frames and messages, in order, without ever waiting on the client.

On uvicorn, a :class:`SocketOutbox` writes prebuilt WebSocket frames straight to the connection's
transport from the event loop: the hub builds each frame's wire bytes once per block and decimation,
and fanning a block out costs one ``transport.write`` per client, no task switch and no per-client
encoding. The transport's write buffer is the client's queue: a frame that would take it beyond
``queue_frames`` frames is dropped (and counted); an event or reply is never dropped, and a client
whose backlog passes :data:`MAX_BACKLOG_BYTES` is disconnected (1013) instead.

Under any other ASGI server, an :class:`AsgiOutbox` queues the same items (a bounded deque of
frames that drops the oldest) and a sender task hands them to ``websocket.send``.

:class:`ExposeTransport` is the ASGI middleware that finds the transport: uvicorn's ``send`` is a
method of the connection's protocol object, which holds it.
"""

from __future__ import annotations

import asyncio
import collections
import struct
from typing import Any, Protocol

from starlette.types import ASGIApp, Receive, Scope, Send
from starlette.websockets import WebSocket, WebSocketDisconnect

from backend.frames import with_dropped

MAX_BACKLOG_BYTES = 16 * 2**20
"""Unsent bytes (frames, events, replies) beyond which a client is disconnected rather than sent an event."""
TRANSPORT_KEY = "stagelab.transport"
"""The scope key under which :class:`ExposeTransport` puts the connection's transport."""
OPCODE_TEXT = 0x1
OPCODE_BINARY = 0x2
TOO_SLOW = (1013, "client too slow: its backlog of events exceeded the limit")


def ws_frame(opcode: int, payload: bytes) -> bytes:
    """An unmasked, final server-to-client WebSocket frame (RFC 6455, section 5.2) carrying ``payload``."""
    n = len(payload)
    if n < 126:
        head = struct.pack("!BB", 0x80 | opcode, n)
    elif n < 2**16:
        head = struct.pack("!BBH", 0x80 | opcode, 126, n)
    else:
        head = struct.pack("!BBQ", 0x80 | opcode, 127, n)
    return head + payload


class Transport(Protocol):
    """What a :class:`SocketOutbox` needs of an asyncio (or uvloop) transport."""

    def write(self, data: bytes) -> None: ...
    def get_write_buffer_size(self) -> int: ...
    def is_closing(self) -> bool: ...


class ExposeTransport:
    """ASGI middleware: a WebSocket scope gets the server's transport under :data:`TRANSPORT_KEY` when
    ``send`` belongs to a protocol object holding one (uvicorn's three WebSocket implementations)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "websocket":
            transport = getattr(getattr(send, "__self__", None), "transport", None)
            if all(hasattr(transport, name) for name in ("write", "get_write_buffer_size", "is_closing")):
                scope = {**scope, TRANSPORT_KEY: transport}
        await self.app(scope, receive, send)


class Outbox:
    """The ordered outgoing side of one client: frames (may be dropped, counted) and messages (never)."""

    def __init__(self, queue_frames: int) -> None:
        self.queue_frames = queue_frames
        self.dropped = 0
        self.frames_sent = 0
        self.kick: tuple[int, str] | None = None
        self.kicked = asyncio.Event()

    def put_frame(self, frame: bytes, wire: bytes) -> None:
        """Queue a frame: its SLF1 bytes and the same wrapped in a WebSocket frame."""
        raise NotImplementedError

    def put_message(self, text: str) -> None:
        """Queue an event, reply or hello (JSON text)."""
        raise NotImplementedError

    def backlog(self) -> int:
        """Bytes queued and not yet sent."""
        raise NotImplementedError

    async def run(self, ws: WebSocket) -> tuple[int, str] | None:
        """Deliver until the client must be closed (code, reason) or disconnects (None)."""
        raise NotImplementedError

    def _kick(self, reason: tuple[int, str]) -> None:
        self.kick = reason
        self.kicked.set()


class SocketOutbox(Outbox):
    """Writes prebuilt WebSocket frames straight to the connection's transport (uvicorn)."""

    def __init__(self, transport: Transport, queue_frames: int) -> None:
        super().__init__(queue_frames)
        self.transport = transport

    def put_frame(self, frame: bytes, wire: bytes) -> None:
        if self.kick is not None or self.transport.is_closing():
            return
        if self.transport.get_write_buffer_size() + len(wire) > self.queue_frames * len(wire):
            self.dropped += 1
            return
        if self.dropped:
            wire = ws_frame(OPCODE_BINARY, with_dropped(frame, self.dropped))
        self.transport.write(wire)
        self.frames_sent += 1

    def put_message(self, text: str) -> None:
        if self.kick is not None or self.transport.is_closing():
            return
        if self.transport.get_write_buffer_size() > MAX_BACKLOG_BYTES:
            self._kick(TOO_SLOW)
            return
        self.transport.write(ws_frame(OPCODE_TEXT, text.encode()))

    def backlog(self) -> int:
        return 0 if self.transport.is_closing() else self.transport.get_write_buffer_size()

    async def run(self, ws: WebSocket) -> tuple[int, str] | None:
        await self.kicked.wait()
        return self.kick


class AsgiOutbox(Outbox):
    """Queues frames (bounded, dropping the oldest) and messages for a sender task (any ASGI server)."""

    def __init__(self, queue_frames: int) -> None:
        super().__init__(queue_frames)
        self.items: collections.deque[bytes | str] = collections.deque()
        self.frames = 0
        self.bytes = 0
        self.wake = asyncio.Event()

    def put_frame(self, frame: bytes, wire: bytes) -> None:
        if self.kick is not None:
            return
        if self.frames >= self.queue_frames:
            oldest = next(i for i, item in enumerate(self.items) if isinstance(item, bytes))
            self.bytes -= len(self.items[oldest])
            del self.items[oldest]
            self.frames -= 1
            self.dropped += 1
        self._append(frame)
        self.frames += 1

    def put_message(self, text: str) -> None:
        if self.kick is not None:
            return
        if self.bytes > MAX_BACKLOG_BYTES:
            self.items.clear()
            self._kick(TOO_SLOW)
            self.wake.set()
            return
        self._append(text)

    def _append(self, item: bytes | str) -> None:
        self.items.append(item)
        self.bytes += len(item)
        self.wake.set()

    def backlog(self) -> int:
        return self.bytes

    async def run(self, ws: WebSocket) -> tuple[int, str] | None:
        try:
            while self.kick is None:
                if not self.items:
                    self.wake.clear()
                    await self.wake.wait()
                    continue
                item = self.items.popleft()
                self.bytes -= len(item)
                message: dict[str, Any] = {"type": "websocket.send"}
                if isinstance(item, bytes):
                    self.frames -= 1
                    message["bytes"] = with_dropped(item, self.dropped) if self.dropped else item
                else:
                    message["text"] = item
                await ws.send(message)
                if isinstance(item, bytes):
                    self.frames_sent += 1
        except (WebSocketDisconnect, OSError, RuntimeError):
            return None
        return self.kick
