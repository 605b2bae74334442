"""Live streams: the per-app :class:`StreamHub` and the WebSocket route ``/api/rigs/{rig_id}/stream``.

A client first gets a JSON ``hello`` (channel names and units, sample rate, decimation), then SLF1
binary frames (:mod:`backend.frames`, one per published block at its decimation) and JSON ``event``
and ``reply`` messages, in order (docs/stream.md).

Each frame is built once per block and decimation, wire bytes included, and the same bytes go to
every client at that decimation (:mod:`backend.outbox`); a client that does not keep up loses frames
(never events or replies) and learns how many from the ``dropped`` field of the frames it gets
afterwards. A slow client never slows the rig's loop or the other clients: the thread that publishes
the rig's blocks only schedules a callback on the event loop, and no write waits for a client.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import threading
from collections.abc import Callable, Mapping
from typing import Annotated, Any

import anyio.to_thread
import numpy as np
from fastapi import APIRouter, Depends, HTTPException, WebSocket, status
from pydantic import BaseModel, ConfigDict, Field
from starlette.websockets import WebSocketDisconnect

from backend.api.deps import SettingsDep, app_state
from backend.auth import Reader, is_operator, receive_capped, refuse_websocket, websocket_refusal
from backend.frames import FORMAT, HEADER_SIZE, VERSION, encode_frame
from backend.guard import too_deep
from backend.messages import Hello
from backend.outbox import OPCODE_BINARY, TRANSPORT_KEY, AsgiOutbox, Outbox, SocketOutbox, ws_frame
from backend.records import rig_units
from backend.rigs.live import LiveRig
from backend.rigs.manager import RigManager
from backend.rigs.rig import BlockData, CommandError
from backend.settings import Settings

log = logging.getLogger("stagelab.stream")
MAX_DECIMATION = 1_000_000


def block_frame(block: BlockData, decimation: int) -> bytes | None:
    """The frame of ``block`` at ``decimation``: the rows whose index is a multiple of it (None: none)."""
    start = (-block.first) % decimation
    if start >= block.data.shape[0]:
        return None
    return encode_frame(
        block.data[start::decimation],
        first=block.first + start,
        sample_rate=block.sample_rate,
        decimation=decimation,
        armed=block.armed,
        tripped=block.tripped,
    )


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars and arrays made plain, non-finite floats made None (JSON has no NaN)."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def dumps(message: Mapping[str, Any]) -> str:
    """Compact JSON of a stream message (never NaN)."""
    return json.dumps(jsonable(message), separators=(",", ":"), allow_nan=False, default=str)


def event_message(rig: str, event: Mapping[str, Any]) -> str:
    """The JSON text of one rig event: ``{"type": "event", "rig", "event": <kind>, "sample", ...fields}``."""
    fields = {k: v for k, v in event.items() if k != "type"}
    return dumps({"type": "event", "rig": rig, "event": event.get("type"), **fields})


def reply_ok(request_id: Any, result: Any) -> str:
    """A successful command reply."""
    return dumps({"type": "reply", "id": request_id, "ok": True, "result": result})


def reply_error(request_id: Any, field: str, message: str, details: Mapping[str, Any] | None = None) -> str:
    """A refused command or message: ``error.field`` names the offending input; ``details`` join it
    (``experiment``; ``command`` and ``status`` for a command the loop did not carry out)."""
    error = {"field": field, "message": message, **(details or {})}
    return dumps({"type": "reply", "id": request_id, "ok": False, "error": error})


def channel_units(rig: LiveRig) -> dict[str, str]:
    """The SI unit of every channel of ``rig`` (:func:`backend.records.rig_units`)."""
    return dict(zip(rig.channels, rig_units(rig, rig.channels), strict=True))


# ---- the hub ---------------------------------------------------------------------------------------------


class StreamClient:
    """One connected stream: its rig, decimation, access, and the outbox its items go to."""

    def __init__(self, rig: str, decimation: int, operator: bool, who: str, outbox: Outbox) -> None:
        self.rig = rig
        self.decimation = decimation
        self.operator = operator
        self.who = who
        self.outbox = outbox

    def stats(self) -> dict[str, Any]:
        """Decimation, operator, bytes queued, frames sent and dropped."""
        return {
            "rig": self.rig,
            "decimation": self.decimation,
            "operator": self.operator,
            "queued_bytes": self.outbox.backlog(),
            "frames_sent": self.outbox.frames_sent,
            "dropped": self.outbox.dropped,
        }


class StreamHub:
    """Fans every rig's blocks out to the stream clients; one per app (``app.state.stream``).

    It subscribes to every rig when built. The thread that publishes a rig's blocks only hands each
    block to the event loop (``call_soon_threadsafe``, and only while the rig has clients); there, each
    block's frame is built once per decimation in use and the same bytes are queued for every client at
    that decimation.
    """

    def __init__(self, rigs: RigManager, settings: Settings) -> None:
        self.rigs = rigs
        self.queue_frames = settings.client_queue_frames
        self._clients: dict[str, set[StreamClient]] = {rig_id: set() for rig_id in rigs.rigs}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._loop_thread: int | None = None
        self._unsubscribe: list[Callable[[], None]] = [
            rig.subscribe(self._on_block) for rig in rigs.rigs.values()
        ]

    def close(self) -> None:
        """Unsubscribe from the rigs."""
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe = []

    def register(self, client: StreamClient) -> None:
        """Start sending ``client`` its rig's blocks (call from the event loop)."""
        self._loop = asyncio.get_running_loop()
        self._loop_thread = threading.get_ident()
        self._clients[client.rig].add(client)

    def unregister(self, client: StreamClient) -> None:
        """Stop sending to ``client``."""
        self._clients[client.rig].discard(client)

    def clients(self, rig_id: str | None = None) -> list[StreamClient]:
        """The connected clients (of one rig, or all)."""
        if rig_id is not None:
            return list(self._clients.get(rig_id, ()))
        return [c for clients in self._clients.values() for c in clients]

    def _on_block(self, block: BlockData) -> None:
        """The rig's callback: publish at once in the event loop (a loop process's blocks arrive there),
        else hand the block to it (a loop thread's), nothing more."""
        loop = self._loop
        if loop is None or not self._clients.get(block.rig):
            return
        if threading.get_ident() == self._loop_thread:
            self.publish(block)
            return
        with contextlib.suppress(RuntimeError):  # RuntimeError: the event loop is closed, the app stopped
            loop.call_soon_threadsafe(self.publish, block)

    def publish(self, block: BlockData) -> None:
        """Queue ``block``'s events, then its frame, for every client of its rig (in the event loop)."""
        clients = self._clients.get(block.rig)
        if not clients:
            return
        events = [event_message(block.rig, e) for e in block.events]
        frames: dict[int, tuple[bytes, bytes] | None] = {}
        for client in list(clients):
            outbox = client.outbox
            for event in events:
                outbox.put_message(event)
            d = client.decimation
            if d not in frames:
                frame = block_frame(block, d)
                frames[d] = None if frame is None else (frame, ws_frame(OPCODE_BINARY, frame))
            built = frames[d]
            if built is not None:
                outbox.put_frame(*built)


# ---- the route -------------------------------------------------------------------------------------------

router = APIRouter(tags=["stream"])


def parse_decimation(decimation: Any, max_rate: Any, sample_rate: float) -> int:
    """The decimation from ``decimation`` (integer >= 1) or ``max_rate`` (Hz): ceil(rate / max_rate)."""
    if decimation is not None and max_rate is not None:
        raise CommandError("decimation", "give decimation or max_rate, not both")
    if max_rate is not None:
        try:
            rate = float(max_rate)
        except (TypeError, ValueError):
            raise CommandError("max_rate", "must be a number of Hz") from None
        if isinstance(max_rate, bool) or not (math.isfinite(rate) and rate > 0):
            raise CommandError("max_rate", "must be a positive number of Hz")
        return min(MAX_DECIMATION, max(1, math.ceil(sample_rate / rate - 1e-9)))
    if decimation is None:
        return 1
    if isinstance(decimation, str) and decimation.strip().isdigit():
        value = int(decimation)
    elif isinstance(decimation, int) and not isinstance(decimation, bool):
        value = decimation
    elif isinstance(decimation, float) and decimation.is_integer():
        value = int(decimation)
    else:
        raise CommandError("decimation", f"must be an integer from 1 to {MAX_DECIMATION}")
    if not 1 <= value <= MAX_DECIMATION:
        raise CommandError("decimation", f"must be an integer from 1 to {MAX_DECIMATION}")
    return value


def _number(msg: Mapping[str, Any], key: str) -> float:
    value = msg.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CommandError(key, "must be a number")
    return float(value)


def _object(msg: Mapping[str, Any], key: str, default: dict[str, Any] | None = None) -> dict[str, Any]:
    value = msg.get(key, default)
    if not isinstance(value, dict):
        raise CommandError(key, "must be an object")
    return value


def _string(msg: Mapping[str, Any], key: str) -> str:
    value = msg.get(key)
    if not isinstance(value, str):
        raise CommandError(key, "must be a string")
    return value


def _command_call(rig: LiveRig, msg: Mapping[str, Any], who: str) -> Callable[[], dict[str, Any]]:
    """The rig call a ``command`` message asks for, its arguments validated (CommandError names the field)."""
    command = msg.get("command")
    if command == "setpoint":
        position = _number(msg, "position")
        return lambda: rig.set_setpoint(position, who)
    if command == "controller":
        name, params = _string(msg, "name"), _object(msg, "params", {})
        return lambda: rig.set_controller(name, params, who)
    if command == "params":
        patch = _object(msg, "params")
        return lambda: rig.patch_params(patch, who)
    simple = {"arm": rig.arm, "disarm": rig.disarm, "estop": rig.estop, "trigger": rig.trigger}
    if isinstance(command, str) and command in simple:
        call = simple[command]
        return lambda: call(who)
    known = "setpoint, controller, params, arm, disarm, estop, trigger"
    raise CommandError("command", f"unknown command {command!r}; known: {known}")


async def _handle(text: str, client: StreamClient, rig: LiveRig, depth: int) -> str:
    """The reply to one text message from the client (never raises for bad input); a message nested
    deeper than ``depth`` arrays or objects is refused unparsed."""
    deep = too_deep(text, depth)
    if deep is not None:
        return reply_error(None, "message", deep)
    try:
        msg = json.loads(text)
    except ValueError as e:
        return reply_error(None, "message", f"not valid JSON: {e}")
    if not isinstance(msg, dict):
        return reply_error(None, "message", "must be a JSON object with a 'type'")
    request_id = msg.get("id")
    kind = msg.get("type")
    try:
        if kind == "config":
            client.decimation = parse_decimation(msg.get("decimation"), msg.get("max_rate"), rig.rate)
            return reply_ok(request_id, {"decimation": client.decimation, "sample_rate": rig.rate})
        if kind == "command":
            if not client.operator:
                raise CommandError(
                    "token",
                    "commands need the operator token (Authorization header or "
                    "stagelab_token cookie at the handshake)",
                )
            call = _command_call(rig, msg, client.who)
            result = await anyio.to_thread.run_sync(call)
            return reply_ok(request_id, result)
        raise CommandError("type", f"unknown message type {kind!r}; known: command, config")
    except CommandError as e:
        return reply_error(request_id, e.field, e.detail, e.details)
    except Exception as e:  # a bug below must not kill the stream; the client gets an answer
        log.exception("stream command failed")
        return reply_error(request_id, "rig", f"internal error: {type(e).__name__}")


async def _receive_loop(
    ws: WebSocket, client: StreamClient, rig: LiveRig, settings: Settings
) -> tuple[int, str] | None:
    """Answer the client's messages until it disconnects (None) or sends one larger than
    ``max_ws_message_bytes`` (1009)."""
    while True:
        message = await receive_capped(ws, settings.max_ws_message_bytes)
        if message is None or isinstance(message, tuple):
            return message
        text: str | None = message.get("text")
        if text is None:
            client.outbox.put_message(
                reply_error(None, "message", "binary messages are not accepted; send JSON text")
            )
            continue
        client.outbox.put_message(await _handle(text, client, rig, settings.max_json_depth))


StreamDep = Annotated[StreamHub, Depends(app_state("stream", StreamHub))]
TokenDep = Annotated[str, Depends(app_state("token", str))]


@router.websocket("/api/rigs/{rig_id}/stream")
async def stream(ws: WebSocket, rig_id: str, settings: SettingsDep, hub: StreamDep, token: TokenDep) -> None:
    """Live samples of one rig: ``hello``, then SLF1 frames and ``event``/``reply`` messages (docs/stream.md).

    Query: ``decimation`` (integer >= 1) or ``max_rate`` (Hz). The operator token comes in the
    ``Authorization: Bearer`` header or the ``stagelab_token`` cookie, never in the URL.
    """
    refusal = websocket_refusal(ws, settings)
    if refusal is not None:
        await refuse_websocket(ws, *refusal)
        return
    operator = is_operator(token, ws.headers, ws.cookies)
    rig: LiveRig | None = hub.rigs.rigs.get(rig_id)
    if rig is None:
        await refuse_websocket(ws, 404, "rig_id", f"no rig {rig_id!r}")
        return
    try:
        decimation = parse_decimation(
            ws.query_params.get("decimation"), ws.query_params.get("max_rate"), rig.rate
        )
    except CommandError as e:
        await refuse_websocket(ws, 422, e.field, e.detail)
        return
    await ws.accept()
    host = ws.client.host if ws.client else "unknown"
    transport = ws.scope.get(TRANSPORT_KEY)
    outbox = SocketOutbox(transport, hub.queue_frames) if transport else AsgiOutbox(hub.queue_frames)
    client = StreamClient(rig.id, decimation, operator, f"operator@{host}" if operator else host, outbox)
    hello = Hello(
        type="hello",
        rig=rig.id,
        title=rig.config.title,
        format=FORMAT,
        version=VERSION,
        header_size=HEADER_SIZE,
        channels=list(rig.channels),
        units=channel_units(rig),
        sample_rate=rig.rate,
        decimation=decimation,
        block_samples=rig.block_samples,
        queue_frames=hub.queue_frames,
        operator=operator,
    )
    outbox.put_message(dumps(hello.model_dump()))
    hub.register(client)
    sender = asyncio.create_task(outbox.run(ws))
    receiver = asyncio.create_task(_receive_loop(ws, client, rig, settings))
    close: tuple[int, str] | None = None
    try:
        done, _ = await asyncio.wait({sender, receiver}, return_when=asyncio.FIRST_COMPLETED)
        for task in done:
            if task.cancelled():
                continue
            error = task.exception()
            if error is not None:
                log.error("stream of %s ended by an error", rig.id, exc_info=error)
            elif task.result() is not None:
                close = task.result()
    finally:
        hub.unregister(client)
        for task in (sender, receiver):
            task.cancel()
        await asyncio.gather(sender, receiver, return_exceptions=True)
    if close is not None:
        try:
            async with asyncio.timeout(2.0):
                await ws.close(code=close[0], reason=close[1])
        except (TimeoutError, WebSocketDisconnect, OSError, RuntimeError):
            pass


class ClientStats(BaseModel):
    """One stream client (no address)."""

    model_config = ConfigDict(extra="forbid")

    rig: str
    decimation: int = Field(description="Samples per frame row")
    operator: bool = Field(description="Whether it may send commands")
    queued_bytes: int = Field(description="Bytes queued for it")
    frames_sent: int
    dropped: int = Field(description="Frames dropped (oldest first) because it fell behind")


class StreamClients(BaseModel):
    """Who watches a rig."""

    model_config = ConfigDict(extra="forbid")

    rig: str
    queue_frames: int = Field(description="Frames a client's queue holds before it drops the oldest")
    clients: list[ClientStats]


@router.get("/api/rigs/{rig_id}/stream", response_model=StreamClients)
def stream_clients(rig_id: str, hub: StreamDep, who: Reader) -> dict[str, Any]:
    """Who watches a rig: each stream client's decimation, queue, frames sent and dropped (no addresses)."""
    if rig_id not in hub.rigs.rigs:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no rig {rig_id!r}")
    return {
        "rig": rig_id,
        "queue_frames": hub.queue_frames,
        "clients": [c.stats() for c in hub.clients(rig_id)],
    }
