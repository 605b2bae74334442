"""The live stream against a real uvicorn server (conftest's ``stagelab_server``): format, decimation,
in-band events, commands, access, limits, drop-oldest for slow clients, shared frames."""

from __future__ import annotations

import itertools
import json
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from backend.client import ApiError, Event, Frame, Reply, StagelabClient, Stream
from backend.frames import HEADER_SIZE, FrameError, FrameHeader, decode_frame, encode_frame, with_dropped
from backend.messages import SERVER_MESSAGES
from backend.rigs.rig import CHANNELS, INTERNALS

from .helpers import wait_for

if TYPE_CHECKING:
    from .conftest import RunningServer

SOLENOID = "solenoid-x"  # 10 kHz, blocks of 100 samples, 10 channels (2 coils, 4 controller internals)
PIEZO = "piezo-x"  # 10 kHz, 9 channels, settles within 0.1 % in 50 ms
BLOCK = 100


@pytest.fixture(scope="module")
def api(stagelab_server: tuple[str, str]) -> Iterator[StagelabClient]:
    base_url, token = stagelab_server
    with StagelabClient(base_url, token) as client:
        yield client


@pytest.fixture(scope="module")
def anonymous(stagelab_server: tuple[str, str]) -> Iterator[StagelabClient]:
    with StagelabClient(stagelab_server[0]) as client:
        yield client


@pytest.fixture(scope="module", autouse=True)
def server_stays_clean(stagelab_process: RunningServer, api: StagelabClient) -> Iterator[None]:
    """After this module: no stream client left registered on any rig, no error in the server's log."""
    start = stagelab_process.log_size()
    yield
    for rig_id in [r["id"] for r in api.rigs()]:

        def gone(rig_id: str = rig_id) -> bool:
            return bool(api.stream_clients(rig_id)["clients"] == [])

        wait_for(gone, 5.0, f"the stream clients of {rig_id} to unregister")
    log = stagelab_process.log(start)
    assert "Traceback" not in log and "ERROR" not in log, log


def frames(stream: Stream, n: int, timeout: float = 5.0) -> list[Frame]:
    return [stream.next_frame(timeout) for _ in range(n)]


def until(stream: Stream, match: Callable[[Any], bool], timeout: float = 5.0) -> tuple[Any, list[Any]]:
    """Read until an item matches; returns it and the items before it."""
    deadline = time.monotonic() + timeout
    before: list[Any] = []
    while True:
        item = stream.recv(max(0.0, deadline - time.monotonic()))
        if match(item):
            return item, before
        before.append(item)


def assert_contiguous(got: list[Frame], decimation: int = 1) -> None:
    for a, b in itertools.pairwise(got):
        assert b.header.first == a.header.first + a.header.samples * decimation, (a.header, b.header)


# ---- the format, without a server ---------------------------------------------------------------------


def test_frame_round_trip_layout_and_cleaning() -> None:
    data = np.arange(12.0).reshape(4, 3) * 1e-6
    data[1, 2], data[2, 0], data[3, 1] = np.nan, np.inf, -1e300
    frame = encode_frame(data, first=2**40 + 7, sample_rate=10_000.0, decimation=3, armed=True, dropped=5)
    assert len(frame) == HEADER_SIZE + 4 * 12 and frame[:4] == b"SLF1"
    assert struct.unpack_from("<HHHHIII", frame, 4) == (1, 1, 3, 40, 4, 3, 5)  # docs/stream.md offsets
    assert struct.unpack_from("<Qd", frame, 24) == (2**40 + 7, 10_000.0)
    header, samples = decode_frame(frame)
    assert header == FrameHeader(
        first=2**40 + 7,
        sample_rate=10_000.0,
        channels=3,
        samples=4,
        decimation=3,
        armed=True,
        tripped=False,
        dropped=5,
    )
    assert np.isfinite(samples).all() and samples[1, 2] == 0.0
    f32max = float(np.finfo(np.float32).max)
    assert samples[2, 0] == f32max and samples[3, 1] == -f32max
    assert samples[0, 1] == np.float32(1e-6)
    assert list(header.indices()) == [2**40 + 7 + 3 * k for k in range(4)]
    patched = with_dropped(frame, 9)
    assert decode_frame(patched)[0].dropped == 9 and decode_frame(frame)[0].dropped == 5
    assert patched[:20] == frame[:20] and patched[24:] == frame[24:]
    for bad in (b"SLF2" + frame[4:], frame[:-1], frame[:30]):
        with pytest.raises(FrameError):
            decode_frame(bad)


# ---- against the live server --------------------------------------------------------------------------


def test_hello_then_contiguous_frames(api: StagelabClient) -> None:
    with api.stream(SOLENOID) as s:
        hello = s.hello
        assert hello["format"] == "SLF1" and hello["rig"] == SOLENOID and hello["operator"] is True
        assert hello["sample_rate"] == 10_000.0 and hello["decimation"] == 1
        assert hello["channels"][:6] == [*CHANNELS, "control_u1", "control_u2"]
        assert hello["channels"][6:] == list(INTERNALS)
        assert hello["units"]["position"] == "m" and hello["units"]["control_u1"] == "V"
        got = frames(s, 40)
    assert_contiguous(got)
    for f in got:
        h = f.header
        assert (h.channels, h.samples, h.decimation, h.dropped) == (len(hello["channels"]), BLOCK, 1, 0)
        assert f.samples.shape == (BLOCK, 10) and np.isfinite(f.samples).all()
    assert got[0].header.first % BLOCK == 0


def test_decimation_takes_every_dth_sample_aligned_to_absolute_indices(api: StagelabClient) -> None:
    with api.stream(SOLENOID) as full, api.stream(SOLENOID, decimation=10) as tenth:
        assert tenth.hello["decimation"] == 10
        fast = {f.header.first: f for f in frames(full, 30)}
        slow = frames(tenth, 20)
    assert_contiguous(slow, 10)
    matched = 0
    for f in slow:
        assert (f.header.decimation, f.header.samples) == (10, BLOCK // 10) and f.header.first % 10 == 0
        assert np.array_equal(f.header.indices() % 10, np.zeros(10))
        if f.header.first in fast:  # the same block at full rate: exactly its rows 0, 10, 20, ...
            assert np.array_equal(f.samples, fast[f.header.first].samples[::10])
            matched += 1
    assert matched >= 5


def test_max_rate_sets_the_decimation(api: StagelabClient) -> None:
    with api.stream(SOLENOID, max_rate=3000.0) as s:  # ceil(10 kHz / 3 kHz) = 4
        assert s.hello["decimation"] == 4
        got = frames(s, 5)
    assert all(f.header.decimation == 4 and f.header.first % 4 == 0 for f in got)
    assert {f.header.samples for f in got} <= {25}  # 100-sample blocks at multiples of 100


def test_config_changes_the_decimation_live(api: StagelabClient) -> None:
    with api.stream(SOLENOID) as s:
        frames(s, 2)
        reply = s.configure(decimation=5)
        assert reply["ok"] and reply["result"]["decimation"] == 5

        def decimated() -> Frame | None:
            frame = s.next_frame()
            return frame if frame.header.decimation == 5 else None

        f = wait_for(decimated, 5.0, "a frame at decimation 5")
        assert f.header.samples == 20 and f.header.first % 5 == 0
        bad = s.configure(decimation=0)
        assert not bad["ok"] and bad["error"]["field"] == "decimation"


def test_rest_setpoint_is_an_in_band_event_and_the_position_follows(api: StagelabClient) -> None:
    target = 2e-6
    start = api.rig(PIEZO)["setpoint"]
    with api.stream(PIEZO, decimation=10) as s:
        position = s.channels.index("position")
        try:
            api.arm(PIEZO)
            record = api.setpoint(PIEZO, target)
            event, _ = until(s, lambda m: isinstance(m, Event) and m.get("command") == "setpoint")
            assert event["type"] == "event" and event["event"] == "command" and event["rig"] == PIEZO
            assert event["new"] == target and event["sample"] == record["sample"]
            after = s.next_frame()  # a block's events precede its frame; commands apply at its first sample
            assert after.header.first == event["sample"] and after.header.armed
            step = abs(target - start)

            def settled() -> bool:
                f = s.next_frame()
                return bool(np.all(np.abs(f.column(position) - target) < 0.02 * step))

            wait_for(settled, 3.0, "the position to reach the set point")
        finally:
            api.setpoint(PIEZO, start)
            api.disarm(PIEZO)


def test_ws_commands_with_the_token(api: StagelabClient) -> None:
    with api.stream(SOLENOID) as s:
        reply = s.send_command("trigger")
        assert isinstance(reply, Reply) and reply["ok"] and reply["id"] == 1
        assert reply["result"]["command"] == "trigger" and reply["result"]["who"].startswith("operator@")
        event, _ = until(s, lambda m: isinstance(m, Event) and m.get("command") == "trigger")
        assert event["sample"] == reply["result"]["sample"]
        refusals = [
            ("position", s.send_command("setpoint", position="far")),
            ("position", s.send_command("setpoint", position=1.0)),  # beyond the travel: the rig says so
            ("command", s.send_command("fly")),
            ("params", s.send_command("params", params=[1])),
        ]
        for field, r in refusals:
            assert r["ok"] is False and r["error"]["field"] == field, r
        assert "travel" in refusals[1][1]["error"]["message"]
        assert api.rig(SOLENOID)["setpoint"] != 1.0
        s.connection.send("{not json")
        r, _ = until(s, lambda m: isinstance(m, Reply))
        assert r["ok"] is False and r["error"]["field"] == "message" and r["id"] is None
        for text, field in (("[1, 2]", "message"), ('{"type": "dance", "id": "x"}', "type")):
            s.connection.send(text)
            r, _ = until(s, lambda m: isinstance(m, Reply))
            assert r["error"]["field"] == field
        assert s.next_frame().header.samples == BLOCK  # still streaming


def test_ws_commands_without_the_token_are_refused(anonymous: StagelabClient, api: StagelabClient) -> None:
    assert api.rig(SOLENOID)["armed"] is False
    with anonymous.stream(SOLENOID) as s:
        assert s.hello["operator"] is False
        assert s.next_frame().header.samples == BLOCK  # observers may watch
        for command in ("arm", "setpoint", "estop"):
            reply = s.send_command(command, position=0.0)
            assert reply["ok"] is False and reply["error"]["field"] == "token"
    status = api.rig(SOLENOID)
    assert status["armed"] is False and status["tripped"] is False


def _refused(url: str, **options: Any) -> int:
    with pytest.raises(InvalidStatus) as refused, connect(url, open_timeout=5, **options):
        pass
    return refused.value.response.status_code


def test_foreign_origin_is_refused(api: StagelabClient, stagelab_server: tuple[str, str]) -> None:
    url = api.stream_url(SOLENOID)
    assert _refused(url, origin="http://evil.example") == 403
    with pytest.raises(InvalidStatus):
        api.stream(SOLENOID, origin="http://127.0.0.1:1")
    with api.stream(SOLENOID, origin=stagelab_server[0]) as s:  # the service's own page may
        assert s.next_frame().header.channels == 10  # 4 positions, 2 coils, 4 controller internals


def test_token_in_the_query_is_refused(api: StagelabClient, stagelab_server: tuple[str, str]) -> None:
    token = stagelab_server[1]
    url = api.stream_url(SOLENOID)
    assert _refused(f"{url}?token={token}") == 403
    auth = {"Authorization": f"Bearer {token}"}
    assert _refused(f"{url}?decimation=2&token=x", additional_headers=auth) == 403


def test_bad_handshakes_name_the_problem(api: StagelabClient) -> None:
    assert _refused(api.stream_url(SOLENOID, decimation=0)) == 422
    assert _refused(api.stream_url(SOLENOID, max_rate=-1.0)) == 422
    assert _refused(api.stream_url("no-such-rig")) == 404
    with pytest.raises(ApiError) as missing:
        api.stream_clients("no-such-rig")
    assert missing.value.status == 404


def test_oversized_message_closes_with_1009(api: StagelabClient) -> None:
    limit = 65_536  # settings.max_ws_message_bytes (default)
    with api.stream(SOLENOID) as s:
        s.connection.send(json.dumps("x" * (limit - 2)))  # exactly the limit: answered, not closed
        r, _ = until(s, lambda m: isinstance(m, Reply))
        assert r["error"]["field"] == "message"
        s.connection.send(json.dumps("x" * (limit - 1)))
        with pytest.raises(ConnectionClosed) as closed:
            until(s, lambda m: False)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009


def test_stalled_client_drops_frames_and_others_get_every_frame(api: StagelabClient) -> None:
    """A client that stops reading fills its socket, then its queue (64 frames), then loses frames;
    a client beside it loses nothing, and the stalled one learns its drop count once it reads again."""
    stalled_sock = socket.socket()
    stalled_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled_sock.connect(("127.0.0.1", int(api.base_url.rsplit(":", 1)[1])))
    with api.stream(SOLENOID, sock=stalled_sock, max_queue=1) as stalled, api.stream(SOLENOID) as other:
        got: list[Frame] = []
        errors: list[BaseException] = []
        stop = threading.Event()

        def read() -> None:
            try:
                while not stop.is_set():
                    got.append(other.next_frame(2.0))
            except BaseException as e:  # reported below
                errors.append(e)

        reader = threading.Thread(target=read)
        reader.start()
        try:

            def stalled_drops() -> bool:
                clients = api.stream_clients(SOLENOID)["clients"]
                return len(clients) == 2 and max(c["dropped"] for c in clients) >= 20

            wait_for(stalled_drops, 15.0, "the stalled client to drop frames")
        finally:
            stop.set()
            reader.join(5.0)
        assert not errors and len(got) >= 100
        assert_contiguous(got)
        assert all(f.header.dropped == 0 for f in got)

        # The stalled client reads again: frames are contiguous except where it dropped, and the header's
        # count is exactly the number of frames missing before the frame that carries it.
        previous = stalled.next_frame()
        missing = 0
        for _ in range(500):
            f = stalled.next_frame()
            missing += f.header.first - (previous.header.first + previous.header.samples)
            previous = f
            if f.header.dropped:
                break
        assert f.header.dropped >= 1
        assert missing == f.header.dropped * BLOCK
        assert max(c["dropped"] for c in api.stream_clients(SOLENOID)["clients"]) >= f.header.dropped


def test_clients_at_the_same_decimation_get_byte_identical_frames(api: StagelabClient) -> None:
    with api.stream(SOLENOID, decimation=2) as a, api.stream(SOLENOID, decimation=2) as b:
        fa = {f.header.first: f.raw for f in frames(a, 25)}
        fb = {f.header.first: f.raw for f in frames(b, 25)}
    common = fa.keys() & fb.keys()
    assert len(common) >= 15
    assert all(fa[k] == fb[k] for k in common)


def test_client_rest_api_round_trips(api: StagelabClient, anonymous: StagelabClient) -> None:
    """Every REST method of the client against the live server (rig state restored)."""
    assert api.health()["status"] == "ok" and set(api.health()["rigs"]) == {r["id"] for r in api.rigs()}
    assert (api.session(), anonymous.session()) == ("operator", "anonymous")
    assert "mrzv" in api.catalog()["plants"]["piezo_cruciform"]["controllers"]
    status = api.rig(PIEZO)
    assert status["controller"]["name"] == "mrzv" and status["armed"] is False
    with pytest.raises(ApiError) as beyond:
        api.setpoint(PIEZO, 1.0)
    assert beyond.value.status == 422 and beyond.value.detail[0]["loc"] == ["body", "position"]
    with pytest.raises(ApiError) as observer:
        anonymous.arm(PIEZO)
    assert observer.value.status == 401
    kp = status["controller"]["params"]["kp"]
    assert api.patch_params(PIEZO, {"kp": kp / 2})["new"]["params"]["kp"] == kp / 2
    assert api.undo_params(PIEZO)["new"]["params"]["kp"] == kp
    assert api.set_controller(PIEZO, "mrzv")["new"]["name"] == "mrzv"
    with api.stream(PIEZO, decimation=100) as s:
        api.fault(PIEZO, "sensor_stuck", 0.02)
        until(s, lambda m: isinstance(m, Event) and m["event"] == "fault_cleared")
    noise = status["noise_std"]
    assert api.disturbance(PIEZO, noise_std=noise)["new"]["noise_std"] == noise
    trigger = api.trigger(PIEZO)["sample"]
    summary = wait_for(
        lambda: [c for c in api.captures(PIEZO) if c["trigger"] == trigger], 5.0, "the capture"
    )[0]
    capture = api.capture(PIEZO, summary["id"])
    assert len(capture["data"]["position"]) == summary["samples"] > 0
    with pytest.raises(ApiError) as missing:
        api.capture(PIEZO, 10**9)
    assert missing.value.status == 404
    plant = {"model": "piezo_cruciform", "params": {"zeta_2": 0.05, "gain_1": 0.7692, "gain_2": 0.2309}}
    controller = {"name": "mrzv", "params": {}}
    result = api.simulate(
        {
            "plant": plant,
            "controller": controller,
            "setpoint": 2e-6,
            "duration": 0.02,
            "include_traces": False,
        }
    )
    assert "metrics" in result
    assert api.linearize({"plant": plant, "controller": controller, "sample_rate": 10_000.0})["plant"] == (
        "piezo_cruciform"
    )


def test_every_stream_message_matches_its_model(api: StagelabClient) -> None:
    """Hello, the events of arming, moving, capturing, retuning and disarming, and the replies (carried
    out and refused) are what backend.messages describes, no key more."""
    with api.stream(PIEZO, decimation=50) as s:
        seen: list[dict[str, Any]] = [s.hello]

        def read_until(*kinds: str) -> None:
            deadline = time.monotonic() + 10.0
            while not set(kinds) <= {m.get("event") or m["id"] for m in seen[1:]}:
                item = s.recv(max(0.0, deadline - time.monotonic()))
                if isinstance(item, (Event, Reply)):
                    seen.append(item)

        start = api.rig(PIEZO)["setpoint"]
        try:
            seen.append(s.send_command("arm"))
            seen.append(s.send_command("setpoint", position=start + 1e-6))
            seen.append(s.send_command("trigger"))
            seen.append(s.send_command("params", params={}))
            seen.append(s.send_command("setpoint", position=1.0))  # refused: beyond the travel
            seen.append(s.send_command("fly"))
            s.connection.send('{"type": "config", "id": "c", "decimation": 20}')
            read_until("c", "capture")
        finally:
            api.setpoint(PIEZO, start)
            api.disarm(PIEZO)
        read_until("disarmed")
    kinds = {m.get("event") or m["type"] for m in seen}
    assert {"hello", "reply", "armed", "command", "capture", "parameters_changed", "disarmed"} <= kinds, kinds
    for message in seen:
        SERVER_MESSAGES.validate_python(dict(message))
