"""The gate in front of every route (an ASGI middleware): which ``Host`` the service answers to, where a
cookie-authenticated write may come from, how large and how deep a request body may be (README, "Access").

- **Host.** A request (HTTP or WebSocket) whose ``Host`` names neither a loopback name, the bound host, an
  IP address nor one of ``allowed_hosts`` gets a 400 naming ``host``: a page that rebinds its own DNS name
  to 127.0.0.1 (``Host: evil.example``) gets nothing.
- **Origin.** A write (POST, PUT, PATCH, DELETE) with an ``Origin`` header must come from the service's own
  origin (the ``Host`` it was sent to) or one of ``allowed_origins``; a write authenticated by the session
  cookie alone must also say where it comes from (``Origin``, or ``Sec-Fetch-Site: same-origin``). Else
  403 naming ``origin``. Clients presenting the token in an ``Authorization`` header send no Origin and
  need none: a page on another origin cannot set that header without a CORS preflight, which the
  service never grants.
- **Body.** The bytes received are counted as they arrive: past ``max_request_bytes`` the request gets a
  413 at once, whatever ``Content-Length`` said (or a chunked body did not say). A JSON body nested
  deeper than ``max_json_depth`` arrays or objects gets a 422 before any route parses it.
"""

from __future__ import annotations

import ipaddress

import numpy as np
from starlette.datastructures import Headers
from starlette.requests import cookie_parser
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send
from starlette.websockets import WebSocket

from backend.auth import COOKIE, origin_allowed, refuse_websocket
from backend.settings import Settings

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
LOOPBACK_NAMES = frozenset({"localhost", "localhost.localdomain", "ip6-localhost"})
_STEP = np.zeros(256, np.int8)
_STEP[[ord("["), ord("{")]] = 1
_STEP[[ord("]"), ord("}")]] = -1


def json_depth(text: str | bytes) -> int:
    """How deep arrays and objects nest in JSON ``text`` (brackets inside strings do not count)."""
    data = text.encode() if isinstance(text, str) else text
    # without its escaped backslashes and then its escaped quotes, every quote left opens or closes a string
    codes = np.frombuffer(data.replace(b"\\\\", b"").replace(b'\\"', b""), np.uint8)
    inside = np.cumsum(codes == ord('"')) % 2 == 1
    steps = np.where(inside, 0, _STEP[codes]).astype(np.int32)
    return int(np.cumsum(steps).max(initial=0))


def too_deep(text: str | bytes, limit: int) -> str | None:
    """Why ``text`` is refused for nesting deeper than ``limit`` (None: it is not too deep)."""
    if json_depth(text) > limit:
        return f"nested deeper than {limit} levels of arrays or objects"
    return None


def host_name(host: str) -> str:
    """The name of a ``Host`` header without its port, lower case (``[::1]:8000`` -> ``::1``)."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[1 : host.find("]")] if "]" in host else host
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def host_allowed(host: str, settings: Settings) -> bool:
    """Whether the service answers to ``Host: host``: loopback names, the bound host, IP addresses (which
    no DNS name can rebind) and ``allowed_hosts``."""
    name = host_name(host)
    named = {*LOOPBACK_NAMES, settings.host.lower(), *(h.lower() for h in settings.allowed_hosts)}
    if name in named:
        return True
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


class Gate:
    """ASGI middleware: the Host, Origin and body rules of the module docstring, before any route."""

    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app = app
        self.settings = settings

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        host = headers.get("host", "")
        if not host_allowed(host, self.settings):
            message = f"host {host_name(host)!r} is not allowed (STAGELAB_ALLOWED_HOSTS)"
            await self._refuse(scope, receive, send, 400, "host", message)
            return
        if scope["type"] == "websocket":  # its Origin and token: backend.auth.websocket_refusal
            await self.app(scope, receive, send)
            return
        if scope["method"] not in SAFE_METHODS:
            refusal = self._foreign(headers, host)
            if refusal is not None:
                await self._refuse(scope, receive, send, 403, "origin", refusal)
                return
        limit = self.settings.max_request_bytes
        length = headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > limit):
            await self._refuse(scope, receive, send, 413, "body", f"request body larger than {limit} bytes")
            return
        received = await _receive_body(receive, limit)
        if received is None:
            await self._refuse(scope, receive, send, 413, "body", f"request body larger than {limit} bytes")
            return
        deep = too_deep(b"".join(m.get("body", b"") for m in received), self.settings.max_json_depth)
        if deep is not None:
            response = JSONResponse({"detail": [{"loc": ["body"], "msg": deep, "type": "value_error"}]}, 422)
            await response(scope, receive, send)
            return

        async def replay() -> Message:
            return received.pop(0) if received else await receive()

        await self.app(scope, replay, send)

    def _foreign(self, headers: Headers, host: str) -> str | None:
        """Why a write must be refused for where it comes from (None: it may go on)."""
        origin = headers.get("origin")
        if origin is not None:
            if origin_allowed(origin, host, self.settings):
                return None
            return f"origin {origin!r} is not allowed (STAGELAB_ALLOWED_ORIGINS)"
        cookie_only = "authorization" not in headers and COOKIE in cookie_parser(headers.get("cookie", ""))
        if cookie_only and headers.get("sec-fetch-site") != "same-origin":
            return "a write with the session cookie must come from the console's page (Origin header)"
        return None

    @staticmethod
    async def _refuse(
        scope: Scope, receive: Receive, send: Send, code: int, field: str, message: str
    ) -> None:
        if scope["type"] == "websocket":
            await refuse_websocket(WebSocket(scope, receive, send), code, field, message)
        else:
            await JSONResponse({"detail": message, "field": field}, code)(scope, receive, send)


async def _receive_body(receive: Receive, limit: int) -> list[Message] | None:
    """The request's messages up to the end of its body, or None once more than ``limit`` bytes came."""
    messages: list[Message] = []
    size = 0
    while True:
        message = await receive()
        messages.append(message)
        if message["type"] != "http.request":
            return messages
        size += len(message.get("body", b""))
        if size > limit:
            return None
        if not message.get("more_body", False):
            return messages
