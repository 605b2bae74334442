"""The service under attack on loopback (issue 10): non-finite numbers, deep nesting, oversized chunked
bodies, cross-site writes, DNS rebinding, forwarded headers, token guessing, file modes, viser's own port.

All against real servers: conftest's shared one, fresh ones from its factory, and real ``stagelab serve``
processes where the command line's flags are what is tested.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import pytest
import viser
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from .helpers import wait_for
from .test_scene import listening

if TYPE_CHECKING:
    from .conftest import RunningServer

REPO = Path(__file__).resolve().parents[2]
PIEZO = "piezo-x"
JSON = {"Content-Type": "application/json"}
FOREIGN = "http://127.0.0.1:8799"


def nested(depth: int) -> str:
    """A JSON object ``depth`` levels deep: {"a": {"a": ... {} ...}}."""
    return '{"a":' * (depth - 1) + "{}" + "}" * (depth - 1)


# (method, path, raw body, the field the 422 must name, whether the route needs the token)
NON_FINITE = [
    ("POST", "/api/login", '{"token": 1e309}', ["body", "token"], False),
    (
        "POST",
        "/api/shapers/design",
        '{"source": "step", "overshoot": 0.2, "peak_time": 1e309}',
        ["body", "peak_time"],
        False,
    ),
    ("POST", f"/api/rigs/{PIEZO}/setpoint", '{"position": 1e309}', ["body", "position"], True),
    (
        "POST",
        f"/api/rigs/{PIEZO}/faults",
        '{"kind": "sensor_nan", "duration": 1e309}',
        ["body", "duration"],
        True,
    ),
    ("PUT", f"/api/rigs/{PIEZO}/time_scale", '{"time_scale": 1e309}', ["body", "time_scale"], True),
    ("POST", f"/api/rigs/{PIEZO}/disturbances", '{"noise_std": 1e309}', ["body", "noise_std"], True),
    ("POST", f"/api/rigs/{PIEZO}/disturbances", '{"plant": {"hysteresis": -1e309}}', ["body", "plant"], True),
    (
        "PUT",
        f"/api/rigs/{PIEZO}/controller",
        '{"name": "pi", "params": {"kp": 1e309}}',
        ["body", "params"],
        True,
    ),
    ("PATCH", f"/api/rigs/{PIEZO}/controller/params", '{"params": {"kp": 1e309}}', ["body", "params"], True),
    (
        "POST",
        f"/api/rigs/{PIEZO}/experiments",
        '{"controller": {"name": "pi"}, "setpoints": [1e-6, 1e309]}',
        ["body", "setpoints", 1],
        True,
    ),
    (
        "POST",
        "/api/simulations",
        '{"plant": {"model": "piezo_cruciform"}, "controller": {"name": "pi"}, "setpoint": 1e309,'
        ' "duration": 0.01}',
        ["body", "setpoint"],
        True,
    ),
    (
        "POST",
        "/api/analysis/linearize",
        '{"plant": {"model": "piezo_cruciform"}, "controller": {"name": "pi", "params": {"kp": 1e309}}}',
        ["body", "controller", "params", "kp"],
        True,
    ),
]


def _locs(response: httpx.Response) -> list[list[Any]]:
    detail = response.json()["detail"]
    assert isinstance(detail, list), detail
    return [error["loc"] for error in detail]


@pytest.mark.parametrize(
    ("method", "path", "body", "loc", "protected"), NON_FINITE, ids=lambda v: str(v)[:40]
)
def test_non_finite_numbers_are_a_422_naming_the_field(
    stagelab_server: tuple[str, str], method: str, path: str, body: str, loc: list[Any], protected: bool
) -> None:
    base_url, token = stagelab_server
    with httpx.Client(base_url=base_url, timeout=30) as http:
        anonymous = http.request(method, path, content=body.encode(), headers=JSON)
        assert anonymous.status_code == (401 if protected else 422), anonymous.text
        if not protected:
            assert loc in _locs(anonymous), anonymous.text
        answer = http.request(
            method, path, content=body.encode(), headers={**JSON, "Authorization": f"Bearer {token}"}
        )
        assert answer.status_code == 422, answer.text
        assert any(found[: len(loc)] == loc for found in _locs(answer)), answer.text
        assert "inf" in answer.text.lower() or "finite" in answer.text.lower()
        status = http.get(f"/api/rigs/{PIEZO}").json()
        assert status["trip"] is None, status  # nothing reached the rig


def test_a_two_axis_scenario_on_the_one_axis_route_is_a_422_naming_the_plant(
    stagelab_server: tuple[str, str],
) -> None:
    base_url, token = stagelab_server
    body = {"plant": {"model": "hybrid_xy"}, "controller": {"name": "split"}, "setpoint": [1e-6, 0.0]}
    answer = httpx.post(
        f"{base_url}/api/simulations", json=body, headers={"Authorization": f"Bearer {token}"}, timeout=30
    )
    assert answer.status_code == 422, answer.text
    assert ["body", "plant", "model"] in _locs(answer), answer.text


def test_a_huge_linearization_gain_is_a_422_naming_it(stagelab_server: tuple[str, str]) -> None:
    base_url, token = stagelab_server
    body = {"plant": {"model": "piezo_cruciform"}, "controller": {"name": "pi", "params": {"kp": 1e308}}}
    answer = httpx.post(
        f"{base_url}/api/analysis/linearize",
        json=body,
        headers={"Authorization": f"Bearer {token}"},
        timeout=30,
    )
    assert answer.status_code == 422, answer.text
    assert ["body", "controller", "params", "kp"] in _locs(answer), answer.text


def test_deeply_nested_bodies_are_a_422(stagelab_server: tuple[str, str]) -> None:
    base_url, token = stagelab_server
    headers = {**JSON, "Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=base_url, timeout=30) as http:
        for path, body in (
            (f"/api/rigs/{PIEZO}/controller/params", '{"params": ' + nested(900) + "}"),
            ("/api/simulations", "[" * 5000 + "]" * 5000),
            ("/api/login", '{"token": ' + nested(900) + "}"),
        ):
            answer = http.request(
                "PATCH" if "params" in path else "POST", path, content=body.encode(), headers=headers
            )
            assert answer.status_code == 422, answer.text[:300]
            assert _locs(answer) == [["body"]], answer.text[:300]
            assert "nested" in answer.text
        # a body of ordinary depth, brackets inside its strings included, still goes through
        answer = http.post("/api/login", content=b'{"token": "' + b"[" * 200 + b'"}', headers=JSON)
        assert answer.status_code == 401, answer.text


def _chunked_request(base_url: str, path: str, chunks: Iterator[bytes], finish: bool) -> bytes:
    """Send ``chunks`` as a chunked body over a raw socket (ending it if ``finish``) and return what the
    server answers within 20 s (the server may answer, and close, before the body is complete)."""
    host, port = base_url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=20) as sock:
        head = f"POST {path} HTTP/1.1\r\nHost: {host}:{port}\r\nContent-Type: application/json\r\n"
        sock.sendall((head + "Transfer-Encoding: chunked\r\n\r\n").encode())
        try:
            for chunk in chunks:
                sock.sendall(b"%x\r\n%s\r\n" % (len(chunk), chunk))
            if finish:
                sock.sendall(b"0\r\n\r\n")
        except OSError:  # the server has answered and closed: read what it said
            pass
        answer = b""
        try:
            while not answer.endswith(b"}") or b"\r\n\r\n" not in answer:
                data = sock.recv(65536)
                if not data:
                    break
                answer += data
        except TimeoutError:
            pass
        return answer


def test_a_chunked_body_over_the_limit_is_refused_as_it_arrives(stagelab_server: tuple[str, str]) -> None:
    base_url, _ = stagelab_server

    def body(megabytes: float) -> Iterator[bytes]:
        yield b'{"token": "'
        for _ in range(int(megabytes * 16)):
            yield b"x" * 65536

    # 1.5 MB without the end of the body: the answer comes once 1 MB has arrived, not at the end
    answer = _chunked_request(base_url, "/api/login", body(1.5), finish=False)
    assert answer.startswith(b"HTTP/1.1 413"), answer[:300]
    assert len(answer) < 2000
    answer = _chunked_request(base_url, "/api/shapers/design", body(3), finish=True)
    assert answer.startswith(b"HTTP/1.1 413"), answer[:300]
    # just under the limit is read and answered normally (a 422: the token is too long)
    small = httpx.post(f"{base_url}/api/login", content=(b"x" * 900_000 for _ in range(1)), headers=JSON)
    assert small.status_code == 422 and len(small.content) < 10_000, small.text[:300]


def _stream_url(base_url: str) -> str:
    return base_url.replace("http://", "ws://") + f"/api/rigs/{PIEZO}/stream?decimation=1000"


def _next_reply(ws: Any) -> dict[str, Any]:
    import json

    while True:
        message = ws.recv(timeout=10)
        if isinstance(message, str):
            parsed: dict[str, Any] = json.loads(message)
            if parsed["type"] == "reply":
                return parsed


def test_nested_brackets_on_the_stream_get_an_error_and_the_stream_stays_open(
    stagelab_server: tuple[str, str],
) -> None:
    base_url, token = stagelab_server
    with connect(
        _stream_url(base_url),
        additional_headers={"Authorization": f"Bearer {token}"},
        open_timeout=10,
        proxy=None,
    ) as ws:
        ws.send("[" * 1000 + "]" * 1000)
        reply = _next_reply(ws)
        assert reply["ok"] is False and reply["error"]["field"] == "message", reply
        ws.send('{"type": "command", "id": 7, "command": "params", "params": ' + nested(900) + "}")
        reply = _next_reply(ws)
        assert reply["ok"] is False and reply["error"]["field"] == "message", reply
        assert "nested" in reply["error"]["message"]
        ws.send('{"type": "config", "id": 8, "decimation": 500}')
        reply = _next_reply(ws)
        assert reply == {
            "type": "reply",
            "id": 8,
            "ok": True,
            "result": {"decimation": 500, "sample_rate": 10000.0},
        }


# ---- cross-site writes and DNS rebinding ------------------------------------------------------------------


@pytest.fixture
def cookie(stagelab_server: tuple[str, str]) -> str:
    """A browser session's cookie, got from ``POST /api/login`` sent from the service's own page."""
    base_url, token = stagelab_server
    answer = httpx.post(f"{base_url}/api/login", json={"token": token}, headers={"Origin": base_url})
    assert answer.status_code == 200, answer.text
    return answer.cookies["stagelab_token"]


def test_a_cookie_write_from_another_port_is_refused(stagelab_server: tuple[str, str], cookie: str) -> None:
    base_url, token = stagelab_server
    path = f"/api/rigs/{PIEZO}/loop/reset"  # a write that moves nothing
    with httpx.Client(base_url=base_url, cookies={"stagelab_token": cookie}, timeout=30) as browser:
        refused = browser.post(path, headers={"Origin": FOREIGN, "Sec-Fetch-Site": "same-site"})
        assert refused.status_code == 403 and refused.json()["field"] == "origin", refused.text
        assert browser.post(path).status_code == 403  # a cookie alone, neither Origin nor Sec-Fetch-Site
        assert browser.post(path, headers={"Sec-Fetch-Site": "cross-site"}).status_code == 403
        assert browser.post(path, headers={"Origin": "null"}).status_code == 403
        assert browser.post(path, headers={"Origin": base_url}).status_code == 200
        assert browser.post(path, headers={"Sec-Fetch-Site": "same-origin"}).status_code == 200
        login = browser.post("/api/login", json={"token": token}, headers={"Origin": FOREIGN})
        assert login.status_code == 403, login.text
    # scripts present the token in a header and send no Origin
    bearer = httpx.post(f"{base_url}{path}", headers={"Authorization": f"Bearer {token}"})
    assert bearer.status_code == 200, bearer.text


def test_a_cookie_stream_command_from_another_port_is_refused(
    stagelab_server: tuple[str, str], cookie: str
) -> None:
    base_url, _ = stagelab_server
    with pytest.raises(InvalidStatus) as refused:
        connect(
            _stream_url(base_url),
            origin=FOREIGN,  # type: ignore[arg-type]
            additional_headers={"Cookie": f"stagelab_token={cookie}"},
            open_timeout=10,
            proxy=None,
        )
    assert refused.value.response.status_code == 403


def test_a_foreign_host_gets_nothing(stagelab_server: tuple[str, str], cookie: str) -> None:
    base_url, token = stagelab_server
    port = base_url.rsplit(":", 1)[1]
    with httpx.Client(base_url=base_url, timeout=30) as http:
        for path in ("/api/audit", "/api/rigs", "/"):
            answer = http.get(path, headers={"Host": f"evil.example:{port}"})
            assert answer.status_code == 400 and answer.json()["field"] == "host", answer.text
            assert "evil.example" in answer.json()["detail"]
        answer = http.post(
            f"/api/rigs/{PIEZO}/loop/reset",
            headers={
                "Host": "evil.example",
                "Origin": "http://evil.example",
                "Cookie": f"stagelab_token={cookie}",
            },
        )
        assert answer.status_code == 400, answer.text
        for host in (f"localhost:{port}", f"127.0.0.1:{port}", "127.0.0.1"):
            assert http.get("/api/audit?limit=1", headers={"Host": host}).status_code == 200, host
    handshake = (
        f"GET /api/rigs/{PIEZO}/stream HTTP/1.1\r\nHost: evil.example\r\nUpgrade: websocket\r\n"
        "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
        f"Authorization: Bearer {token}\r\n\r\n"
    )
    with socket.create_connection(("127.0.0.1", int(port)), timeout=10) as sock:
        sock.sendall(handshake.encode())
        assert sock.recv(4096).startswith(b"HTTP/1.1 400"), "the stream was opened for a foreign Host"


def test_allowed_hosts_and_origins_are_configurable(
    stagelab_server_factory: Callable[..., RunningServer],
) -> None:
    server = stagelab_server_factory(
        STAGELAB_ALLOWED_HOSTS='["console.lab.example"]',
        STAGELAB_ALLOWED_ORIGINS='["https://console.lab.example"]',
    )
    with httpx.Client(base_url=server.base_url, timeout=30) as http:
        assert http.get("/api/health", headers={"Host": "console.lab.example"}).status_code == 200
        assert http.get("/api/health", headers={"Host": "other.lab.example"}).status_code == 400
        cookie = http.post("/api/login", json={"token": server.token}).cookies["stagelab_token"]
        path = f"/api/rigs/{PIEZO}/loop/reset"
        headers = {"Cookie": f"stagelab_token={cookie}", "Host": "console.lab.example"}
        assert (
            http.post(path, headers={**headers, "Origin": "https://console.lab.example"}).status_code == 200
        )
        assert http.post(path, headers={**headers, "Origin": "https://other.lab.example"}).status_code == 403


# ---- forwarded headers ----------


@contextlib.contextmanager
def _serve(directory: Path, *flags: str) -> Iterator[tuple[str, str]]:
    """A real ``stagelab serve`` on a free loopback port with ``flags``: (base URL, token); stopped after."""
    token = secrets.token_urlsafe(24)
    env = {k: v for k, v in os.environ.items() if not k.startswith("STAGELAB_")}
    env.update(
        {"STAGELAB_TOKEN": token, "STAGELAB_DATA_DIR": str(directory / "data"), "STAGELAB_SCENE": "false"}
    )
    directory.mkdir(parents=True)
    log = directory / "serve.log"
    with log.open("wb") as out:
        process = subprocess.Popen(
            [sys.executable, "-m", "backend.cli", "serve", "--port", "0", *flags],
            cwd=REPO,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
        )

    def serving() -> str | None:
        assert process.poll() is None, log.read_text()
        match = re.search(r"serving on (http://[\d.]+:\d+)", log.read_text())
        return match.group(1) if match else None

    def ready() -> bool:
        try:
            rigs = httpx.get(f"{base_url}/api/health", timeout=5).json()["rigs"]
            return bool(rigs) and all(rig["ready"] for rig in rigs.values())
        except httpx.TransportError:
            return False

    try:
        base_url = wait_for(serving, 180, "stagelab serve to listen")
        wait_for(ready, 180, "stagelab serve's rigs")
        yield base_url, token
    finally:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(30)


def _who_after_a_command(base_url: str, token: str) -> str:
    headers = {
        "Authorization": f"Bearer {token}",
        "X-Forwarded-For": "203.0.113.9",
        "Forwarded": "for=203.0.113.9",
    }

    def logged() -> str | None:
        with httpx.Client(base_url=base_url, timeout=30) as http:
            assert http.post(f"/api/rigs/{PIEZO}/loop/reset", headers=headers).status_code == 200
            rows = http.get("/api/audit", params={"rig": PIEZO, "limit": 1}).json()
        return str(rows[0]["who"]) if rows else None

    return wait_for(logged, 30, "the audit row")


def test_forwarded_headers_are_trusted_only_when_configured(tmp_path: Path) -> None:
    for flags, expected in (
        ((), "operator@127.0.0.1"),
        (("--forwarded-allow-ips", "127.0.0.1"), "operator@203.0.113.9"),
    ):
        with _serve(tmp_path / str(len(flags)), *flags) as (base_url, token):
            assert _who_after_a_command(base_url, token) == expected


# ---- token guessing ----------


def test_wrong_tokens_are_throttled_and_the_right_one_is_not(
    stagelab_server_factory: Callable[..., RunningServer],
) -> None:
    server = stagelab_server_factory(STAGELAB_SCENE="false")
    right = {"Authorization": f"Bearer {server.token}"}
    with httpx.Client(base_url=server.base_url, timeout=30) as http:
        assert all(http.get("/api/session", headers=right).json()["role"] == "operator" for _ in range(100))
        # the same stale value again and again is one wrong guess, not a hundred
        stale = [http.get("/api/session", headers={"Authorization": "Bearer stale"}) for _ in range(50)]
        assert {r.json()["role"] for r in stale} == {"anonymous"}, {r.status_code for r in stale}
        guesses = [http.post("/api/login", json={"token": secrets.token_urlsafe(24)}) for _ in range(40)] + [
            http.post(f"/api/rigs/{PIEZO}/arm", headers={"Authorization": f"Bearer {i}"}) for i in range(40)
        ]
        codes = [r.status_code for r in guesses]
        assert codes[:5] == [401] * 5 and codes.count(429) >= 60, codes
        throttled = next(r for r in guesses if r.status_code == 429)
        retry = float(throttled.headers["Retry-After"])
        assert 0 < retry <= 5
        assert http.get("/api/session", headers=right).status_code == 429  # no oracle while throttled
        assert http.get("/api/rigs").status_code == 200  # anonymous reads go on
        time.sleep(retry + 0.2)
        assert http.get("/api/session", headers=right).json()["role"] == "operator"


# ---- files and viser's own port ----------------------------------------------------------------------------


def test_the_database_files_are_private(stagelab_process: RunningServer) -> None:
    found = {p.name: p.stat().st_mode & 0o777 for p in stagelab_process.data_dir.glob("stagelab.db*")}
    assert {"stagelab.db", "stagelab.db-wal"} <= set(found), found  # WAL: open while the service runs
    assert set(found.values()) == {0o600}, found


def test_viser_s_own_port_refuses_a_direct_websocket(stagelab_process: RunningServer) -> None:
    backend_port = int(stagelab_process.base_url.rsplit(":", 1)[1])
    ((_, port),) = {s for s in listening(stagelab_process.process.pid) if s[1] != backend_port}
    protocol = Subprotocol(f"viser-v{viser.__version__}")
    for origin in (None, "http://127.0.0.1:8799"):
        with connect(
            f"ws://127.0.0.1:{port}",
            subprotocols=[protocol],
            origin=origin,  # type: ignore[arg-type]
            open_timeout=5,
            proxy=None,
            max_size=None,
        ) as ws:
            with pytest.raises(ConnectionClosed) as closed:
                while True:
                    message = ws.recv(timeout=5)
                    assert not isinstance(message, bytes), "viser sent its scene to a direct connection"
            assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008
