"""A plain FastAPI broadcaster: the floor the streaming benchmark compares stagelab with, side by side.

What the field notes measured: a loop thread makes a 100-sample block of 6 float32 channels every
10 ms (one 2.4 kB binary frame, built once and shared), each client has a bounded queue that drops
its oldest frame and one sender and one receiver task, uvicorn on one worker without
permessage-deflate. The frames carry SLF1 headers so the same clients measure both servers, and
``GET /pacing`` gives the schedule the latency is measured against.

``python -m benchmarks.plain_broadcaster PORT`` serves on 127.0.0.1.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import sys
import threading
import time
from collections.abc import AsyncIterator
from typing import Any

import numpy as np
import uvicorn
from fastapi import FastAPI, WebSocket, WebSocketDisconnect

from backend.frames import encode_frame

RATE = 10_000.0
BLOCK = 100
QUEUE = 256


class _Client:
    """One client's bounded frame queue (drops the oldest) and its sender's wake-up."""

    def __init__(self) -> None:
        self.queue: collections.deque[bytes] = collections.deque(maxlen=QUEUE)
        self.wake = asyncio.Event()


def create_app() -> FastAPI:
    """The broadcaster: one producer thread, a queue and two tasks per client."""

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        threading.Thread(target=produce, args=(asyncio.get_running_loop(),), daemon=True).start()
        yield

    app = FastAPI(lifespan=lifespan)
    clients: set[_Client] = set()
    pacing: dict[str, float] = {}
    period = BLOCK / RATE

    def publish(frame: bytes) -> None:
        for client in clients:
            client.queue.append(frame)
            client.wake.set()

    def produce(loop: asyncio.AbstractEventLoop) -> None:
        t0 = time.monotonic()
        pacing.update(anchor_time=time.time(), anchor_sample=0, block_period=period, block_samples=BLOCK)
        data = np.zeros((BLOCK, 6))
        for k in range(1 << 62):
            deadline = t0 + k * period
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            data[:, 0] = np.sin(2 * np.pi * (k * BLOCK + np.arange(BLOCK)) / RATE)
            loop.call_soon_threadsafe(publish, encode_frame(data, first=k * BLOCK, sample_rate=RATE))

    @app.get("/pacing")
    def get_pacing() -> dict[str, Any]:
        return {"pacing": pacing, "block_samples": BLOCK}

    @app.websocket("/stream")
    async def stream(ws: WebSocket) -> None:
        await ws.accept()
        client = _Client()

        async def send() -> None:
            while True:
                if not client.queue:
                    client.wake.clear()
                    await client.wake.wait()
                    continue
                await ws.send_bytes(client.queue.popleft())

        async def receive() -> None:
            while (await ws.receive())["type"] != "websocket.disconnect":
                pass

        clients.add(client)
        tasks = [asyncio.create_task(send()), asyncio.create_task(receive())]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        except WebSocketDisconnect:
            pass
        finally:
            clients.discard(client)
            for task in tasks:
                task.cancel()

    return app


if __name__ == "__main__":
    uvicorn.run(
        create_app(),
        host="127.0.0.1",
        port=int(sys.argv[1]),
        ws_per_message_deflate=False,
        log_level="warning",
    )
