"""The records schema (SQLAlchemy 2.0 typed models): audit log, captures, experiments and their runs,
parameter sets, identifications, sweeps and their rows.

Portable SQL only (SQLite and PostgreSQL): JSON columns for structured values, ``LargeBinary`` for traces
(see :mod:`backend.records.traces`), UTC timestamps. Column names avoid SQL keywords. Units are SI.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Dialect,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

EXPERIMENT_STATUSES = ("running", "completed", "cancelled", "failed", "interrupted")
IDENTIFICATION_STATUSES = ("running", "completed", "tripped", "cancelled", "failed", "interrupted")
RUN_STATUSES = ("running", "completed", "interrupted")
RECORDING_STATUSES = ("running", "completed", "failed", "interrupted")
SWEEP_STATUSES = ("running", "completed", "cancelled", "failed", "interrupted")


class UTCDateTime(TypeDecorator[datetime]):
    """An aware UTC datetime on every backend (SQLite stores it naive, in UTC)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("timestamps must be timezone-aware")
        value = value.astimezone(UTC)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        # PostgreSQL answers in its session's TimeZone
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


class ClippedString(TypeDecorator[str]):
    """A ``VARCHAR(length)`` that clips a longer value to its length (SQLite keeps any length; PostgreSQL
    refuses the whole transaction, so one overlong name would lose every row written with it)."""

    impl = String
    cache_ok = True

    def __init__(self, length: int) -> None:
        super().__init__(length)
        self.length = length

    def process_bind_param(self, value: str | None, dialect: Dialect) -> str | None:
        return value[: self.length] if value is not None else value


def utcnow() -> datetime:
    """Now, as an aware UTC datetime."""
    return datetime.now(UTC)


class Base(DeclarativeBase):
    """Base of the records models."""


class AuditRow(Base):
    """One accepted rig command: who changed what, from which value to which, at which sample."""

    __tablename__ = "audit"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    rig: Mapped[str] = mapped_column(String(64), index=True)
    who: Mapped[str] = mapped_column(ClippedString(200))
    command: Mapped[str] = mapped_column(String(32), index=True)
    old_value: Mapped[Any] = mapped_column(JSON, nullable=True)
    new_value: Mapped[Any] = mapped_column(JSON, nullable=True)
    sample: Mapped[int] = mapped_column(BigInteger, doc="Rig sample index at which the command took effect")
    rig_time: Mapped[float] = mapped_column(Float, doc="Rig time of that sample, s")
    wall_time: Mapped[datetime] = mapped_column(
        UTCDateTime, doc="UTC time the block carrying it was published"
    )
    forced: Mapped[bool] = mapped_column(
        Boolean, default=False, doc="A refusal (a design unstable at the rig's rate) overridden with force"
    )


class CaptureRow(Base):
    """A capture the rig announced (a full-rate window around a step), with its samples."""

    __tablename__ = "captures"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    rig: Mapped[str] = mapped_column(String(64), index=True)
    rig_capture: Mapped[int] = mapped_column(
        Integer, doc="The rig's own capture id (restarts with the service)"
    )
    trigger_sample: Mapped[int] = mapped_column(BigInteger)
    start_sample: Mapped[int] = mapped_column(BigInteger)
    sample_rate: Mapped[float] = mapped_column(Float)
    samples: Mapped[int] = mapped_column(Integer)
    channels: Mapped[list[str]] = mapped_column(JSON)
    units: Mapped[list[str]] = mapped_column(JSON)
    setpoint: Mapped[float] = mapped_column(Float)
    initial: Mapped[float] = mapped_column(Float)
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON)
    controller: Mapped[dict[str, Any]] = mapped_column(JSON)
    trace: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)
    wall_time: Mapped[datetime] = mapped_column(UTCDateTime)
    source: Mapped[str] = mapped_column(
        String(16), default="step", doc="step (a set point or manual trigger) or trigger (a channel trigger)"
    )
    trigger_config: Mapped[dict[str, Any] | None] = mapped_column(
        JSON,
        nullable=True,
        doc="The channel trigger that fired it (backend.rigs.triggers), with cause and number",
    )


class ExperimentRow(Base):
    """A step-response experiment on a live rig: set points x repeats under one controller."""

    __tablename__ = "experiments"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    rig: Mapped[str] = mapped_column(String(64), index=True)
    who: Mapped[str] = mapped_column(ClippedString(200))
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16), index=True)
    message: Mapped[str | None] = mapped_column(Text, nullable=True, doc="Why it ended other than completed")
    created: Mapped[datetime] = mapped_column(UTCDateTime)
    finished: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    total_runs: Mapped[int] = mapped_column(Integer)
    completed_runs: Mapped[int] = mapped_column(Integer, default=0)
    progress: Mapped[float] = mapped_column(Float, default=0.0, doc="Completed fraction of the runs, 0..1")


class RunRow(Base):
    """One step of an experiment: from the initial position to one set point, one repeat."""

    __tablename__ = "runs"
    __table_args__ = (UniqueConstraint("experiment_id", "run_index"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id"), index=True)
    index: Mapped[int] = mapped_column("run_index", Integer, doc="Position in the experiment, from 0")
    setpoint: Mapped[float] = mapped_column(Float)
    repeat: Mapped[int] = mapped_column(Integer, doc="Repeat number at this set point, from 0")
    initial_position: Mapped[float] = mapped_column(Float, doc="Commanded start of the step, m")
    status: Mapped[str] = mapped_column(String(16), index=True)
    started: Mapped[datetime] = mapped_column(UTCDateTime)
    finished: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    measured_initial: Mapped[float | None] = mapped_column(
        Float, nullable=True, doc="Position at the step, m"
    )
    metrics: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    controller: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    rig_capture: Mapped[int | None] = mapped_column(Integer, nullable=True)
    trigger_sample: Mapped[int | None] = mapped_column(BigInteger, nullable=True)
    start_sample: Mapped[int | None] = mapped_column(BigInteger, nullable=True)
    sample_rate: Mapped[float | None] = mapped_column(Float, nullable=True)
    samples: Mapped[int | None] = mapped_column(Integer, nullable=True)
    channels: Mapped[list[str] | None] = mapped_column(JSON, nullable=True)
    units: Mapped[list[str] | None] = mapped_column(JSON, nullable=True)
    trace: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True, deferred=True)


class ParamSetRow(Base):
    """A named set of controller parameters an operator saved for a rig (one name per rig)."""

    __tablename__ = "paramsets"
    __table_args__ = (UniqueConstraint("rig", "name"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    rig: Mapped[str] = mapped_column(String(64), index=True)
    name: Mapped[str] = mapped_column(String(64))
    controller: Mapped[str] = mapped_column(String(64), index=True, doc="Controller name in the catalog")
    params: Mapped[dict[str, Any]] = mapped_column(JSON, doc="Every parameter, validated, SI units")
    who: Mapped[str] = mapped_column(String(200))
    created: Mapped[datetime] = mapped_column(UTCDateTime, doc="When it was last saved, UTC")


class IdentificationRow(Base):
    """An identification on a live rig: its spec, its end, the recorded excitation and the estimates."""

    __tablename__ = "identifications"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    rig: Mapped[str] = mapped_column(String(64), index=True)
    who: Mapped[str] = mapped_column(ClippedString(200))
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16), index=True)
    message: Mapped[str | None] = mapped_column(Text, nullable=True, doc="Why it ended other than completed")
    created: Mapped[datetime] = mapped_column(UTCDateTime)
    finished: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    controller: Mapped[dict[str, Any]] = mapped_column(JSON, doc="The controller in the loop (name, params)")
    total_samples: Mapped[int] = mapped_column(BigInteger, doc="Samples of the whole excitation")
    result: Mapped[dict[str, Any] | None] = mapped_column(
        JSON, nullable=True, doc="The estimates, fit and margins (the identify contract's answer)"
    )
    start_sample: Mapped[int | None] = mapped_column(BigInteger, nullable=True)
    sample_rate: Mapped[float | None] = mapped_column(Float, nullable=True)
    samples: Mapped[int | None] = mapped_column(Integer, nullable=True)
    channels: Mapped[list[str] | None] = mapped_column(JSON, nullable=True)
    units: Mapped[list[str] | None] = mapped_column(JSON, nullable=True)
    trace: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True, deferred=True)


class RecordingRow(Base):
    """A long recording of a live rig at the full loop rate, streamed to Parquet part files in ``path``
    (:mod:`backend.records.recording`); the counts are updated with every part written."""

    __tablename__ = "recordings"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    rig: Mapped[str] = mapped_column(String(64), index=True)
    who: Mapped[str] = mapped_column(ClippedString(200))
    spec: Mapped[dict[str, Any]] = mapped_column(JSON, doc="The recording as asked (channels, limits)")
    status: Mapped[str] = mapped_column(String(16), index=True)
    message: Mapped[str | None] = mapped_column(Text, nullable=True, doc="Why it ended")
    created: Mapped[datetime] = mapped_column(UTCDateTime)
    finished: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    path: Mapped[str] = mapped_column(Text, doc="Folder of its Parquet part files")
    sample_rate: Mapped[float] = mapped_column(Float, doc="Hz")
    channels: Mapped[list[str]] = mapped_column(JSON)
    units: Mapped[list[str]] = mapped_column(JSON)
    metadata_: Mapped[dict[str, Any]] = mapped_column(
        "rig_metadata", JSON, doc="The rig's configuration, controller, plant (the files' stagelab.recording)"
    )
    start_sample: Mapped[int | None] = mapped_column(BigInteger, nullable=True, doc="First sample recorded")
    samples: Mapped[int] = mapped_column(BigInteger, default=0, doc="Samples in the parts written")
    parts: Mapped[int] = mapped_column(Integer, default=0)
    size_bytes: Mapped[int] = mapped_column(BigInteger, default=0, doc="Bytes of the parts written")
    gaps: Mapped[list[list[int]]] = mapped_column(
        JSON, default=list, doc="Sample ranges [first, stop) the recording lacks (samples the service lost)"
    )
    events: Mapped[list[dict[str, Any]]] = mapped_column(
        JSON, default=list, doc="Trips, arms, controller changes"
    )


class SweepRow(Base):
    """An offline sweep (``simulation.sweep``): its spec, its end and how many of its scenarios ran."""

    __tablename__ = "sweeps"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    who: Mapped[str] = mapped_column(ClippedString(200))
    spec: Mapped[dict[str, Any]] = mapped_column(JSON, doc="The sweep as validated")
    status: Mapped[str] = mapped_column(String(16), index=True)
    message: Mapped[str | None] = mapped_column(Text, nullable=True, doc="Why it ended other than completed")
    created: Mapped[datetime] = mapped_column(UTCDateTime)
    finished: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    total: Mapped[int] = mapped_column(BigInteger, doc="Scenarios of the whole sweep")
    done: Mapped[int] = mapped_column(BigInteger, default=0, doc="Scenarios whose rows are stored")


class SweepRowsRow(Base):
    """Consecutive rows of a sweep, from row ``first`` on (stored as they come, so a crash keeps them)."""

    __tablename__ = "sweep_rows"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    sweep_id: Mapped[int] = mapped_column(ForeignKey("sweeps.id", ondelete="CASCADE"), index=True)
    first: Mapped[int] = mapped_column(BigInteger, doc="Index of the first row in the sweep's order")
    rows: Mapped[list[dict[str, Any]]] = mapped_column(JSON, doc="The rows (simulation.sweep.Row)")
