"""Stream delivery: the WebSocket framing, the ASGI fallback's queue, and the stream under an ASGI
server without a transport (Starlette's in-process test client), against the real app."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import pytest
from websockets.frames import Frame, Opcode

from backend.app import create_app
from backend.frames import decode_frame
from backend.outbox import OPCODE_BINARY, OPCODE_TEXT, AsgiOutbox, ws_frame
from backend.settings import Settings


@pytest.mark.parametrize("size", [0, 125, 126, 65535, 65536, 70000])
def test_ws_frame_is_the_rfc6455_server_frame(size: int) -> None:
    payload = bytes(range(256)) * (size // 256) + bytes(size % 256)
    assert ws_frame(OPCODE_BINARY, payload) == Frame(Opcode.BINARY, payload).serialize(mask=False)
    text = "é" * (size // 2)
    wire = Frame(Opcode.TEXT, text.encode()).serialize(mask=False)
    assert ws_frame(OPCODE_TEXT, text.encode()) == wire


def test_asgi_outbox_drops_its_oldest_frames_and_keeps_every_message_in_order() -> None:
    async def scenario() -> AsgiOutbox:
        box = AsgiOutbox(queue_frames=2)
        box.put_message("hello")
        for i in range(4):
            box.put_frame(bytes([i]), b"")
        box.put_message("event")
        return box

    box = asyncio.run(scenario())
    assert box.dropped == 2
    assert list(box.items) == ["hello", b"\x02", b"\x03", "event"]
    assert box.backlog() == len("hello") + 2 + len("event")


def test_stream_without_a_server_transport_goes_through_asgi_send(tmp_path: Path) -> None:
    """The app driven as a bare ASGI server would: its ``send`` is a plain coroutine, no transport."""
    app = create_app(Settings(data_dir=tmp_path, token="t" * 24, scene=False))

    async def scenario() -> None:
        async with app.router.lifespan_context(app):
            incoming: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
            sent: asyncio.Queue[dict[str, Any]] = asyncio.Queue()

            async def send(message: dict[str, Any]) -> None:
                await sent.put(message)

            scope = {
                "type": "websocket",
                "asgi": {"version": "3.0"},
                "scheme": "ws",
                "path": "/api/rigs/piezo-x/stream",
                "raw_path": b"/api/rigs/piezo-x/stream",
                "query_string": b"decimation=10",
                "root_path": "",
                "headers": [(b"host", b"127.0.0.1")],
                "client": ("127.0.0.1", 50000),
                "server": ("127.0.0.1", 8000),
                "subprotocols": [],
                "state": {},
            }
            await incoming.put({"type": "websocket.connect"})
            session = asyncio.create_task(app(scope, incoming.get, send))
            assert (await asyncio.wait_for(sent.get(), 30))["type"] == "websocket.accept"
            hello = json.loads((await sent.get())["text"])
            assert hello["type"] == "hello" and hello["decimation"] == 10
            (watcher,) = app.state.stream.clients("piezo-x")
            assert isinstance(watcher.outbox, AsgiOutbox)
            first, samples = decode_frame((await asyncio.wait_for(sent.get(), 10))["bytes"])
            second, _ = decode_frame((await asyncio.wait_for(sent.get(), 10))["bytes"])
            assert first.decimation == 10 and samples.shape == (10, len(hello["channels"]))
            assert second.first == first.first + 100
            await incoming.put({"type": "websocket.disconnect", "code": 1000})
            await asyncio.wait_for(session, 10)
            assert app.state.stream.clients("piezo-x") == []

    asyncio.run(scenario())
