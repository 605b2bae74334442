"""Access: one operator token; without it a client may only read (or nothing, by configuration).

The token comes from ``STAGELAB_TOKEN`` or is generated on first start, stored in the data folder
(mode 0600) and printed once. Clients present it as ``Authorization: Bearer <token>`` or, in a
browser, as the ``stagelab_token`` cookie set by ``POST /api/login``; never in a URL.
"""

from __future__ import annotations

import hmac
import os
import secrets
import sys
from pathlib import Path
from typing import Annotated

from fastapi import Depends, HTTPException, Request, WebSocket, status
from fastapi.responses import JSONResponse
from starlette.types import Message
from starlette.websockets import WebSocketDisconnect

from backend.ratelimit import RateLimiter, retry_after
from backend.settings import Settings

COOKIE = "stagelab_token"


def load_token(settings: Settings) -> str:
    """The operator token: from the settings, or the stored one, or a new one (printed once)."""
    if settings.token:
        return settings.token
    path = settings.data_dir / "operator-token"
    if path.exists():
        return path.read_text().strip()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    token = secrets.token_urlsafe(24)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token)
    print(f"stagelab: operator token (stored in {path}): {token}", file=sys.stderr, flush=True)
    return token


def _presented(headers: dict[str, str] | object, cookies: dict[str, str]) -> str | None:
    auth = headers.get("authorization", "") if hasattr(headers, "get") else ""
    if isinstance(auth, str) and auth.lower().startswith("bearer "):
        return auth[7:].strip()
    return cookies.get(COOKIE)


def is_operator(token: str, headers: object, cookies: dict[str, str]) -> bool:
    """True when the request or handshake carries the operator token."""
    presented = _presented(headers, cookies)
    return presented is not None and hmac.compare_digest(presented.encode(), token.encode())


def _token(request: Request) -> str:
    return str(request.app.state.token)


def identity(request: Request) -> str:
    """``operator`` with the token, ``anonymous`` otherwise (refused when anonymous access is 'none', and
    429 past ``anonymous_read_rate`` requests per second per client address)."""
    if is_operator(_token(request), request.headers, request.cookies):
        return "operator"
    if request.app.state.settings.anonymous == "none":
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "an operator token is required",
            headers={"WWW-Authenticate": "Bearer"},
        )
    limiter: RateLimiter = request.app.state.anonymous_reads
    wait = limiter.take(request.client.host if request.client else "unknown")
    if wait is not None:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            f"at most {limiter.rate:g} requests per second without a token",
            headers={"Retry-After": retry_after(wait)},
        )
    return "anonymous"


def operator(request: Request) -> str:
    """Dependency of every mutating route: the caller must hold the operator token."""
    if not is_operator(_token(request), request.headers, request.cookies):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "this action needs the operator token",
            headers={"WWW-Authenticate": "Bearer"},
        )
    return f"operator@{request.client.host if request.client else 'unknown'}"


Reader = Annotated[str, Depends(identity)]
Operator = Annotated[str, Depends(operator)]


def websocket_origin_allowed(ws: WebSocket, settings: Settings) -> bool:
    """Handshakes from a browser must come from an allowed Origin; non-browser clients send none."""
    origin = ws.headers.get("origin")
    return origin is None or origin in settings.origins


def websocket_refusal(ws: WebSocket, settings: Settings, token: str) -> tuple[int, str, str] | None:
    """Why a WebSocket handshake must be refused, as (HTTP status, field, message), or None: a foreign
    Origin, a token in the URL, or no operator token while anonymous access is ``none``."""
    if not websocket_origin_allowed(ws, settings):
        return 403, "origin", f"origin {ws.headers.get('origin')!r} is not allowed"
    if "token" in ws.query_params:
        return 403, "token", "never put the token in a URL: use the Authorization header or the cookie"
    if settings.anonymous == "none" and not is_operator(token, ws.headers, ws.cookies):
        return 401, "token", "an operator token is required"
    return None


async def refuse_websocket(ws: WebSocket, status_code: int, field: str, message: str) -> None:
    """Refuse a handshake: an HTTP error naming the field if the server can send one, else close 1008."""
    if "websocket.http.response" in ws.scope.get("extensions", {}):
        await ws.send_denial_response(
            JSONResponse({"detail": message, "field": field}, status_code=status_code)
        )
    else:
        await ws.close(code=1008, reason=f"{field}: {message}"[:120])


async def receive_capped(ws: WebSocket, limit: int) -> Message | tuple[int, str] | None:
    """The client's next message; None once it has left; (1009, reason) if it is over ``limit`` bytes
    (text counted as UTF-8)."""
    try:
        message = await ws.receive()
    except (WebSocketDisconnect, RuntimeError):
        return None
    if message["type"] == "websocket.disconnect":
        return None
    data, text = message.get("bytes"), message.get("text")
    size = len(data) if data is not None else len(text.encode()) if text is not None else 0
    return (1009, f"message larger than {limit} bytes") if size > limit else message


def token_file(settings: Settings) -> Path:
    """Where a generated token is stored."""
    return settings.data_dir / "operator-token"
