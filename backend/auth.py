"""Access: one operator token; without it a client may only read (or nothing, by configuration).

The token comes from ``STAGELAB_TOKEN`` or is generated on first start, stored in the data folder
(mode 0600) and printed once. Clients present it as ``Authorization: Bearer <token>`` or, in a
browser, as the ``stagelab_token`` cookie set by ``POST /api/login``; never in a URL.

Wrong tokens are throttled per client address (:class:`Throttle`): after ``auth_burst`` different wrong
values, a client may try one more every ``auth_refill`` s; meanwhile every request of it that presents a
token, right or wrong, gets a 429 with ``Retry-After`` (so the answers tell a guesser nothing). The Host,
Origin and body rules in front of every route are :mod:`backend.guard`'s.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
import secrets
import sys
import threading
import time
from collections import OrderedDict
from pathlib import Path
from typing import Annotated

from fastapi import Depends, HTTPException, Request, WebSocket, status
from fastapi.responses import JSONResponse
from starlette.requests import HTTPConnection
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
    """True when the request or handshake carries the operator token (not throttled: see :func:`check`)."""
    presented = _presented(headers, cookies)
    return presented is not None and hmac.compare_digest(presented.encode(), token.encode())


class Throttle:
    """Wrong tokens per client address: a burst of ``burst`` different wrong values, then one more every
    ``refill`` s. A value already refused for that client does not count again (a stale cookie is one
    mistake, not one per request). Thread-safe: sync dependencies run in a thread pool."""

    REMEMBERED = 4096
    """Refused (client, value digest) pairs remembered, newest kept."""

    def __init__(self, burst: int, refill: float) -> None:
        self.burst = burst
        self.refill = refill
        self._lock = threading.Lock()
        self._credit: dict[str, tuple[float, float]] = {}  # client -> (credit, monotonic time of it)
        self._refused: OrderedDict[tuple[str, bytes], None] = OrderedDict()

    def _credit_now(self, client: str) -> float:
        credit, at = self._credit.get(client, (float(self.burst), 0.0))
        now = time.monotonic()
        return min(float(self.burst), credit + (now - at) / self.refill)

    def retry_after(self, client: str) -> float:
        """s until ``client`` may present a token again (0: now)."""
        with self._lock:
            return max(0.0, (1.0 - self._credit_now(client)) * self.refill)

    def failed(self, client: str, presented: str) -> None:
        """``client`` presented the wrong value ``presented``."""
        key = (client, hashlib.sha256(presented.encode()).digest())
        with self._lock:
            if key in self._refused:
                self._refused.move_to_end(key)
                return
            self._refused[key] = None
            if len(self._refused) > self.REMEMBERED:
                self._refused.popitem(last=False)
            self._credit[client] = (self._credit_now(client) - 1.0, time.monotonic())


def check(conn: HTTPConnection, presented: str | None = None) -> bool:
    """Whether ``conn`` carries the operator token (``presented``, else its header or cookie); False
    without one. A wrong one counts against the client; 429 while the client is throttled."""
    if presented is None:
        presented = _presented(conn.headers, conn.cookies)
        if presented is None:
            return False
    throttle: Throttle = conn.app.state.throttle
    client = conn.client.host if conn.client else "unknown"
    wait = throttle.retry_after(client)
    if wait > 0:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            f"too many wrong tokens from {client}: try again in {wait:.1f} s",
            headers={"Retry-After": str(math.ceil(wait))},
        )
    if hmac.compare_digest(presented.encode(), str(conn.app.state.token).encode()):
        return True
    throttle.failed(client, presented)
    return False


def identity(request: Request) -> str:
    """``operator`` with the token, ``anonymous`` otherwise (refused when anonymous access is 'none', and
    429 past ``anonymous_read_rate`` requests per second per client address)."""
    if check(request):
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
    if not check(request):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "this action needs the operator token",
            headers={"WWW-Authenticate": "Bearer"},
        )
    return f"operator@{request.client.host if request.client else 'unknown'}"


Reader = Annotated[str, Depends(identity)]
Operator = Annotated[str, Depends(operator)]


def origin_allowed(origin: str, host: str, settings: Settings) -> bool:
    """Whether ``origin`` is the service's own (the ``Host`` the request was sent to) or an allowed one."""
    return origin in settings.allowed_origins or origin.lower() in (f"http://{host}", f"https://{host}")


def websocket_refusal(ws: WebSocket, settings: Settings) -> tuple[int, str, str] | None:
    """Why a WebSocket handshake must be refused, as (HTTP status, field, message), or None: a foreign
    Origin (browsers send one; other clients none), a token in the URL, a throttled client, or no
    operator token while anonymous access is ``none``."""
    origin = ws.headers.get("origin")
    if origin is not None and not origin_allowed(origin, ws.headers.get("host", ""), settings):
        return 403, "origin", f"origin {origin!r} is not allowed"
    if "token" in ws.query_params:
        return 403, "token", "never put the token in a URL: use the Authorization header or the cookie"
    try:
        operator = check(ws)
    except HTTPException as e:
        return e.status_code, "token", str(e.detail)
    if settings.anonymous == "none" and not operator:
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
