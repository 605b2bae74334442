"""The 3D view against a real server (conftest's ``stagelab_process``): viser on loopback only, its page
and WebSocket through the backend's proxy under the backend's access rules, the scene following the rigs.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

import httpx
import msgspec
import pytest
import viser
import zstandard
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Origin, Subprotocol

from backend.client import StagelabClient
from backend.scene import exaggeration

from .helpers import wait_for

if TYPE_CHECKING:
    from .conftest import RunningServer

PIEZO = "piezo-x"
VISER_PROTOCOL = Subprotocol(f"viser-v{viser.__version__}")


def listening(pid: int) -> set[tuple[str, int]]:
    """The (IPv4 address, port) of every TCP socket process ``pid`` listens on (from /proc)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except FileNotFoundError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = set()
    for table in ("tcp", "tcp6"):
        with open(f"/proc/{pid}/net/{table}") as f:
            for line in f.readlines()[1:]:
                fields = line.split()
                local, state, inode = fields[1], fields[3], fields[9]
                if state == "0A" and inode in inodes:  # 0A: LISTEN
                    address, port = local.split(":")
                    host = socket.inet_ntoa(bytes.fromhex(address)[::-1]) if len(address) == 8 else address
                    found.add((host, int(port, 16)))
    return found


def viser_messages(frame: bytes) -> list[dict[str, Any]]:
    """The messages of one viser frame: sizes (2 x 8 bytes), zstd-compressed msgpack, binary buffers."""
    size, compressed = int.from_bytes(frame[:8], "little"), int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + compressed], max_output_size=size)
    messages: list[dict[str, Any]] = msgspec.msgpack.decode(inner)["messages"]
    return messages


@pytest.fixture(scope="module")
def api(stagelab_server: tuple[str, str]) -> Iterator[StagelabClient]:
    with StagelabClient(*stagelab_server) as client:
        yield client


@pytest.fixture(scope="module", autouse=True)
def server_log_stays_clean(stagelab_process: RunningServer) -> Iterator[None]:
    """No error in the shared server's log while this module runs (proxied sockets come and go)."""
    start = stagelab_process.log_size()
    yield
    log = stagelab_process.log(start)
    assert "Traceback" not in log and "ERROR" not in log, log


def scene_socket(base_url: str, origin: str | None, **options: Any) -> ClientConnection:
    url = base_url.replace("http://", "ws://") + "/scene"
    return connect(
        url,
        origin=Origin(origin) if origin else None,
        subprotocols=[VISER_PROTOCOL],
        open_timeout=5,
        proxy=None,
        max_size=None,
        **options,
    )


def test_exaggeration_draws_the_travel_within_two_centimetres() -> None:
    assert exaggeration((-1.5e-3, 1.5e-3)) == 10.0  # the solenoid's +-1.5 mm: 15 mm in the scene
    assert exaggeration((-5e-6, 5e-6)) == 2000.0  # the piezo's +-5 um: 1 cm
    assert exaggeration((-1e-5, 2e-6)) == 2000.0  # the farther limit counts
    assert exaggeration((-0.1, 0.1)) == pytest.approx(0.2)


def test_viser_listens_on_loopback_only(stagelab_process: RunningServer) -> None:
    sockets = listening(stagelab_process.process.pid)
    backend_port = int(stagelab_process.base_url.rsplit(":", 1)[1])
    others = {s for s in sockets if s[1] != backend_port}
    assert len(others) == 1, sockets  # viser's, beside the backend's own
    ((host, port),) = others
    assert host == "127.0.0.1"
    page = httpx.get(f"http://127.0.0.1:{port}/", timeout=5, trust_env=False)
    assert "<title>Viser</title>" in page.text  # that is viser, reachable on loopback only


def test_status_gives_each_rig_its_factor(stagelab_server: tuple[str, str]) -> None:
    status = httpx.get(f"{stagelab_server[0]}/api/scene", timeout=5).json()  # readers may look
    assert status["enabled"] is True
    assert status["path"] == "/scene/"
    assert {k: (v["exaggeration"], v["axis"]) for k, v in status["rigs"].items()} == {
        "solenoid-x": (10.0, "x"),
        PIEZO: (2000.0, "x"),
    }


def test_the_page_comes_through_the_proxy(stagelab_server: tuple[str, str]) -> None:
    base_url = stagelab_server[0]
    with httpx.Client(base_url=base_url, timeout=10) as http:
        page = http.get("/scene/")
        assert page.status_code == 200
        assert page.headers["content-type"].startswith("text/html")
        assert page.headers["content-encoding"] == "gzip"  # httpx asks for it, and decodes it
        assert "<title>Viser</title>" in page.text
        assert "connect-src 'self'" in page.headers["content-security-policy"]
        assert http.get("/scene").headers["location"] == "/scene/"
        assert http.get("/scene/%2e%2e/%2e%2e/etc/passwd").status_code == 404


def test_the_websocket_through_the_proxy_gets_the_scene(stagelab_server: tuple[str, str]) -> None:
    with scene_socket(stagelab_server[0], origin=stagelab_server[0]) as ws:
        assert ws.subprotocol == VISER_PROTOCOL
        frame = ws.recv(timeout=10)
        assert isinstance(frame, bytes)
        names = {m.get("name") for m in viser_messages(frame)}
        assert {"/solenoid-x/moving/plunger", f"/{PIEZO}/moving/target", f"/{PIEZO}/label"} <= names
        # the scene keeps moving: further frames arrive (position updates, at most 30 per second)
        updates = [ws.recv(timeout=5) for _ in range(3)]
        types = {m["type"] for u in updates if isinstance(u, bytes) for m in viser_messages(u)}
        assert "SetPositionMessage" in types


def test_a_foreign_origin_is_refused(stagelab_server: tuple[str, str]) -> None:
    with (
        pytest.raises(InvalidStatus) as refused,
        scene_socket(stagelab_server[0], origin="http://evil.example"),
    ):
        pass
    assert refused.value.response.status_code == 403
    with scene_socket(stagelab_server[0], origin=None) as ws:  # a non-browser client sends no Origin
        assert isinstance(ws.recv(timeout=10), bytes)


def test_a_client_of_another_viser_version_gets_viser_s_answer(stagelab_server: tuple[str, str]) -> None:
    url = stagelab_server[0].replace("http://", "ws://") + "/scene"
    for subprotocols in (None, [Subprotocol("viser-v0.0.1")]):
        with connect(url, subprotocols=subprotocols, open_timeout=5, proxy=None) as ws:
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=5)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == 1002  # viser's own refusal
            assert "Version mismatch" in closed.value.rcvd.reason


def test_a_too_large_message_closes_the_socket(stagelab_server: tuple[str, str]) -> None:
    with scene_socket(stagelab_server[0], origin=stagelab_server[0]) as ws:
        ws.recv(timeout=10)
        ws.send(b"\0" * 70_000)  # over max_ws_message_bytes (64 kB)
        with pytest.raises(ConnectionClosed) as closed:
            while True:
                ws.recv(timeout=5)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009


def test_the_scene_follows_the_rig(api: StagelabClient, stagelab_server: tuple[str, str]) -> None:
    def piezo() -> dict[str, Any]:
        rigs: dict[str, Any] = httpx.get(f"{stagelab_server[0]}/api/scene", timeout=5).json()["rigs"]
        return dict(rigs[PIEZO])

    target = 2e-6  # m: 4 mm in the scene at x 2000
    api.arm(PIEZO)
    try:
        api.setpoint(PIEZO, target)

        def arrived() -> dict[str, Any] | None:
            drawn = piezo()
            return (
                drawn if drawn["position"] is not None and abs(drawn["position"] - target) < 0.1e-6 else None
            )

        drawn = wait_for(arrived, 10, "the piezo at 2 um in the scene")
        assert drawn["scene_x"] == pytest.approx(2000.0 * drawn["position"])
        assert drawn["scene_x"] == pytest.approx(2000.0 * target, abs=2000.0 * 0.1e-6)
    finally:
        api.setpoint(PIEZO, 0.0)
        api.disarm(PIEZO)
    wait_for(lambda: abs(piezo()["scene_x"]) < 2000.0 * 0.1e-6, 10, "the piezo back at 0 in the scene")


def test_without_anonymous_access_the_view_needs_the_token(
    stagelab_server_factory: Callable[..., RunningServer],
) -> None:
    server = stagelab_server_factory(STAGELAB_ANONYMOUS="none")
    assert httpx.get(f"{server.base_url}/scene/", timeout=10).status_code == 401
    with pytest.raises(InvalidStatus) as refused, scene_socket(server.base_url, origin=server.base_url):
        pass
    assert refused.value.response.status_code == 401
    bearer = {"Authorization": f"Bearer {server.token}"}
    assert httpx.get(f"{server.base_url}/scene/", headers=bearer, timeout=10).status_code == 200
    with scene_socket(server.base_url, origin=server.base_url, additional_headers=bearer) as ws:
        assert isinstance(ws.recv(timeout=10), bytes)


def test_the_view_can_be_switched_off(stagelab_server_factory: Callable[..., RunningServer]) -> None:
    server = stagelab_server_factory(STAGELAB_SCENE="false")
    assert len(listening(server.process.pid)) == 1  # the backend's socket only: no viser
    assert httpx.get(f"{server.base_url}/api/scene", timeout=5).json() == {
        "enabled": False,
        "path": "/scene/",
        "rigs": {},
    }
    assert httpx.get(f"{server.base_url}/scene/", timeout=5).status_code == 404
    with pytest.raises(InvalidStatus) as refused, scene_socket(server.base_url, origin=server.base_url):
        pass
    assert refused.value.response.status_code == 404
