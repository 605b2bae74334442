"""The records store: one SQLAlchemy engine, short transactions, portable SQL.

SQLite (the default, ``data/stagelab.db``) is opened in WAL mode with ``synchronous=NORMAL``: readers never
block the writer, and a committed transaction survives a killed process (only a power cut may lose the
last commits). Any other SQLAlchemy URL (e.g. ``postgresql+psycopg://...``) works unchanged: the pragmas
are applied by a connect event on SQLite only. Each completed run is committed in its own transaction.
One service per database: :meth:`Store.recover` assumes nothing else is running experiments on it. The
SQLite file is the owner's only (0600); SQLite gives its WAL, shared-memory and journal files its mode.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sqlalchemy import (
    Engine,
    create_engine,
    delete,
    event,
    func,
    inspect,
    literal,
    select,
    text,
    update,
)
from sqlalchemy.engine import make_url
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker, undefer

from backend.records.models import (
    AuditRow,
    Base,
    CaptureRow,
    ExperimentRow,
    IdentificationRow,
    ParamSetRow,
    RecordingRow,
    RunRow,
    SweepRow,
    SweepRowsRow,
    utcnow,
)
from backend.records.traces import decode_trace, encode_trace

INTERRUPTED_AT_STARTUP = "the service stopped while it ran (found running at startup)"


def jsonable(value: Any) -> Any:
    """``value`` with tuples as lists, numpy scalars as Python numbers and non-finite floats as None."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@dataclass
class Trace:
    """Stored samples of a run or a capture, ready to export; ``t`` is 0 at the step (trigger)."""

    kind: str
    id: int
    rig: str
    sample_rate: float
    trigger: int
    start: int
    channels: list[str]
    units: list[str]
    data: NDArray[np.float64]
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def t(self) -> NDArray[np.float64]:
        """Time of each sample relative to the trigger, s."""
        return (np.arange(self.data.shape[0]) + self.start - self.trigger) / self.sample_rate


def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA busy_timeout=10000")
    finally:
        cursor.close()


def _private_file(path: Path) -> None:
    """Create ``path`` (and its folder) readable by its owner only, or take the other users' access
    away from an existing one (a database of an earlier version, created 0644)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    os.close(os.open(path, os.O_WRONLY | os.O_CREAT, 0o600))
    for file in (path, *(path.with_name(path.name + end) for end in ("-wal", "-shm", "-journal"))):
        if file.exists() and file.stat().st_mode & 0o077:
            file.chmod(file.stat().st_mode & 0o700)


class Store:
    """The records database: audit log, captures, experiments and runs, parameter sets, identifications."""

    def __init__(self, url: str) -> None:
        self.url = url
        parsed = make_url(url)
        if parsed.get_backend_name() == "sqlite" and parsed.database not in (None, "", ":memory:"):
            _private_file(Path(str(parsed.database)))
        self.engine: Engine = create_engine(url)
        if self.engine.dialect.name == "sqlite":
            event.listen(self.engine, "connect", _sqlite_pragmas)
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)
        Base.metadata.create_all(self.engine)
        self._add_new_columns()

    def _add_new_columns(self) -> None:
        """Add the columns a newer schema has to the tables of an older database (``create_all``
        creates missing tables only): each new column has a default, so old rows read it."""
        known = inspect(self.engine)
        with self.engine.begin() as conn:
            for table in Base.metadata.sorted_tables:
                present = {c["name"] for c in known.get_columns(table.name)}
                for column in table.columns:
                    if column.name in present:
                        continue
                    dialect = self.engine.dialect
                    kind = column.type.compile(dialect=dialect)
                    default = getattr(column.default, "arg", None)
                    value = literal(default, column.type).compile(
                        dialect=dialect, compile_kwargs={"literal_binds": True}
                    )
                    fill = "" if default is None else f" DEFAULT {value}"
                    conn.execute(text(f"ALTER TABLE {table.name} ADD COLUMN {column.name} {kind}{fill}"))

    def close(self) -> None:
        """Close every pooled connection."""
        self.engine.dispose()

    def session(self) -> Session:
        """A new session (objects stay usable after commit)."""
        return self._sessions()

    # ---- audit and captures (written by the recorder) ---------------------------------------------

    def add_all(self, rows: Iterable[AuditRow | CaptureRow]) -> None:
        """Insert rows in one transaction."""
        with self._sessions.begin() as s:
            s.add_all(list(rows))

    def audit(self, rig: str | None = None, limit: int = 100, before: int | None = None) -> list[AuditRow]:
        """The latest audit entries, newest first (optionally of one rig, with ids below ``before``)."""
        query = select(AuditRow).order_by(AuditRow.id.desc()).limit(limit)
        if rig is not None:
            query = query.where(AuditRow.rig == rig)
        if before is not None:
            query = query.where(AuditRow.id < before)
        with self.session() as s:
            return list(s.scalars(query))

    def captures(self, rig: str | None = None, limit: int = 100) -> list[CaptureRow]:
        """The latest stored captures (without samples), newest first."""
        query = select(CaptureRow).order_by(CaptureRow.id.desc()).limit(limit)
        if rig is not None:
            query = query.where(CaptureRow.rig == rig)
        with self.session() as s:
            return list(s.scalars(query))

    def capture(self, capture_id: int) -> CaptureRow | None:
        """One stored capture's metadata."""
        with self.session() as s:
            return s.get(CaptureRow, capture_id)

    def capture_trace(self, capture_id: int) -> Trace | None:
        """One stored capture's samples."""
        with self.session() as s:
            row = s.get(CaptureRow, capture_id, options=[undefer(CaptureRow.trace)])
            if row is None:
                return None
            return Trace(
                "capture",
                row.id,
                row.rig,
                row.sample_rate,
                row.trigger_sample,
                row.start_sample,
                list(row.channels),
                list(row.units),
                decode_trace(row.trace),
                {
                    "setpoint": row.setpoint,
                    "initial": row.initial,
                    "metrics": row.metrics,
                    "controller": row.controller,
                    "rig_capture": row.rig_capture,
                    "wall_time": row.wall_time.isoformat(),
                    "source": row.source,
                    "trigger_config": row.trigger_config,
                },
            )

    # ---- named parameter sets -----------------------------------------------------------------------

    def save_paramset(
        self, rig: str, name: str, controller: str, params: dict[str, Any], who: str
    ) -> ParamSetRow:
        """Save (or replace) the set ``name`` of ``rig``; of two concurrent saves of a name the last wins."""
        for attempt in range(2):
            try:
                with self._sessions.begin() as s:
                    row = s.scalars(
                        select(ParamSetRow).where(ParamSetRow.rig == rig, ParamSetRow.name == name)
                    ).one_or_none()
                    if row is None:
                        row = ParamSetRow(rig=rig, name=name)
                        s.add(row)
                    row.controller, row.params, row.who = controller, jsonable(params), who
                    row.created = utcnow()
                return row
            except IntegrityError:  # another save inserted the name between our select and insert
                if attempt:
                    raise
        raise AssertionError("unreachable")

    def paramsets(self, rig: str, controller: str | None = None) -> list[ParamSetRow]:
        """The sets of ``rig`` (optionally of one controller), by name."""
        query = select(ParamSetRow).where(ParamSetRow.rig == rig).order_by(ParamSetRow.name)
        if controller is not None:
            query = query.where(ParamSetRow.controller == controller)
        with self.session() as s:
            return list(s.scalars(query))

    def paramset(self, rig: str, name: str) -> ParamSetRow | None:
        """One set of ``rig`` by name."""
        with self.session() as s:
            return s.scalars(
                select(ParamSetRow).where(ParamSetRow.rig == rig, ParamSetRow.name == name)
            ).one_or_none()

    def delete_paramset(self, rig: str, name: str) -> bool:
        """Forget a set; False when there was none of that name."""
        with self._sessions.begin() as s:
            result = s.execute(delete(ParamSetRow).where(ParamSetRow.rig == rig, ParamSetRow.name == name))
        return bool(getattr(result, "rowcount", 0))

    # ---- experiments and runs -----------------------------------------------------------------------

    def create_experiment(self, rig: str, who: str, spec: dict[str, Any], total_runs: int) -> ExperimentRow:
        """A new experiment, status 'running'."""
        row = ExperimentRow(
            rig=rig,
            who=who,
            spec=jsonable(spec),
            status="running",
            created=utcnow(),
            total_runs=total_runs,
            completed_runs=0,
            progress=0.0,
        )
        with self._sessions.begin() as s:
            s.add(row)
        return row

    def delete_experiment(self, experiment_id: int) -> None:
        """Forget an experiment that never started (e.g. the rig refused its controller)."""
        with self._sessions.begin() as s:
            for run in s.scalars(select(RunRow).where(RunRow.experiment_id == experiment_id)):
                s.delete(run)
            row = s.get(ExperimentRow, experiment_id)
            if row is not None:
                s.delete(row)

    def start_run(
        self, experiment_id: int, index: int, setpoint: float, repeat: int, initial_position: float
    ) -> RunRow:
        """A run row in status 'running' (committed, so a crash leaves it to be marked 'interrupted')."""
        row = RunRow(
            experiment_id=experiment_id,
            index=index,
            setpoint=setpoint,
            repeat=repeat,
            initial_position=initial_position,
            status="running",
            started=utcnow(),
        )
        with self._sessions.begin() as s:
            s.add(row)
        return row

    def complete_run(
        self,
        run_id: int,
        *,
        data: ArrayLike,
        channels: Sequence[str],
        units: Sequence[str],
        sample_rate: float,
        trigger: int,
        start: int,
        metrics: dict[str, Any],
        controller: dict[str, Any],
        measured_initial: float | None = None,
        rig_capture: int | None = None,
    ) -> RunRow:
        """Store a run's samples and metrics and the experiment's progress, in one committed transaction."""
        trace = np.asarray(data, dtype=np.float64)
        blob = encode_trace(trace)
        with self._sessions.begin() as s:
            row = s.get(RunRow, run_id)
            if row is None:
                raise KeyError(run_id)
            row.status, row.finished = "completed", utcnow()
            row.trace, row.samples, row.channels, row.units = (
                blob,
                int(trace.shape[0]),
                list(channels),
                list(units),
            )
            row.sample_rate, row.trigger_sample, row.start_sample = (
                float(sample_rate),
                int(trigger),
                int(start),
            )
            row.metrics, row.controller = jsonable(metrics), jsonable(controller)
            row.measured_initial, row.rig_capture = measured_initial, rig_capture
            experiment = s.get(ExperimentRow, row.experiment_id)
            if experiment is not None:
                experiment.completed_runs += 1
                experiment.progress = experiment.completed_runs / max(experiment.total_runs, 1)
        return row

    def interrupt_run(self, run_id: int) -> None:
        """Mark a run that will not complete as 'interrupted'."""
        with self._sessions.begin() as s:
            s.execute(
                update(RunRow)
                .where(RunRow.id == run_id, RunRow.status == "running")
                .values(status="interrupted", finished=utcnow())
            )

    def finish_experiment(self, experiment_id: int, status: str, message: str | None = None) -> None:
        """End an experiment: completed, cancelled, failed or interrupted."""
        with self._sessions.begin() as s:
            row = s.get(ExperimentRow, experiment_id)
            if row is not None:
                row.status, row.finished, row.message = status, utcnow(), message

    def experiment(self, experiment_id: int) -> ExperimentRow | None:
        """One experiment."""
        with self.session() as s:
            return s.get(ExperimentRow, experiment_id)

    def experiments(self, rig: str | None = None, limit: int = 100) -> list[ExperimentRow]:
        """The latest experiments, newest first."""
        query = select(ExperimentRow).order_by(ExperimentRow.id.desc()).limit(limit)
        if rig is not None:
            query = query.where(ExperimentRow.rig == rig)
        with self.session() as s:
            return list(s.scalars(query))

    def runs(self, experiment_id: int) -> list[RunRow]:
        """An experiment's runs in order (without samples)."""
        query = select(RunRow).where(RunRow.experiment_id == experiment_id).order_by(RunRow.index)
        with self.session() as s:
            return list(s.scalars(query))

    def run(self, run_id: int) -> RunRow | None:
        """One run's metadata and metrics."""
        with self.session() as s:
            return s.get(RunRow, run_id)

    def run_trace(self, run_id: int) -> Trace | None:
        """One completed run's samples (None if the run does not exist or holds none)."""
        with self.session() as s:
            row = s.get(RunRow, run_id, options=[undefer(RunRow.trace)])
            if row is None or row.trace is None:
                return None
            assert (
                row.sample_rate is not None
                and row.trigger_sample is not None
                and row.start_sample is not None
            )
            return Trace(
                "run",
                row.id,
                _rig_of(s, row.experiment_id),
                row.sample_rate,
                row.trigger_sample,
                row.start_sample,
                list(row.channels or []),
                list(row.units or []),
                decode_trace(row.trace),
                {
                    "experiment_id": row.experiment_id,
                    "index": row.index,
                    "setpoint": row.setpoint,
                    "repeat": row.repeat,
                    "initial_position": row.initial_position,
                    "measured_initial": row.measured_initial,
                    "metrics": row.metrics,
                    "controller": row.controller,
                },
            )

    # ---- identifications ------------------------------------------------------------------------------

    def create_identification(
        self, rig: str, who: str, spec: dict[str, Any], controller: dict[str, Any], total_samples: int
    ) -> IdentificationRow:
        """A new identification of an excitation of ``total_samples``, status 'running'."""
        row = IdentificationRow(
            rig=rig,
            who=who,
            spec=jsonable(spec),
            status="running",
            created=utcnow(),
            controller=jsonable(controller),
            total_samples=total_samples,
        )
        with self._sessions.begin() as s:
            s.add(row)
        return row

    def delete_identification(self, identification_id: int) -> None:
        """Forget an identification that never started (the rig refused its excitation)."""
        with self._sessions.begin() as s:
            row = s.get(IdentificationRow, identification_id)
            if row is not None:
                s.delete(row)

    def finish_identification(
        self,
        identification_id: int,
        status: str,
        message: str | None,
        result: dict[str, Any] | None,
        recording: Trace | None,
    ) -> None:
        """Store an identification's end, its estimates and its recorded excitation, in one transaction."""
        with self._sessions.begin() as s:
            row = s.get(IdentificationRow, identification_id)
            if row is None:
                raise KeyError(identification_id)
            row.status, row.message, row.finished = status, message, utcnow()
            row.result = jsonable(result) if result is not None else None
            if recording is not None:
                row.trace, row.samples = encode_trace(recording.data), int(recording.data.shape[0])
                row.channels, row.units = list(recording.channels), list(recording.units)
                row.sample_rate, row.start_sample = float(recording.sample_rate), int(recording.start)

    def identification(self, identification_id: int) -> IdentificationRow | None:
        """One identification with its result (without samples)."""
        with self.session() as s:
            return s.get(IdentificationRow, identification_id)

    def identifications(self, rig: str | None = None, limit: int = 100) -> list[IdentificationRow]:
        """The latest identifications, newest first (optionally of one rig)."""
        query = select(IdentificationRow).order_by(IdentificationRow.id.desc()).limit(limit)
        if rig is not None:
            query = query.where(IdentificationRow.rig == rig)
        with self.session() as s:
            return list(s.scalars(query))

    def identification_trace(self, identification_id: int) -> Trace | None:
        """One identification's recorded excitation; ``t`` is 0 at its first sample (None: none)."""
        with self.session() as s:
            row = s.get(IdentificationRow, identification_id, options=[undefer(IdentificationRow.trace)])
            if row is None or row.trace is None:
                return None
            assert row.sample_rate is not None and row.start_sample is not None
            return Trace(
                "identification",
                row.id,
                row.rig,
                row.sample_rate,
                row.start_sample,
                row.start_sample,
                list(row.channels or []),
                list(row.units or []),
                decode_trace(row.trace),
                {"status": row.status, "spec": row.spec, "controller": row.controller},
            )

    # ---- sweeps ---------------------------------------------------------------------------------------

    def create_sweep(self, who: str, spec: dict[str, Any], total: int) -> SweepRow:
        """A new sweep of ``total`` scenarios, status 'running'."""
        row = SweepRow(who=who, spec=jsonable(spec), status="running", created=utcnow(), total=total, done=0)
        with self._sessions.begin() as s:
            s.add(row)
        return row

    def add_sweep_rows(self, sweep_id: int, first: int, rows: Sequence[Mapping[str, Any]]) -> None:
        """Store the sweep's rows ``first``, ``first + 1``, ... (in its order) and count them done."""
        with self._sessions.begin() as s:
            sweep = s.get(SweepRow, sweep_id)
            if sweep is None:
                raise KeyError(sweep_id)
            s.add(SweepRowsRow(sweep_id=sweep_id, first=first, rows=[dict(r) for r in rows]))
            sweep.done = max(sweep.done, first + len(rows))

    def finish_sweep(self, sweep_id: int, status: str, message: str | None) -> None:
        """Store a sweep's end."""
        with self._sessions.begin() as s:
            row = s.get(SweepRow, sweep_id)
            if row is None:
                raise KeyError(sweep_id)
            row.status, row.message, row.finished = status, message, utcnow()

    def sweep(self, sweep_id: int) -> SweepRow | None:
        """One sweep (without its rows)."""
        with self.session() as s:
            return s.get(SweepRow, sweep_id)

    def sweeps(self, limit: int = 100) -> list[SweepRow]:
        """The latest sweeps, newest first."""
        with self.session() as s:
            return list(s.scalars(select(SweepRow).order_by(SweepRow.id.desc()).limit(limit)))

    def sweep_rows(self, sweep_id: int, offset: int = 0, limit: int | None = None) -> list[dict[str, Any]]:
        """A sweep's stored rows in its order, from ``offset`` on (at most ``limit``)."""
        query = select(SweepRowsRow).where(SweepRowsRow.sweep_id == sweep_id).order_by(SweepRowsRow.first)
        with self.session() as s:
            rows = [r for part in s.scalars(query) for r in part.rows]
        return rows[offset : None if limit is None else offset + limit]

    # ---- recordings ---------------------------------------------------------------------------------

    def add_recording(self, row: RecordingRow) -> RecordingRow:
        """Insert a new recording's row (its id is set on return)."""
        with self._sessions.begin() as s:
            s.add(row)
        return row

    def update_recording(self, recording_id: int, **values: Any) -> None:
        """Set columns of a recording (its counts after a part, its end)."""
        with self._sessions.begin() as s:
            s.execute(update(RecordingRow).where(RecordingRow.id == recording_id).values(**values))

    def recording(self, recording_id: int) -> RecordingRow | None:
        """One recording's row."""
        with self.session() as s:
            return s.get(RecordingRow, recording_id)

    def recordings(self, rig: str | None = None, limit: int = 100) -> list[RecordingRow]:
        """The latest recordings, newest first."""
        query = select(RecordingRow).order_by(RecordingRow.id.desc()).limit(limit)
        if rig is not None:
            query = query.where(RecordingRow.rig == rig)
        with self.session() as s:
            return list(s.scalars(query))

    def recover(self) -> tuple[int, int]:
        """At startup: experiments, runs, identifications and sweeps still 'running' belong to a dead
        process; mark them 'interrupted' (a sweep keeps the rows it stored).

        Returns the numbers of experiments and runs marked.
        """
        now = utcnow()
        with self._sessions.begin() as s:
            s.execute(
                update(RecordingRow)
                .where(RecordingRow.status == "running")
                .values(status="interrupted", finished=now, message=INTERRUPTED_AT_STARTUP)
            )
            s.execute(
                update(SweepRow)
                .where(SweepRow.status == "running")
                .values(status="interrupted", finished=now, message=INTERRUPTED_AT_STARTUP)
            )
            s.execute(
                update(IdentificationRow)
                .where(IdentificationRow.status == "running")
                .values(status="interrupted", finished=now, message=INTERRUPTED_AT_STARTUP)
            )
            experiments = s.execute(
                update(ExperimentRow)
                .where(ExperimentRow.status == "running")
                .values(status="interrupted", finished=now, message=INTERRUPTED_AT_STARTUP)
            )
            runs = s.execute(
                update(RunRow).where(RunRow.status == "running").values(status="interrupted", finished=now)
            )
            return int(getattr(experiments, "rowcount", 0)), int(getattr(runs, "rowcount", 0))

    def counts(self) -> dict[str, int]:
        """Rows per table."""
        with self.session() as s:
            return {
                model.__tablename__: int(s.scalar(select(func.count()).select_from(model)) or 0)
                for model in (AuditRow, CaptureRow, ExperimentRow, RunRow)
            }


def _rig_of(session: Session, experiment_id: int) -> str:
    experiment = session.get(ExperimentRow, experiment_id)
    return experiment.rig if experiment is not None else ""
