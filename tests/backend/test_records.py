"""The records store against a SQLite file and a real PostgreSQL server (``tests.backend.postgres``): WAL,
durability, recovery, traces, exports and the recorder."""

from __future__ import annotations

import csv
import io
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.io
from sqlalchemy import text
from sqlalchemy.dialects import postgresql
from sqlalchemy.schema import CreateIndex, CreateTable

from backend.experiments import ExperimentSpec, summary_table
from backend.records import Recorder, Store, Trace
from backend.records.export import table_csv, trace_csv, trace_mat
from backend.records.models import AuditRow, Base, RecordingRow, utcnow
from backend.records.recording import MAT_SAMPLES, recording_summary
from backend.records.traces import decode_trace, encode_trace
from backend.rigs.config import load_rigs
from backend.rigs.simulated import SimulatedRig
from simulation.metrics import mean_std

METRICS = {
    "overshoot_percent": 2.5,
    "settling_time": 0.048,
    "steady_state_error": -2e-5,
    "rmse": 2.6e-4,
    "peak_time": 0.16,
    "final_value": 3.2e-4,
    "rise_time": 0.027,
}
CHANNELS = ["position", "command", "model_position", "error", "control_u1", "control_u2"]
UNITS = ["m", "m", "m", "m", "V", "V"]


@pytest.fixture(params=["sqlite", "postgresql"])
def url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A new database: a SQLite file, or a database on the session's PostgreSQL server."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'records.db'}"
    postgres: str = request.getfixturevalue("postgres_url")
    return postgres


@pytest.fixture
def store(url: str) -> Iterator[Store]:
    s = Store(url)
    yield s
    s.close()


def _trace(n: int = 2200, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 1e4
    position = -0.65e-3 + 0.95e-3 * (1 - np.exp(-t / 0.01)) + rng.normal(0, 0.5e-6, n)
    return np.column_stack(
        [
            position,
            position * 0.99,
            position * 0.98,
            position * 0.01,
            3.3 + rng.normal(0, 0.1, n),
            4.7 + rng.normal(0, 0.1, n),
        ]
    )


def _experiment_with_runs(store: Store, completed: int, total: int) -> tuple[int, list[int]]:
    exp = store.create_experiment("solenoid-x", "tester", {"controller": {"name": "mrzvb"}}, total)
    ids = []
    for i in range(completed):
        run = store.start_run(exp.id, i, 0.3e-3, i, -0.65e-3)
        store.complete_run(
            run.id,
            data=_trace(seed=i),
            channels=CHANNELS,
            units=UNITS,
            sample_rate=1e4,
            trigger=1300 + 10_000 * i,
            start=1100 + 10_000 * i,
            metrics={**METRICS, "rmse": METRICS["rmse"] + i * 1e-6},
            controller={"name": "mrzvb", "params": {"k_mp": 0.2}},
        )
        ids.append(run.id)
    return exp.id, ids


@pytest.mark.parametrize("url", ["sqlite"], indirect=True)
def test_sqlite_is_opened_in_wal_mode_with_normal_sync(store: Store, tmp_path: Path) -> None:
    with store.engine.connect() as conn:
        assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert conn.execute(text("PRAGMA synchronous")).scalar() == 1  # NORMAL
        assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
    plain = sqlite3.connect(tmp_path / "records.db")  # the mode is persistent in the file
    try:
        assert plain.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    finally:
        plain.close()


def test_schema_is_portable_to_postgresql() -> None:
    dialect = postgresql.dialect()  # type: ignore[no-untyped-call]
    for table in Base.metadata.sorted_tables:
        ddl = str(CreateTable(table).compile(dialect=dialect))
        unbinary = ("audit", "experiments", "paramsets", "sweeps", "sweep_rows", "recordings")
        assert "BYTEA" in ddl or table.name in unbinary
        for index in table.indexes:
            str(CreateIndex(index).compile(dialect=dialect))
    assert set(Base.metadata.tables) == {
        "audit",
        "captures",
        "experiments",
        "runs",
        "paramsets",
        "identifications",
        "sweeps",
        "sweep_rows",
        "recordings",
    }


def test_timestamps_read_back_as_utc(store: Store) -> None:
    # the test server's TimeZone is America/New_York: an aware datetime must still come back in UTC
    before = datetime.now(UTC)
    exp = store.create_experiment("solenoid-x", "tester", {}, 1)
    store.finish_experiment(exp.id, "completed")
    row = store.experiment(exp.id)
    assert row is not None and row.finished is not None
    for stamp in (row.created, row.finished):
        assert stamp.utcoffset() == timedelta(0) and stamp.isoformat().endswith("+00:00")
        assert abs(stamp - before) < timedelta(seconds=30)


def test_a_value_longer_than_its_column_is_clipped_not_lost(store: Store) -> None:
    # SQLite keeps any length; PostgreSQL refuses the whole transaction ("value too long"), which lost
    # every audit row of the recorder's batch and failed the experiment's creation
    who = "operator@" + "x" * 300  # e.g. a forwarded client address
    rows = [
        AuditRow(rig="solenoid-x", who=w, command="arm", old_value=None, new_value=None, sample=i,
                 rig_time=0.0, wall_time=datetime.now(UTC))
        for i, w in enumerate((who, "bob"))
    ]  # fmt: skip
    store.add_all(rows)
    stored = {row.sample: row.who for row in store.audit("solenoid-x")}
    assert stored[1] == "bob" and len(stored[0]) == 200 and stored[0].startswith("operator@xxx")
    exp = store.create_experiment("solenoid-x", who, {}, 1)
    row = store.experiment(exp.id)
    assert row is not None and row.who == stored[0]


def test_a_database_of_an_older_schema_gets_the_new_columns(url: str) -> None:
    """An audit table written before ``forced`` existed is opened, its rows read as not forced, and the
    new column takes new rows (``create_all`` alone creates missing tables, not missing columns)."""

    def entry(sample: int, **extra: bool) -> AuditRow:
        return AuditRow(rig="piezo-x", who="op", command="arm", old_value=None, new_value=None,
                        sample=sample, rig_time=0.0, wall_time=datetime.now(UTC), **extra)  # fmt: skip

    old = Store(url)
    old.add_all([entry(1)])
    with old.engine.begin() as conn:
        conn.execute(text("ALTER TABLE audit DROP COLUMN forced"))  # as the older schema wrote it
    old.close()
    store = Store(url)
    try:
        store.add_all([entry(2, forced=True)])
        assert {row.sample: row.forced for row in store.audit("piezo-x")} == {1: False, 2: True}
    finally:
        store.close()


def test_trace_codec_round_trips_float32_and_compresses() -> None:
    data = _trace()
    blob = encode_trace(data)
    back = decode_trace(blob)
    assert back.shape == data.shape
    assert np.array_equal(back, data.astype(np.float32).astype(np.float64))
    assert len(blob) < 0.75 * data.size * 4  # well below raw float32
    with pytest.raises(ValueError, match="samples x channels"):
        encode_trace(np.zeros(5))
    with pytest.raises(ValueError, match="not a stagelab trace"):
        decode_trace(b"XXXX" + blob[4:])


def test_completed_runs_update_progress_and_read_back(store: Store) -> None:
    exp_id, ids = _experiment_with_runs(store, completed=3, total=4)
    exp = store.experiment(exp_id)
    assert exp is not None and exp.completed_runs == 3 and exp.progress == pytest.approx(0.75)
    runs = store.runs(exp_id)
    assert [r.index for r in runs] == [0, 1, 2] and all(r.status == "completed" for r in runs)
    trace = store.run_trace(ids[1])
    assert trace is not None and trace.rig == "solenoid-x" and trace.units == UNITS
    assert trace.t[0] == pytest.approx(-0.02) and trace.t[200] == 0.0
    assert np.allclose(trace.data, _trace(seed=1), rtol=1e-6, atol=0)
    assert store.run_trace(999) is None and store.run(999) is None


def test_recover_marks_running_experiments_and_runs_interrupted(store: Store, url: str) -> None:
    exp_id, ids = _experiment_with_runs(store, completed=2, total=5)
    unfinished = store.start_run(exp_id, 2, 0.3e-3, 2, -0.65e-3)
    done_id, _ = _experiment_with_runs(store, completed=1, total=1)
    store.finish_experiment(done_id, "completed")
    store.close()
    reopened = Store(url)  # as after a restart
    try:
        assert reopened.recover() == (1, 1)
        exp = reopened.experiment(exp_id)
        assert exp is not None and exp.status == "interrupted" and exp.finished is not None and exp.message
        statuses = {r.id: r.status for r in reopened.runs(exp_id)}
        assert statuses == {ids[0]: "completed", ids[1]: "completed", unfinished.id: "interrupted"}
        finished = reopened.experiment(done_id)
        assert finished is not None and finished.status == "completed"
        assert reopened.recover() == (0, 0)
    finally:
        reopened.close()


def test_an_identification_keeps_its_recording_and_a_dead_one_is_interrupted(store: Store, url: str) -> None:
    spec = {"excitation": {"kind": "prbs", "duration": 1.0}}
    controller = {"name": "mrc", "params": {"k_mp": 1.0}}
    done = store.create_identification("piezo-x", "tester", spec, controller, 4)
    data = np.array([[1e-7, 0.0, 2e-9, 0.5], [-1e-7, 0.0, -3e-9, -0.25], [1e-7, 0.0, 1e-9, 0.125]])
    channels, units = ["excitation", "setpoint", "position", "control_u"], ["m", "m", "m", "m"]
    recording = Trace("identification", done.id, "piezo-x", 10_000.0, 500, 500, channels, units, data)
    store.finish_identification(done.id, "tripped", "e-stop", {"fit": {"of": "plant"}}, recording)
    running = store.create_identification("piezo-x", "tester", spec, controller, 4)
    store.close()
    reopened = Store(url)  # as after a restart
    try:
        reopened.recover()
        row = reopened.identification(done.id)
        assert row is not None and (row.status, row.message, row.samples, row.total_samples) == (
            "tripped",
            "e-stop",
            3,
            4,
        )
        assert row.result == {"fit": {"of": "plant"}} and row.controller == controller
        trace = reopened.identification_trace(done.id)
        assert trace is not None and trace.channels == channels and trace.start == trace.trigger == 500
        np.testing.assert_allclose(trace.data, data, rtol=1e-6)
        assert trace.t[0] == 0.0 and trace.t[-1] == pytest.approx(2e-4)
        dead = reopened.identification(running.id)
        assert dead is not None and dead.status == "interrupted" and dead.finished is not None
        assert reopened.identification_trace(running.id) is None
        assert [r.id for r in reopened.identifications("piezo-x")] == [running.id, done.id]
    finally:
        reopened.close()


def test_a_recording_row_keeps_its_counts_and_a_dead_one_is_interrupted(store: Store, url: str) -> None:
    def row(status: str) -> RecordingRow:
        return RecordingRow(
            rig="piezo-x",
            who="tester",
            spec={"max_duration": 60.0},
            status=status,
            created=utcnow(),
            path="/nowhere",
            sample_rate=10_000.0,
            channels=["position", "control_u"],
            units=["m", "V"],
            metadata_={"rig_config": {"id": "piezo-x"}},
        )

    done = store.add_recording(row("running"))
    gaps, events = [[1000, 1100], [5000, 0]], [{"type": "trip", "sample": 4000, "cause": "estop"}]
    store.update_recording(done.id, status="completed", samples=10_000, parts=2, gaps=gaps, events=events)
    running = store.add_recording(row("running"))
    store.close()
    reopened = Store(url)  # as after a restart
    try:
        reopened.recover()
        kept = reopened.recording(done.id)
        assert kept is not None and kept.status == "completed" and kept.gaps == gaps and kept.events == events
        assert kept.metadata_ == {"rig_config": {"id": "piezo-x"}} and kept.samples == 10_000
        dead = reopened.recording(running.id)
        assert dead is not None and dead.status == "interrupted" and dead.finished is not None
        assert [r.id for r in reopened.recordings("piezo-x")] == [running.id, done.id]
        assert "mat" in recording_summary(kept, None)["links"]
        reopened.update_recording(done.id, samples=MAT_SAMPLES + 1)
        longer = reopened.recording(done.id)
        assert longer is not None and "mat" not in recording_summary(longer, None)["links"]  # 413: no link
    finally:
        reopened.close()


def test_a_committed_run_survives_kill_9_of_the_writer(url: str) -> None:
    script = textwrap.dedent(f"""
        import os, signal, numpy as np
        from backend.records import Store
        store = Store("{url}")
        exp = store.create_experiment("solenoid-x", "tester", {{}}, 2)
        run = store.start_run(exp.id, 0, 1e-3, 0, 0.0)
        store.complete_run(run.id, data=np.ones((100, 2)), channels=["position", "command"], units=["m", "m"],
                           sample_rate=1e4, trigger=10, start=0, metrics={{"rmse": 1.0}}, controller={{}})
        store.start_run(exp.id, 1, 1e-3, 1, 0.0)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run(
        [sys.executable, "-c", script],
        cwd=Path(__file__).parents[2],
        capture_output=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    store = Store(url)
    try:
        assert store.recover() == (1, 1)
        runs = store.runs(1)
        assert [r.status for r in runs] == ["completed", "interrupted"]
        trace = store.run_trace(runs[0].id)
        assert trace is not None and trace.data.shape == (100, 2)
        if store.engine.dialect.name == "sqlite":
            with store.engine.connect() as conn:
                assert conn.execute(text("PRAGMA integrity_check")).scalar() == "ok"
    finally:
        store.close()


def test_trace_exports_csv_with_units_and_mat(store: Store) -> None:
    _, ids = _experiment_with_runs(store, completed=1, total=1)
    trace = store.run_trace(ids[0])
    assert trace is not None
    rows = list(csv.reader(io.StringIO(trace_csv(trace))))
    assert rows[0] == [
        "t [s]",
        "position [m]",
        "command [m]",
        "model_position [m]",
        "error [m]",
        "control_u1 [V]",
        "control_u2 [V]",
    ]
    assert len(rows) == 1 + 2200
    values = np.array(rows[1:], dtype=float)
    assert values[200, 0] == 0.0 and np.allclose(values[:, 1], trace.data[:, 0], rtol=1e-8, atol=0)
    mat = scipy.io.loadmat(io.BytesIO(trace_mat(trace)), squeeze_me=True)
    assert mat["t"].shape == (2200,) and mat["position"].shape == (2200,)
    assert float(mat["sample_rate"]) == 1e4
    assert np.allclose(mat["control_u2"], trace.data[:, 5])
    assert str(mat["units"]["position"]) == "m" and str(mat["units"]["t"]) == "s"
    meta = mat["metadata"]
    assert str(meta["rig"]) == "solenoid-x" and float(meta["setpoint"]) == 0.3e-3
    assert float(meta["metrics"].item()["rmse"]) == pytest.approx(METRICS["rmse"])
    assert str(meta["controller"].item()["name"]) == "mrzvb"


def test_summary_table_is_the_mean_and_population_std(store: Store) -> None:
    exp_id, _ = _experiment_with_runs(store, completed=3, total=3)
    spec = ExperimentSpec.model_validate({"controller": {"name": "mrzvb"}, "setpoints": [0.3e-3]})
    table = summary_table(store.runs(exp_id), spec)
    assert len(table) == 1
    row = table[0]
    expected = mean_std([METRICS["rmse"] + i * 1e-6 for i in range(3)])
    assert row["n"] == 3 and row["setpoint"] == 0.3e-3 and row["controller"] == "mrzvb"
    assert (row["rmse_mean"], row["rmse_std"]) == pytest.approx(expected)
    assert row["rmse_std"] == pytest.approx(np.std([0, 1e-6, 2e-6]))  # divides by N (7.4), not N - 1
    lines = table_csv(table).splitlines()
    assert lines[0].startswith(
        "setpoint [m],controller,n,overshoot_mean [%],overshoot_std [%],settling_time_mean [s]"
    )
    assert lines[1].startswith("0.0003,mrzvb,3,")


def _rig() -> SimulatedRig:
    return SimulatedRig(next(c for c in load_rigs() if c.id == "solenoid-x"))


def test_recorder_writes_commands_and_captures_off_the_loop_thread(store: Store) -> None:
    rig = _rig()
    recorder = Recorder(store, [rig])
    writers: set[str] = set()
    add_all = store.add_all

    def spy(rows: Any) -> None:
        writers.add(threading.current_thread().name)
        time.sleep(0.05)  # a slow database must not slow the loop
        add_all(rows)

    store.add_all = spy  # type: ignore[method-assign]
    recorder.start()
    try:
        for _ in range(3):
            rig.step_block()
        rig.arm("alice")
        rig.set_controller("mrzvb", {"k_mp": 0.25}, "alice")
        step = rig.set_setpoint(0.3e-3, "bob")
        durations = []
        for _ in range(25):
            began = time.perf_counter()
            rig.step_block()
            durations.append(time.perf_counter() - began)
        assert max(durations[1:]) < 0.04  # never waits for the 50 ms writes
        assert recorder.flush(10)
    finally:
        recorder.stop()
    assert writers == {"records-writer"}
    entries = {e.command: e for e in store.audit("solenoid-x")}
    assert set(entries) == {"arm", "controller", "setpoint"}
    assert entries["arm"].who == "alice" and entries["arm"].old_value == {
        "armed": False,
        "trip": None,
        "setpoint": -0.65e-3,
    }
    assert entries["controller"].new_value["params"]["k_mp"] == 0.25
    assert (entries["setpoint"].who, entries["setpoint"].old_value, entries["setpoint"].new_value) == (
        "bob",
        -0.65e-3,
        0.3e-3,
    )
    assert entries["setpoint"].sample == step["sample"] and entries["setpoint"].wall_time.tzinfo is not None
    [capture] = store.captures("solenoid-x")
    internals = ["m s", "m s", "V", "V"]  # the controller's integrators and outputs (rig.INTERNALS)
    assert capture.trigger_sample == step["sample"] and capture.units == [*UNITS, *internals]
    trace = store.capture_trace(capture.id)
    assert trace is not None and trace.data.shape == (2200, 10) and trace.t[200] == 0.0
    assert capture.metrics["settling_time"] is not None
    assert store.counts() == {"audit": 3, "captures": 1, "experiments": 0, "runs": 0}


def test_default_sqlite_url_creates_its_folder(tmp_path: Path) -> None:
    folder = tmp_path / "not" / "yet"
    store = Store(f"sqlite:///{folder / 'stagelab.db'}")
    try:
        assert (folder / "stagelab.db").exists()
    finally:
        store.close()
    assert os.path.isdir(folder)
