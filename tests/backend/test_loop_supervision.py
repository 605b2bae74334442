"""The service watches its rigs' loop processes: commands with deadlines, the watchdog, restarts, the
e-stop of every rig, and status served from the service's copy. Real servers, real loop processes,
real signals (SIGSTOP freezes a loop process whole, as a hung driver or a swapped-out machine would)."""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import pytest

from backend.client import StagelabClient
from tests.backend.conftest import RunningServer
from tests.backend.helpers import wait_for

RIG = "piezo-x"
OTHER = "solenoid-x"


def _client(server: RunningServer) -> httpx.Client:
    auth = {"Authorization": f"Bearer {server.token}"}
    return httpx.Client(base_url=server.base_url, headers=auth, timeout=30)


def _status(http: httpx.Client, rig: str = RIG) -> dict[str, Any]:
    r = http.get(f"/api/rigs/{rig}")
    assert r.status_code == 200, r.text
    body: dict[str, Any] = r.json()
    return body


def _health(server: RunningServer, rig: str = RIG) -> dict[str, Any]:
    body: dict[str, Any] = httpx.get(f"{server.base_url}/api/health", timeout=10).json()["rigs"][rig]
    return body


@contextlib.contextmanager
def _frozen(pid: int) -> Iterator[None]:
    """The loop process ``pid`` stopped whole (SIGSTOP) until the block ends (SIGCONT)."""
    os.kill(pid, signal.SIGSTOP)
    try:
        yield
    finally:
        os.kill(pid, signal.SIGCONT)


def _audit(http: httpx.Client, rig: str = RIG) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = http.get("/api/audit", params={"rig": rig, "limit": 200}).json()
    return rows


@pytest.fixture(scope="module")
def unwatched(module_server_factory: Callable[..., RunningServer]) -> RunningServer:
    """A server without a watchdog (only the commands' deadlines stand between a frozen loop and a late
    command) that answers 5 requests per second without a token."""
    return module_server_factory(
        STAGELAB_SCENE="false", STAGELAB_LOOP_WATCHDOG_BLOCKS="0", STAGELAB_ANONYMOUS_READ_RATE="5"
    )


@pytest.fixture(scope="module")
def watched(module_server_factory: Callable[..., RunningServer]) -> RunningServer:
    """A server with the default watchdog (a rig trips after 100 silent block periods, 1 s)."""
    return module_server_factory(STAGELAB_SCENE="false")


def test_a_command_answered_as_not_carried_out_never_takes_effect_when_the_loop_resumes(
    unwatched: RunningServer,
) -> None:
    with _client(unwatched) as http:
        before = _status(http)
        pid = before["loop"]["process"]
        target = before["setpoint"] + 1e-6
        with _frozen(pid):
            r = http.post(f"/api/rigs/{RIG}/setpoint", json={"position": target})
            assert r.status_code == 409, r.text
            error = r.json()["detail"][0]
            assert error["loc"] == ["body", "command"] and error["status"] in ("pending", "cancelled")
            assert isinstance(error["command"], int) and str(error["command"]) in error["msg"]
            stop = http.post(f"/api/rigs/{RIG}/estop")
            assert stop.status_code == 409, stop.text
            assert stop.json()["detail"][0]["status"] == "pending"  # an e-stop waits for the loop
            assert _status(http)["tripped"] is True  # meanwhile the service holds the rig tripped
        # the loop runs again: the set point whose answer was 'not carried out' never acts ...
        time.sleep(1.0)
        after = _status(http)
        assert after["setpoint"] == before["setpoint"], "a set point answered as failed took effect"
        assert not [a for a in _audit(http) if a["command"] == "setpoint" and a["new"] == target]
        # ... while the e-stop, late but in the safe direction, did
        wait_for(lambda: any(a["command"] == "estop" for a in _audit(http)), 10.0, "the e-stop's audit row")
        assert after["armed"] is False and after["trip"]["cause"] == "estop"
        assert http.post(f"/api/rigs/{RIG}/arm").status_code == 200
        assert http.post(f"/api/rigs/{RIG}/disarm").status_code == 200


def test_a_stalled_loop_trips_its_rig_shows_in_health_and_stays_tripped_until_re_armed(
    watched: RunningServer,
) -> None:
    with _client(watched) as http:
        assert http.post(f"/api/rigs/{RIG}/arm").status_code == 200
        pid = _status(http)["loop"]["process"]
        assert _health(watched)["ready"] is True
        with _frozen(pid):
            wait_for(lambda: _health(watched)["answering"] is False, 10.0, "the watchdog")
            health = _health(watched)
            assert health["ready"] is False and health["tripped"] is True
            assert health["trip_cause"] == "loop_stalled" and health["running"] is True
            top = httpx.get(f"{watched.base_url}/api/health", timeout=10).json()
            assert top["ready"] is False and top["rigs"][OTHER]["ready"] is True
            # reads come from the service's copy: an anonymous read does not wait for the frozen loop
            rigs = httpx.get(f"{watched.base_url}/api/rigs", timeout=2.0).json()
            frozen = next(r for r in rigs if r["id"] == RIG)
            assert frozen["armed"] is False and frozen["trip"]["cause"] == "loop_stalled"
            assert frozen["process"]["answering"] is False
            for path, body in [("setpoint", {"position": 1e-6}), ("arm", None), ("trigger", None)]:
                r = http.post(f"/api/rigs/{RIG}/{path}", json=body)
                assert r.status_code == 409 and r.json()["detail"][0]["loc"] == ["body", "trip"], r.text
        wait_for(lambda: _health(watched)["answering"], 10.0, "the loop to answer again")
        # latched: it came back tripped, and stays so until an explicit arm
        time.sleep(0.3)
        status = _status(http)
        assert status["armed"] is False and status["trip"]["cause"] == "loop_stalled"
        assert _health(watched)["tripped"] is True
        r = http.post(f"/api/rigs/{RIG}/setpoint", json={"position": 1e-6})
        assert r.status_code == 409 and r.json()["detail"][0]["loc"] == ["body", "trip"]
        assert http.post(f"/api/rigs/{RIG}/arm").status_code == 200
        status = _status(http)
        assert status["armed"] is True and status["trip"] is None and _health(watched)["ready"] is True
        assert http.post(f"/api/rigs/{RIG}/disarm").status_code == 200


def test_estop_all_stops_every_rig_and_reports_one_that_does_not_answer(watched: RunningServer) -> None:
    lab = StagelabClient(watched.base_url, watched.token)
    with _client(watched) as http:
        for rig in (RIG, OTHER):
            assert http.post(f"/api/rigs/{rig}/arm").status_code == 200
        assert httpx.post(f"{watched.base_url}/api/estop", timeout=10).status_code == 401
        result = lab.estop_all()
        assert result["stopped"] is True and set(result["rigs"]) == {RIG, OTHER}
        for rig in (RIG, OTHER):
            stop = result["rigs"][rig]
            assert stop["status"] == "done" and stop["tripped"] is True and stop["sample"] >= 0
            status = _status(http, rig)
            assert status["armed"] is False and status["trip"]["cause"] == "estop"
            assert http.post(f"/api/rigs/{rig}/arm").status_code == 200
        with _frozen(_status(http)["loop"]["process"]):
            result = lab.estop_all()
            assert result["stopped"] is False
            assert result["rigs"][OTHER]["status"] == "done"
            frozen = result["rigs"][RIG]
            assert frozen["status"] == "pending" and frozen["tripped"] is True
            assert isinstance(frozen["command"], int)
            assert _status(http)["armed"] is False
        wait_for(lambda: _health(watched)["answering"], 10.0, "the loop to answer again")
        time.sleep(0.3)
        assert _status(http)["armed"] is False and _status(http)["tripped"] is True
        for rig in (RIG, OTHER):
            assert http.post(f"/api/rigs/{rig}/arm").status_code == 200
            assert http.post(f"/api/rigs/{rig}/disarm").status_code == 200
    lab.close()


def test_a_dead_loop_process_is_restarted_tripped_until_re_armed_and_audited(
    watched: RunningServer,
) -> None:
    """... and it keeps its channel trigger and its design model (audited as the service's)."""
    trigger = {
        "channel": "error",
        "level": 2e-7,
        "edge": "rising",
        "pre": 0.005,
        "post": 0.02,
        "mode": "normal",
    }
    with _client(watched) as http:
        assert http.put(f"/api/rigs/{RIG}/trigger/config", json=trigger).status_code == 200
        assert http.put(f"/api/rigs/{RIG}/model", json={"params": {"gain_1": 0.8}}).status_code == 200
        assert http.post(f"/api/rigs/{RIG}/arm").status_code == 200
        old = _status(http)["loop"]["process"]
        os.kill(old, signal.SIGKILL)

        def restarted() -> dict[str, Any] | None:
            status = _status(http)
            ready = status["ready"] and status["loop"]["process"] != old
            return status if ready and _health(watched)["restarts"] >= 1 else None

        status = wait_for(restarted, 300.0, "the loop process's restart (it compiles its kernels again)")
        assert status["armed"] is False and status["trip"]["cause"] == "process_exit"
        assert "exit code -9" in status["trip"]["reason"]
        assert {k: status["trigger"][k] for k in trigger} == trigger and status["trigger"]["fired"] == 0
        assert status["model_params"]["gain_1"] == 0.8
        health = _health(watched)
        assert health["running"] and health["tripped"] and health["trip_cause"] == "process_exit"
        r = http.post(f"/api/rigs/{RIG}/setpoint", json={"position": 1e-6})
        assert r.status_code == 409 and r.json()["detail"][0]["loc"][-1] == "trip"
        restart = wait_for(
            lambda: next((a for a in _audit(http) if a["command"] == "restart"), None), 10.0, "the audit row"
        )
        assert restart["who"] == "service" and restart["old"]["process"] == old
        assert restart["new"]["process"] == status["loop"]["process"]
        kept = [
            a
            for a in _audit(http)
            if a["who"] == "service" and a["command"] in ("trigger_config", "design_model")
        ]
        assert {a["command"] for a in kept} == {"trigger_config", "design_model"}
        assert http.post(f"/api/rigs/{RIG}/arm").status_code == 200
        assert _status(http)["trip"] is None and _health(watched)["ready"] is True
        sample = http.post(f"/api/rigs/{RIG}/setpoint", json={"position": 1e-6}).json()["sample"]
        assert sample >= 0
        assert http.post(f"/api/rigs/{RIG}/setpoint", json={"position": 0.0}).status_code == 200
        assert http.post(f"/api/rigs/{RIG}/disarm").status_code == 200
        assert http.delete(f"/api/rigs/{RIG}/trigger/config").status_code == 200
        assert http.post(f"/api/rigs/{RIG}/controller/undo").status_code == 200  # the configured model


def test_anonymous_reads_past_their_rate_get_429_with_retry_after(unwatched: RunningServer) -> None:
    with httpx.Client(base_url=unwatched.base_url, timeout=10) as anonymous, _client(unwatched) as operator:
        codes = [anonymous.get("/api/rigs") for _ in range(40)]
        limited = [r for r in codes if r.status_code == 429]
        assert limited and all(r.status_code in (200, 429) for r in codes)
        assert int(limited[0].headers["retry-after"]) >= 1 and "per second" in limited[0].json()["detail"]
        assert all(operator.get("/api/rigs").status_code == 200 for _ in range(40))
        assert anonymous.get("/api/health").status_code == 200  # liveness is never limited
        time.sleep(1.5)
        assert anonymous.get("/api/rigs").status_code == 200
