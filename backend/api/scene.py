"""The 3D view's routes: ``GET /api/scene``, and viser's page and WebSocket proxied under ``/scene/``.

viser listens on loopback only and checks neither a token nor the Origin; it closes every WebSocket but
the proxy's (which carries the process's secret, :data:`backend.scene.PROXY_HEADER`), so a browser never
talks to it directly: its page comes through ``GET /scene/`` and its WebSocket through ``WS /scene`` (the
viser client connects to its page's URL without the trailing slash). There the backend's access
rules apply: the Origin allowlist, anonymous access by configuration, no token in a URL. The proxy
passes viser's messages to the browser and none back: the scene has no controls, and the browser's
messages (its camera, clicks, a share-link request) have no business reaching viser. They are read,
to notice a disconnect, and refused when larger than ``max_ws_message_bytes``. The page gets a
Content-Security-Policy that lets it connect to this origin only: viser's client would otherwise
follow a ``?websocket=`` URL parameter to any server.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Literal
from urllib.parse import quote

import httpx
from fastapi import APIRouter, FastAPI, HTTPException, Request, Response, WebSocket, status
from fastapi.responses import RedirectResponse
from pydantic import BaseModel, Field
from starlette.websockets import WebSocketDisconnect
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake
from websockets.typing import Subprotocol

from backend.api.deps import SettingsDep
from backend.auth import Reader, receive_capped, refuse_websocket, websocket_refusal
from backend.scene import HOST, PROXY_HEADER, StageScene

router = APIRouter(tags=["scene"])
PATH = "/scene/"
UPSTREAM_TIMEOUT = 5.0
"""s to connect to viser or get a file from it."""
UPSTREAM_MAX_MESSAGE = 16 * 2**20
"""Bytes: the largest message taken from viser (the whole scene on connect is a few kB)."""
PAGE_HEADERS = {
    "Content-Security-Policy": "connect-src 'self' data: blob:; frame-ancestors 'self'",
    "X-Content-Type-Options": "nosniff",
    "Cache-Control": "no-cache",
}


class SceneRig(BaseModel):
    """How one rig is drawn."""

    exaggeration: float = Field(..., description="Displacements are drawn this many times larger")
    axis: Literal["x"] = Field(..., description="Scene axis of the rig's motion")
    position: float | None = Field(..., description="Measured position the scene shows, m (None: none yet)")
    scene_x: float | None = Field(..., description="Where the moving part is drawn, scene m (None: not yet)")


class SceneStatus(BaseModel):
    """The 3D view: whether it runs, where the panel embeds it, how each rig is drawn."""

    enabled: bool = Field(..., description="True while the viser server runs (setting STAGELAB_SCENE)")
    path: str = Field(..., description="Where the panel embeds the view, on this origin")
    rigs: dict[str, SceneRig] = Field(..., description="By rig id (none while the view is off)")


def _scene(app: FastAPI) -> StageScene | None:
    """The running 3D view of ``app`` (None: off or stopped)."""
    scene: StageScene | None = app.state.scene
    return scene if scene is not None and scene.port is not None else None


@router.get("/api/scene")
def scene_status(request: Request, who: Reader) -> SceneStatus:
    """The 3D view's state and each rig's exaggeration factor and last drawn position (read-only)."""
    scene = _scene(request.app)
    if scene is None:
        return SceneStatus(enabled=False, path=PATH, rigs={})
    return SceneStatus(enabled=True, path=PATH, rigs={k: SceneRig(**v) for k, v in scene.status().items()})


@router.get("/scene", include_in_schema=False)
def scene_root(who: Reader) -> RedirectResponse:
    """The view lives at ``/scene/`` (its client derives the WebSocket URL from it)."""
    return RedirectResponse(PATH)


@router.get("/scene/{path:path}", include_in_schema=False)
async def scene_file(path: str, request: Request, who: Reader) -> Response:
    """viser's client files (one self-contained page), fetched from the loopback viser server."""
    scene = _scene(request.app)
    if scene is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "the 3D view is off (STAGELAB_SCENE)")
    url = f"http://{HOST}:{scene.port}/{quote(path)}"
    headers = {
        "Accept-Encoding": "gzip" if "gzip" in request.headers.get("accept-encoding", "") else "identity"
    }
    try:
        async with (
            httpx.AsyncClient(timeout=UPSTREAM_TIMEOUT, trust_env=False) as client,
            client.stream("GET", url, headers=headers) as upstream,
        ):
            body = b"".join([chunk async for chunk in upstream.aiter_raw()])
    except httpx.HTTPError as e:
        raise HTTPException(status.HTTP_502_BAD_GATEWAY, f"the 3D view does not answer: {e}") from None
    if upstream.status_code != status.HTTP_200_OK:
        raise HTTPException(upstream.status_code, f"no file {path!r} in the 3D view")
    return Response(
        body,
        media_type=upstream.headers.get("content-type"),
        headers={
            "Content-Encoding": upstream.headers.get("content-encoding", "identity"),
            "Vary": "Accept-Encoding",
            **PAGE_HEADERS,
        },
    )


async def _to_browser(upstream: ClientConnection, ws: WebSocket) -> tuple[int, str] | None:
    """Pass viser's messages on until viser closes (its close code and reason, e.g. 1002 for a client of
    another viser version) or the browser leaves (None)."""
    try:
        async for message in upstream:
            if isinstance(message, bytes):
                await ws.send_bytes(message)
            else:
                await ws.send_text(message)
    except ConnectionClosed:
        pass
    except (WebSocketDisconnect, RuntimeError, OSError):
        return None
    return upstream.close_code or 1011, upstream.close_reason or "the 3D view closed"


async def _from_browser(ws: WebSocket, limit: int) -> tuple[int, str] | None:
    """Read (and drop) the browser's messages until it leaves (None) or sends one over ``limit`` bytes."""
    while True:
        message = await receive_capped(ws, limit)
        if message is None or isinstance(message, tuple):
            return message


@router.websocket("/scene")
async def scene_socket(ws: WebSocket, settings: SettingsDep) -> None:
    """viser's WebSocket, proxied one way (viser to the browser) under the backend's access rules."""
    refusal = websocket_refusal(ws, settings)
    if refusal is not None:
        await refuse_websocket(ws, *refusal)
        return
    scene = _scene(ws.app)
    if scene is None:
        await refuse_websocket(ws, 404, "scene", "the 3D view is off (STAGELAB_SCENE)")
        return
    try:
        upstream = await connect(
            f"ws://{HOST}:{scene.port}",
            subprotocols=[Subprotocol(p) for p in ws.scope.get("subprotocols", [])] or None,
            compression=None,
            proxy=None,
            open_timeout=UPSTREAM_TIMEOUT,
            max_size=UPSTREAM_MAX_MESSAGE,
            additional_headers={PROXY_HEADER: scene.secret},
        )
    except (OSError, InvalidHandshake, TimeoutError) as e:
        await refuse_websocket(ws, 502, "scene", f"the 3D view does not answer: {e}")
        return
    async with upstream:
        await ws.accept(subprotocol=upstream.subprotocol)
        tasks = {
            asyncio.create_task(_to_browser(upstream, ws)),
            asyncio.create_task(_from_browser(ws, settings.max_ws_message_bytes)),
        }
        done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        for task in pending:
            task.cancel()
        await asyncio.gather(*pending, return_exceptions=True)
        close = next(iter(done)).result()  # neither task raises
    if close is not None:
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await ws.close(code=close[0], reason=close[1])
