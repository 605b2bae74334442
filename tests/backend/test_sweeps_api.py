"""POST /api/sweeps on a real server: a reader runs a sweep on the local executor, follows it, reads its
rows (the same as the engine's in this process) and downloads them; a bad spec names its field; a second
sweep waits for the first; a cancel keeps the rows computed; a restart marks a running sweep interrupted
and keeps its stored rows."""

from __future__ import annotations

import csv
import io
import signal
from collections.abc import Callable
from typing import Any

import httpx
import psutil
import pyarrow.parquet as pq
import pytest

from backend.records.store import Store
from simulation.sweep import LocalExecutor, parse_spec, run_sweep
from tests.backend.conftest import RunningServer
from tests.backend.helpers import wait_for

BASE = {
    "plant": {"model": "friction_oscillator", "params": {"coulomb": 1.5}},
    "controller": {"name": "mrzv", "params": {"k_mp": 1.0}},
    "setpoint": 1e-3,
    "duration": 0.05,
    "sample_rate": 2000.0,
}
GRID = {"plant.params.coulomb": {"linspace": [0.0, 3.0, 3]}, "controller.params.k_mp": [0.5, 2.0, 1e9]}
SPEC = {"base": BASE, "grid": GRID, "metrics": ["overshoot_percent", "rmse"], "workers": 2}
LONG = {  # 2000 scenarios of 2 s in chunks of about 0.1 s: seconds of work after the worker compiled
    **SPEC,
    "base": {**BASE, "duration": 2.0},
    "grid": {"plant.params.coulomb": {"linspace": [0.0, 3.0, 2000]}},
    "workers": 1,
}


@pytest.fixture(scope="module")
def server(module_server_factory: Callable[..., RunningServer]) -> RunningServer:
    return module_server_factory()


def _reader(server: RunningServer) -> httpx.Client:
    """An anonymous client: the service's readers (no token). A first sweep on a service waits for its
    pool's workers to compile the loop kernel (seconds; a minute on a loaded machine)."""
    return httpx.Client(base_url=server.base_url, timeout=60)


def _finished(client: httpx.Client, sweep_id: int, timeout: float = 300.0) -> dict[str, Any]:
    def ended() -> dict[str, Any] | None:
        out: dict[str, Any] = client.get(f"/api/sweeps/{sweep_id}").json()
        return out if out["status"] != "running" else None

    return wait_for(ended, timeout, f"sweep {sweep_id} to end")


def test_a_reader_runs_a_sweep_and_gets_the_engines_rows(server: RunningServer) -> None:
    with _reader(server) as client:
        started = client.post("/api/sweeps", json=SPEC)
        assert started.status_code == 202, started.text
        sweep_id = started.json()["id"]
        assert started.headers["Location"] == f"/api/sweeps/{sweep_id}"
        out = _finished(client, sweep_id)
        assert out["status"] == "completed" and out["message"] is None, out
        assert out["progress"] == {"done": 9, "stored": 9, "total": 9, "fraction": 1.0}
        assert out["columns"] == [*GRID, "stable", "overshoot_percent", "rmse", "error"]
        assert out["units"] == {
            "plant.params.coulomb": "m/s^2",
            "controller.params.k_mp": "1",
            "overshoot_percent": "%",
            "rmse": "m",
        }
        rows = client.get(f"/api/sweeps/{sweep_id}/rows").json()
        with LocalExecutor(1) as here:
            assert rows == run_sweep(parse_spec(SPEC), here)  # the same rows, in input order
        assert [r["controller.params.k_mp"] for r in rows[:3]] == [0.5, 2.0, 1e9]
        diverged = rows[2]
        assert diverged["stable"] is False and diverged["error"] is None  # k_mp = 1e9 at 2 kHz
        assert client.get(f"/api/sweeps/{sweep_id}/rows", params={"offset": 7}).json() == rows[7:]

        table = client.get(f"/api/sweeps/{sweep_id}/data.csv")
        assert table.headers["content-type"].startswith("text/csv")
        lines = list(csv.DictReader(io.StringIO(table.text)))
        assert [float(r["plant.params.coulomb"]) for r in lines] == [r["plant.params.coulomb"] for r in rows]
        parquet = client.get(f"/api/sweeps/{sweep_id}/data.parquet")
        frame = pq.read_table(io.BytesIO(parquet.content)).to_pylist()
        assert [r["rmse"] for r in frame] == [r["rmse"] for r in rows]
        jsonl = client.get(f"/api/sweeps/{sweep_id}/data.jsonl").text.splitlines()
        assert len(jsonl) == 9
        assert client.get(f"/api/sweeps/{sweep_id}/data.xlsx").status_code == 404
        assert any(s["id"] == sweep_id for s in client.get("/api/sweeps").json())


@pytest.mark.parametrize(
    ("spec", "loc"),
    [
        ({**SPEC, "grid": {"controller.params.kmp": [1.0]}}, ["body", "grid", "controller", "params", "kmp"]),
        (
            {**SPEC, "grid": {"controller.params.filters.0.frequency": [1.0]}},  # the base has no stage
            ["body", "grid", "controller", "params", "filters", 0, "frequency"],
        ),
        ({**SPEC, "base": {**BASE, "duration": -1}}, ["body", "base", "duration"]),
        ({**SPEC, "metrics": ["overshoot"]}, ["body", "metrics"]),
        ([1, 2], ["body"]),
        (
            {**SPEC, "grid": {"duration": {"linspace": [0.1, 0.2, 1001]}, "sensor.seed": list(range(1000))}},
            ["body", "grid"],
        ),
    ],
)
def test_a_bad_spec_is_refused_naming_its_field(server: RunningServer, spec: Any, loc: list[Any]) -> None:
    with _reader(server) as client:
        answer = client.post("/api/sweeps", json=spec)
        assert answer.status_code == 422, answer.text
        assert answer.json()["detail"][0]["loc"][: len(loc)] == loc, answer.json()


def test_a_second_sweep_waits_and_a_cancel_keeps_the_rows(server: RunningServer) -> None:
    with _reader(server) as client:
        sweep_id = client.post("/api/sweeps", json=LONG).json()["id"]
        busy = client.post("/api/sweeps", json=SPEC)
        assert busy.status_code == 409, busy.text
        assert (
            busy.json()["detail"][0]["loc"] == ["body", "sweep"]
            and busy.json()["detail"][0]["sweep"] == sweep_id
        )
        wait_for(lambda: client.get(f"/api/sweeps/{sweep_id}").json()["progress"]["stored"] > 0, 300, "rows")
        assert client.post(f"/api/sweeps/{sweep_id}/cancel").status_code == 202
        out = _finished(client, sweep_id)
        assert out["status"] == "cancelled", out
        kept = client.get(f"/api/sweeps/{sweep_id}/rows").json()
        assert 0 < len(kept) == out["progress"]["stored"] < 2000
        assert out["message"] == f"cancelled after {len(kept)} of 2000 scenarios"
        assert [r["plant.params.coulomb"] for r in kept] == pytest.approx(
            [3.0 * i / 1999 for i in range(len(kept))], rel=1e-12
        )
        assert client.post(f"/api/sweeps/{sweep_id}/cancel").status_code == 409  # no longer running


def test_a_crash_keeps_the_stored_rows_and_marks_the_sweep_interrupted(
    stagelab_server_factory: Callable[..., RunningServer],
) -> None:
    server = stagelab_server_factory()
    with _reader(server) as client:
        sweep_id = client.post("/api/sweeps", json=LONG).json()["id"]
        wait_for(lambda: client.get(f"/api/sweeps/{sweep_id}").json()["progress"]["stored"] > 0, 300, "rows")
    children = psutil.Process(server.process.pid).children(recursive=True)  # loops, forkserver, workers
    assert len(children) >= 3, children
    server.process.send_signal(signal.SIGKILL)
    server.process.wait(30)
    _gone, alive = psutil.wait_procs(children, timeout=20)
    assert not alive, f"orphaned after the service died: {[p.cmdline()[-1][:80] for p in alive]}"
    store = Store(f"sqlite:///{server.data_dir / 'stagelab.db'}")
    try:
        stored = store.sweep_rows(sweep_id)
        assert stored and store.sweep(sweep_id).status == "running"  # type: ignore[union-attr]
        store.recover()
        row = store.sweep(sweep_id)
        assert row is not None and row.status == "interrupted" and row.done == len(stored)
        assert store.sweep_rows(sweep_id) == stored
    finally:
        store.engine.dispose()
