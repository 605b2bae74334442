"""Experiments against a real uvicorn server (a subprocess on loopback) with a SQLite file: runs, tables,
exports, the audit log, cancel, and kill -9 mid-experiment followed by a restart on the same database
(SQLite, and a real PostgreSQL server)."""

from __future__ import annotations

import csv
import io
import json
import signal
import sqlite3
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import scipy.io

from backend.client import StagelabClient
from simulation.metrics import mean_std
from tests.backend.conftest import RunningServer, start_server

from .helpers import wait_for

TOKEN = "experiments-test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
RIG = "solenoid-x"
SAMPLES = 2200  # capture_pre + capture_post = 0.02 + 0.2 s at 10 kHz
INITIAL = -0.65e-3  # m, the rig's initial position (0.85 mm in the thesis's coordinates)


@dataclass
class Server:
    """A live service (started by the shared fixture's ``start_server``) and a client of it."""

    running: RunningServer
    client: httpx.Client

    @property
    def db(self) -> Path:
        """The default SQLite database of its data folder."""
        return self.running.data_dir / "stagelab.db"

    def kill(self) -> None:
        """kill -9: no shutdown of any kind."""
        self.client.close()
        self.running.process.send_signal(signal.SIGKILL)
        self.running.process.wait(10)
        self.running.stop()  # closes the log

    def stop(self) -> None:
        """SIGTERM (graceful), SIGKILL if it hangs."""
        self.client.close()
        self.running.stop()


def launch(directory: Path, database_url: str | None = None) -> Server:
    """A server with its data (so its SQLite database, unless ``database_url`` names another) in
    ``directory``: the same folder restarts on the same DB."""
    env = {"STAGELAB_TOKEN": TOKEN, **({"STAGELAB_DATABASE_URL": database_url} if database_url else {})}
    running = start_server(directory, env)
    return Server(running, httpx.Client(base_url=running.base_url, timeout=15))


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """This module's own server: its tests arm, move and trip the rig; stopped at the module's end."""
    running = launch(tmp_path_factory.mktemp("experiments"))
    yield running
    running.stop()


def start(server: Server, **spec: Any) -> int:
    body = {
        "controller": {"name": "mrzvb", "params": {}},
        "settle_time": 0.1,
        "initial_position": INITIAL,
        **spec,
    }
    r = server.client.post(f"/api/rigs/{RIG}/experiments", json=body, headers=AUTH)
    assert r.status_code == 202, r.text
    assert r.headers["location"] == f"/api/experiments/{r.json()['id']}"
    experiment_id: int = r.json()["id"]
    return experiment_id


def experiment(server: Server, experiment_id: int) -> dict[str, Any]:
    r = server.client.get(f"/api/experiments/{experiment_id}")
    assert r.status_code == 200, r.text
    body: dict[str, Any] = r.json()
    return body


def finished(server: Server, experiment_id: int, timeout: float = 30.0) -> dict[str, Any]:
    result: dict[str, Any] = wait_for(
        lambda: (e := experiment(server, experiment_id))["status"] != "running" and e,
        timeout,
        "the experiment",
    )
    return result


def test_experiment_completes_with_runs_table_exports_and_audit(server: Server) -> None:
    experiment_id = start(
        server, setpoints=[0.3e-3, 0.0], repeats=2, initial_position=-0.65e-3, settling_band=0.02
    )
    e = finished(server, experiment_id)
    assert e["status"] == "completed", e["message"]
    assert e["progress"]["fraction"] == 1.0 and e["progress"]["completed_runs"] == 4
    runs = e["runs"]
    assert [(r["index"], r["setpoint"], r["repeat"], r["status"]) for r in runs] == [
        (0, 0.3e-3, 0, "completed"),
        (1, 0.3e-3, 1, "completed"),
        (2, 0.0, 0, "completed"),
        (3, 0.0, 1, "completed"),
    ]
    for run in runs:
        m = run["metrics"]
        assert m["settling_time"] is not None and 0 < m["settling_time"] < 0.2
        assert abs(m["steady_state_error"]) < 0.05 * abs(run["setpoint"] - run["initial_position"])
        assert run["controller"]["name"] == "mrzvb" and run["samples"] == SAMPLES
        assert abs(run["measured_initial"] - run["initial_position"]) < 0.05e-3
    # the table: means and population standard deviations of each set point's runs (Tables 7.2-7.7)
    table = {row["setpoint"]: row for row in e["table"]}
    assert set(table) == {0.3e-3, 0.0}
    for setpoint, row in table.items():
        values = [r["metrics"]["rmse"] for r in runs if r["setpoint"] == setpoint]
        assert row["n"] == 2 and (row["rmse_mean"], row["rmse_std"]) == pytest.approx(mean_std(values))
        assert row["controller"] == "mrzvb" and row["settling_time_mean"] is not None
    table_rows = list(
        csv.reader(io.StringIO(server.client.get(f"/api/experiments/{experiment_id}/table.csv").text))
    )
    assert table_rows[0][:4] == ["setpoint [m]", "controller", "n", "overshoot_mean [%]"]
    assert "rmse_std [m]" in table_rows[0] and len(table_rows) == 3
    # a run's samples as CSV (units in the header) and .mat
    run_id = runs[1]["id"]
    r = server.client.get(f"/api/runs/{run_id}/data.csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    rows = list(csv.reader(io.StringIO(r.text)))
    assert rows[0] == [
        "t [s]",
        "position [m]",
        "command [m]",
        "model_position [m]",
        "error [m]",
        "control_u1 [V]",
        "control_u2 [V]",
        "integrator_e [m s]",  # the controller's internals (backend.rigs.rig.INTERNALS)
        "integrator_m [m s]",
        "output_unfiltered [V]",
        "output_filtered [V]",
    ]
    data = np.array(rows[1:], dtype=float)
    assert (
        data.shape == (SAMPLES, 11)
        and data[200, 0] == 0.0
        and data[-1, 1] == pytest.approx(0.3e-3, abs=0.03e-3)
    )
    mat = scipy.io.loadmat(
        io.BytesIO(server.client.get(f"/api/runs/{run_id}/data.mat").content), squeeze_me=True
    )
    assert mat["t"].shape == mat["position"].shape == mat["control_u1"].shape == (SAMPLES,)
    assert float(mat["sample_rate"]) == 10_000.0 and str(mat["units"]["position"]) == "m"
    assert np.allclose(mat["position"], data[:, 1], rtol=1e-7, atol=0)
    assert int(mat["metadata"]["experiment_id"]) == experiment_id
    assert server.client.get(f"/api/runs/{run_id}").json()["metrics"] == runs[1]["metrics"]

    # every step the rig announced is also a stored capture, exportable the same way
    def stored_captures() -> dict[int, Any]:
        found = {
            c["trigger_sample"]: c for c in server.client.get("/api/captures", params={"rig": RIG}).json()
        }
        return found if all(run["trigger_sample"] in found for run in runs) else {}

    ours = wait_for(stored_captures, what="the recorder's captures")  # written by its own thread
    capture_id = ours[runs[0]["trigger_sample"]]["id"]
    rows = list(csv.reader(io.StringIO(server.client.get(f"/api/captures/{capture_id}/data.csv").text)))
    assert rows[0][0] == "t [s]" and rows[0][1] == "position [m]" and len(rows) == 1 + SAMPLES
    mat = scipy.io.loadmat(io.BytesIO(server.client.get(f"/api/captures/{capture_id}/data.mat").content))
    assert mat["t"].shape == (SAMPLES, 1)
    # the audit log: the controller switch, the arm and every set point, with who and old/new values
    audit = server.client.get("/api/audit", params={"rig": RIG, "limit": 50}).json()
    mine = [a for a in audit if a["who"] == f"operator@127.0.0.1 (experiment {experiment_id})"]
    commands = [a["command"] for a in reversed(mine)]
    assert commands[:2] == ["controller", "arm"] and commands.count("setpoint") >= 4
    arm = next(a for a in mine if a["command"] == "arm")
    # first test: a cold rig; the arm holds the stage where it is (set point: the measured position)
    assert arm["old"] == {"armed": False, "trip": None, "setpoint": arm["old"]["setpoint"]}
    assert arm["new"] == {"armed": True, "setpoint": arm["new"]["setpoint"]}
    controller = next(a for a in mine if a["command"] == "controller")
    assert controller["new"]["name"] == "mrzvb" and "params" in controller["old"]
    steps = [(a["old"], a["new"]) for a in reversed(mine) if a["command"] == "setpoint"]
    assert (-0.65e-3, 0.3e-3) in steps and (-0.65e-3, 0.0) in steps
    assert all(a["sample"] >= 0 and a["wall_time"].endswith("Z") for a in mine)


def test_several_controllers_in_one_experiment_give_one_table_and_one_zip(server: Server) -> None:
    """Tables 7.3-7.5 in one experiment: each controller's runs in turn, switched armed and bumpless, a
    table row per controller and set point, the whole experiment in one zip; through the Python client."""
    before = _controller(server)
    lab = StagelabClient(server.running.base_url, TOKEN)
    controllers = [
        {"name": "zvb", "params": {"k": 6000.0}, "label": "ZVB (K = 6000)"},
        {"name": "mrzvb", "params": {}},
    ]
    spec = {"controllers": controllers, "setpoints": [0.3e-3], "repeats": 2, "settle_time": 0.1}
    experiment_id = lab.start_experiment(RIG, {**spec, "initial_position": INITIAL})
    e = lab.wait_experiment(experiment_id, timeout=60)
    lab.close()
    assert e["status"] == "completed", e["message"]
    assert [(r["index"], r["controller"]["name"], r["status"]) for r in e["runs"]] == [
        (0, "zvb", "completed"),
        (1, "zvb", "completed"),
        (2, "mrzvb", "completed"),
        (3, "mrzvb", "completed"),
    ]
    assert e["runs"][0]["controller"]["params"]["k"] == 6000.0
    assert [(row["controller"], row["setpoint"], row["n"]) for row in e["table"]] == [
        ("ZVB (K = 6000)", 0.3e-3, 2),
        ("mrzvb", 0.3e-3, 2),
    ]
    for row, runs in zip(e["table"], (e["runs"][:2], e["runs"][2:]), strict=True):
        values = [r["metrics"]["rmse"] for r in runs]
        assert (row["rmse_mean"], row["rmse_std"]) == pytest.approx(mean_std(values))
    # the second controller was switched in while armed, between the two groups' runs
    audit = server.client.get("/api/audit", params={"rig": RIG, "limit": 50}).json()
    mine = [a["command"] for a in reversed(audit) if a["who"].endswith(f"(experiment {experiment_id})")]
    assert mine[:2] == ["controller", "arm"] and mine[-1] == "controller"  # the last: the restore
    switch = mine.index("controller", 1)
    assert mine[2:switch] == ["setpoint"] * 4 and mine[switch + 1 : -1] == ["setpoint"] * 4
    assert _controller(server) == before
    # one zip: the experiment as GET answers it, the table, every run's samples as CSV and .mat
    with zipfile.ZipFile(
        io.BytesIO(server.client.get(f"/api/experiments/{experiment_id}/data.zip").content)
    ) as z:
        names = sorted(z.namelist())
        described = json.loads(z.read("experiment.json"))
        table = list(csv.reader(io.StringIO(z.read("table.csv").decode())))
        first = np.array(list(csv.reader(io.StringIO(z.read(names[1]).decode())))[1:], dtype=float)
        mat = scipy.io.loadmat(io.BytesIO(z.read(names[2])), squeeze_me=True)
    assert names == sorted(
        ["experiment.json", "table.csv"]
        + [
            f"runs/{i:03d}-{label}.{ext}"
            for i, label in enumerate(["ZVB_K_=_6000"] * 2 + ["mrzvb"] * 2)
            for ext in ("csv", "mat")
        ]
    )
    assert (
        described["id"] == experiment_id and described["table"] == e["table"] and len(described["runs"]) == 4
    )
    assert [row[1] for row in table[1:]] == ["ZVB (K = 6000)", "mrzvb"]
    assert first.shape[0] == SAMPLES and mat["position"].shape == (SAMPLES,)
    run = server.client.get(f"/api/runs/{e['runs'][0]['id']}/data.csv").text
    assert np.allclose(first, np.array(list(csv.reader(io.StringIO(run)))[1:], dtype=float))


def test_every_controller_of_an_experiment_is_checked_before_anything_moves(server: Server) -> None:
    c = server.client
    good = {"name": "mrzvb"}
    body = {"setpoints": [0.1e-3], "settle_time": 0.1, "initial_position": INITIAL}
    audit = len(c.get("/api/audit", params={"rig": RIG, "limit": 1000}).json())

    def refused(**spec: Any) -> tuple[int, Any]:
        r = c.post(f"/api/rigs/{RIG}/experiments", json={**body, **spec}, headers=AUTH)
        return r.status_code, r.json()["detail"]

    code, detail = refused(controllers=[good, {"name": "zvb", "params": {"k_mp": "fast"}}])
    assert code == 422 and detail[0]["loc"][:5] == ["body", "controllers", 1, "params", "k_mp"]
    code, detail = refused(controllers=[good, {"name": "nope"}])
    assert code == 422 and detail[0]["loc"] == ["body", "controllers", 1, "name"]
    code, detail = refused(controllers=[good, good])
    assert code == 422 and detail[0]["loc"] == ["body", "controllers", 1, "label"]
    assert "label" in detail[0]["msg"]
    code, detail = refused(controllers=[good, {"name": "zvb", "params": {"k": 11250.0}}])
    assert code == 409 and detail[0]["loc"] == ["body", "controllers", 1] and "unstable" in detail[0]["msg"]
    code, detail = refused(controller=good, controllers=[good])
    assert code == 422 and "either controller or controllers" in detail[0]["msg"]
    code, detail = refused()
    assert code == 422 and "either controller or controllers" in detail[0]["msg"]
    assert len(c.get("/api/audit", params={"rig": RIG, "limit": 1000}).json()) == audit  # nothing moved


def test_cancel_keeps_the_completed_runs(server: Server) -> None:
    experiment_id = start(server, setpoints=[0.2e-3], repeats=30)
    wait_for(lambda: experiment(server, experiment_id)["progress"]["completed_runs"] >= 1, what="a run")
    busy = server.client.post(
        f"/api/rigs/{RIG}/experiments",
        headers=AUTH,
        json={"controller": {"name": "mrzvb"}, "setpoints": [0.1e-3]},
    )
    assert busy.status_code == 409, busy.text
    refusal = busy.json()["detail"][0]
    assert refusal["loc"] == ["body", "experiment"] and refusal["experiment"] == experiment_id
    assert server.client.post(f"/api/experiments/{experiment_id}/cancel").status_code == 401
    r = server.client.post(f"/api/experiments/{experiment_id}/cancel", headers=AUTH)
    assert r.status_code == 202 and r.json()["progress"]["cancelling"] is True
    e = finished(server, experiment_id)
    assert e["status"] == "cancelled" and e["message"] == "cancelled by operator@127.0.0.1"
    completed = [run for run in e["runs"] if run["status"] == "completed"]
    assert 1 <= len(completed) < 30 and e["progress"]["completed_runs"] == len(completed)
    assert {run["status"] for run in e["runs"]} <= {"completed", "interrupted"}
    assert e["table"][0]["n"] == len(completed)
    again = server.client.post(f"/api/experiments/{experiment_id}/cancel", headers=AUTH)
    assert again.status_code == 409 and "cancelled, not running" in again.json()["detail"]
    listed = server.client.get("/api/experiments").json()
    assert listed[0]["id"] == experiment_id and listed[0]["status"] == "cancelled"


def test_refusals_name_the_field_or_the_missing_thing(server: Server) -> None:
    c = server.client
    good = {"controller": {"name": "mrzvb"}, "setpoints": [0.1e-3], "settle_time": 0.1}
    assert c.post(f"/api/rigs/{RIG}/experiments", json=good).status_code == 401

    def refused(body: dict[str, Any], rig: str = RIG) -> tuple[int, Any]:
        r = c.post(f"/api/rigs/{rig}/experiments", json=body, headers=AUTH)
        return r.status_code, r.json()["detail"]

    code, detail = refused({**good, "setpoints": [0.1e-3, 9.0]})
    assert code == 422 and detail[0]["loc"] == ["body", "setpoints", 1] and "travel" in detail[0]["msg"]
    code, detail = refused({**good, "controller": {"name": "nope"}})
    assert code == 422 and detail[0]["loc"][:3] == ["body", "controller", "name"]
    code, detail = refused({**good, "controller": {"name": "mrzvb", "params": {"k_mp": "fast"}}})
    assert code == 422 and detail[0]["loc"][:4] == ["body", "controller", "params", "k_mp"]
    code, detail = refused({**good, "repeats": 0})
    assert code == 422 and detail[0]["loc"] == ["body", "repeats"]
    code, detail = refused({**good, "colour": "red"})
    assert code == 422 and detail[0]["loc"] == ["body", "colour"]
    code, detail = refused({**good, "setpoints": [-0.65e-3], "initial_position": -0.65e-3})
    assert code == 422 and detail[0]["loc"] == ["body", "setpoints", 0] and "no step" in detail[0]["msg"]
    assert refused(good, rig="no-such-rig") == (404, "no rig 'no-such-rig'")
    for path, message in [
        ("/api/experiments/9999", "no experiment 9999"),
        ("/api/runs/9999", "no run 9999"),
        ("/api/runs/9999/data.csv", "no run 9999"),
        ("/api/captures/9999/data.mat", "no stored capture 9999"),
        ("/api/experiments/9999/table.csv", "no experiment 9999"),
    ]:
        r = c.get(path)
        assert (r.status_code, r.json()["detail"]) == (404, message), path
    assert c.post("/api/experiments/9999/cancel", headers=AUTH).status_code == 404
    assert c.get("/api/audit", params={"limit": 0}).json()["detail"][0]["loc"] == ["query", "limit"]


def _controller(server: Server) -> dict[str, Any]:
    controller: dict[str, Any] = server.client.get(f"/api/rigs/{RIG}").json()["controller"]
    return controller


def test_while_an_experiment_runs_other_commands_are_refused_and_its_controller_is_restored_after(
    server: Server,
) -> None:
    r = server.client.put(f"/api/rigs/{RIG}/controller", json={"name": "zvb", "params": {}}, headers=AUTH)
    assert r.status_code == 200, r.text
    before = _controller(server)
    experiment_id = start(server, setpoints=[0.2e-3], repeats=30)
    wait_for(lambda: experiment(server, experiment_id)["progress"]["completed_runs"] >= 1, what="a run")
    for method, path, body in [
        ("POST", "setpoint", {"position": 2e-6}),
        ("POST", "trigger", None),
        ("PUT", "controller", {"name": "zvb", "params": {}}),
        ("PATCH", "controller/params", {"params": {"k_mp": 0.3}}),
        ("POST", "controller/undo", None),
        ("POST", "arm", None),
        ("POST", "disarm", None),
        ("POST", "faults", {"kind": "sensor_nan", "duration": 0.01}),
        ("POST", "disturbances", {"noise_std": 1e-9}),
        ("PUT", "time_scale", {"time_scale": 2.0}),
    ]:
        r = server.client.request(method, f"/api/rigs/{RIG}/{path}", json=body, headers=AUTH)
        assert r.status_code == 409, (path, r.text)
        error = r.json()["detail"][0]
        assert error["loc"] == ["body", "experiment"] and error["experiment"] == experiment_id, path
        assert f"experiment {experiment_id}" in error["msg"]
    lab = StagelabClient(server.running.base_url, TOKEN)
    with lab.stream(RIG, decimation=100) as stream:
        reply = stream.send_command("setpoint", position=2e-6)
        assert reply["ok"] is False and reply["error"]["field"] == "experiment"
        assert reply["error"]["experiment"] == experiment_id
    lab.close()
    assert experiment(server, experiment_id)["status"] == "running"  # nothing aborted it
    assert server.client.post(f"/api/experiments/{experiment_id}/cancel", headers=AUTH).status_code == 202
    e = finished(server, experiment_id)
    assert e["status"] == "cancelled" and not [r for r in e["runs"] if r["status"] == "failed"]
    assert _controller(server) == before  # switched back, bumpless, parameters and all
    r = server.client.post(f"/api/rigs/{RIG}/setpoint", json={"position": INITIAL}, headers=AUTH)
    assert r.status_code == 200, r.text  # the hold ended with the experiment


def test_a_trip_fails_the_experiment_and_keeps_its_runs(server: Server) -> None:
    where = server.client.get(f"/api/rigs/{RIG}").json()["setpoint"]
    before = _controller(server)
    experiment_id = start(server, setpoints=[0.25e-3], repeats=30, initial_position=None)
    assert (
        experiment(server, experiment_id)["spec"]["initial_position"] == where
    )  # default: the rig's set point
    wait_for(lambda: experiment(server, experiment_id)["progress"]["completed_runs"] >= 1, what="a run")
    r = server.client.post(f"/api/rigs/{RIG}/estop", headers=AUTH)  # e-stop stays allowed
    assert r.status_code == 200, r.text
    e = finished(server, experiment_id)
    assert e["status"] == "failed" and e["message"] == "the rig tripped: e-stop"
    listed = next(x for x in server.client.get("/api/experiments").json() if x["id"] == experiment_id)
    assert (listed["status"], listed["message"]) == ("failed", e["message"])
    statuses = [run["status"] for run in e["runs"]]
    assert statuses[-1] == "interrupted" and set(statuses[:-1]) == {"completed"}
    assert e["table"][0]["n"] == len(statuses) - 1
    assert _controller(server) == before
    again = server.client.post(
        f"/api/rigs/{RIG}/experiments",
        headers=AUTH,
        json={"controller": {"name": "mrzvb"}, "setpoints": [0.1e-3]},
    )
    assert again.status_code == 409, again.text  # refused like any motion while tripped: naming trip
    refusal = again.json()["detail"][0]
    assert refusal["loc"] == ["body", "trip"] and refusal["ctx"] == {"cause": "estop"}
    assert "an experiment refused: the rig is tripped (estop: e-stop)" in refusal["msg"]


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_kill_9_mid_experiment_keeps_completed_runs_and_marks_the_rest_interrupted(
    tmp_path: Path, backend: str, request: pytest.FixtureRequest
) -> None:
    url = request.getfixturevalue("postgres_url") if backend == "postgresql" else None
    first = launch(tmp_path, url)
    try:
        experiment_id = start(first, setpoints=[0.3e-3], repeats=30, settle_time=0.3)

        def mid_run() -> dict[str, Any] | None:
            e = experiment(first, experiment_id)
            current = e["progress"]["current"]
            settling = current is not None and current["phase"] == "settling at the initial position"
            return e if settling and e["progress"]["completed_runs"] >= 1 else None

        seen = wait_for(mid_run, what="a completed run and the next one settling")
    finally:
        first.kill()
    assert first.running.process.returncode == -signal.SIGKILL
    completed_before = {r["id"]: r["metrics"] for r in seen["runs"] if r["status"] == "completed"}
    second = launch(tmp_path, url)
    try:
        e = experiment(second, experiment_id)
        assert e["status"] == "interrupted" and "found running at startup" in e["message"]
        statuses = [r["status"] for r in e["runs"]]
        assert (
            statuses.count("interrupted") == 1 and statuses[-1] == "interrupted" and "running" not in statuses
        )
        completed = {r["id"]: r["metrics"] for r in e["runs"] if r["status"] == "completed"}
        assert completed.items() >= completed_before.items()  # none lost, none changed
        assert e["progress"]["completed_runs"] == len(completed) and e["table"][0]["n"] == len(completed)
        for run_id in completed:
            text = second.client.get(f"/api/runs/{run_id}/data.csv").text
            assert text.count("\n") == 1 + SAMPLES
        interrupted = e["runs"][-1]
        r = second.client.get(f"/api/runs/{interrupted['id']}/data.csv")
        assert r.status_code == 404 and "status interrupted" in r.json()["detail"]
        assert second.client.get("/api/audit", params={"rig": RIG}).json()  # audit rows survived too
    finally:
        second.stop()
    if url is not None:
        assert not second.db.exists()  # the records were on the PostgreSQL server
        return
    plain = sqlite3.connect(second.db)
    try:
        assert plain.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert plain.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    finally:
        plain.close()
