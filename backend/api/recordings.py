"""Recording routes: start a long recording of a live rig at the full loop rate, follow it, stop it, and
download it (Parquet as written, CSV and MATLAB .mat converted). docs/recorder.md; SI units."""

from __future__ import annotations

import tempfile
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Query, Response, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, StreamingResponse
from pydantic import BaseModel, Field
from starlette.background import BackgroundTask

from backend.api.deps import RecordId, RigDep, StoreDep, app_state, not_found, refused
from backend.api.downloads import CSV, MAT, PARQUET, download
from backend.auth import Operator, Reader
from backend.records.export import trace_mat
from backend.records.models import RecordingRow
from backend.records.recording import (
    MAT_SAMPLES,
    RecordingManager,
    RecordingSpec,
    merge_parquet,
    part_files,
    recording_csv_lines,
    recording_summary,
    recording_trace,
)
from backend.rigs.commands import CommandError

router = APIRouter(prefix="/api", tags=["recordings"])


RecordingsDep = Annotated[RecordingManager, Depends(app_state("recordings", RecordingManager))]


class RecordingOut(BaseModel):
    """A recording: its state, what it holds, and the rig's configuration it was made with."""

    id: int
    rig: str
    who: str
    status: str = Field(description="running, completed, failed or interrupted")
    message: str | None = Field(description="Why it ended: stopped by, max_duration, max_bytes, ...")
    created: datetime
    finished: datetime | None
    sample_rate: float = Field(description="Hz")
    channels: list[str]
    units: list[str] = Field(description="Unit of each channel")
    start_sample: int | None = Field(description="Rig sample index of the first sample recorded")
    samples: int = Field(description="Samples in the complete parts")
    duration: float = Field(description="samples / sample_rate, s")
    parts: int = Field(description="Complete Parquet parts")
    size_bytes: int = Field(description="Bytes of the parts")
    gaps: list[tuple[int, int]] = Field(description="Sample ranges [first, stop) the service lost")
    lost_samples: int = Field(description="Samples in the gaps")
    events: list[dict[str, Any]] = Field(description="Trips, arms, controller changes, with their sample")
    metadata: dict[str, Any] = Field(description="stagelab.recording of the files (docs/recorder.md)")
    spec: dict[str, Any] = Field(description="The recording as asked")
    links: dict[str, str]


def _out(manager: RecordingManager, row: RecordingRow) -> RecordingOut:
    return RecordingOut.model_validate(recording_summary(row, manager.active.get(row.id)))


def _row(store: StoreDep, recording_id: int) -> RecordingRow:
    row = store.recording(recording_id)
    if row is None:
        raise not_found(f"no recording {recording_id}")
    return row


@router.post("/rigs/{rig_id}/recordings")
async def start_recording(
    rig: RigDep, body: RecordingSpec, who: Operator, recordings: RecordingsDep
) -> RecordingOut:
    """Record the chosen channels (default: all) of every sample from the next block on, to Parquet
    parts of ``part_duration`` s, until stopped, ``max_duration`` s or ``max_bytes``. 422 names
    ``channels.<i>`` for a channel the rig lacks; 409 names ``recording`` while one runs on the rig.
    Audited (``record``); a trip does not end it."""
    try:
        row = await run_in_threadpool(recordings.start, rig, body, who)
    except CommandError as e:
        raise refused(e) from None
    return _out(recordings, row)


@router.post("/recordings/{recording_id}/stop")
async def stop_recording(
    recording_id: RecordId, who: Operator, recordings: RecordingsDep, store: StoreDep
) -> RecordingOut:
    """End a recording under way: its last part is written before the answer. 409 names ``recording``
    when it is not under way. Audited (``record_stop``)."""
    _row(store, recording_id)
    try:
        await run_in_threadpool(recordings.stop, recording_id, who)
    except CommandError as e:
        raise refused(e) from None
    return _out(recordings, _row(store, recording_id))


@router.get("/recordings")
def list_recordings(
    store: StoreDep,
    recordings: RecordingsDep,
    who: Reader,
    rig: str | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> list[RecordingOut]:
    """The latest recordings, newest first."""
    return [_out(recordings, row) for row in store.recordings(rig, limit)]


@router.get("/recordings/{recording_id}")
def get_recording(
    recording_id: RecordId, store: StoreDep, recordings: RecordingsDep, who: Reader
) -> RecordingOut:
    """One recording (the live counts of one under way)."""
    return _out(recordings, _row(store, recording_id))


def _with_parts(store: StoreDep, recording_id: int) -> RecordingRow:
    row = _row(store, recording_id)
    if not part_files(Path(row.path)):
        raise not_found(f"recording {recording_id} holds no complete part yet")
    return row


@router.get(
    "/recordings/{recording_id}/data.parquet",
    response_class=FileResponse,
    responses={200: {"content": {PARQUET: {}}}},
)
def recording_parquet(recording_id: RecordId, store: StoreDep, who: Reader) -> FileResponse:
    """The recording as one Parquet file (a row group per part; of one under way, its complete parts):
    ``sample``, ``t`` [s] and its channels, units in the fields' metadata, ``stagelab.recording`` and
    ``stagelab.status`` (status, samples, gaps, events) in the key-value metadata."""
    row = _with_parts(store, recording_id)
    handle, name = tempfile.mkstemp(suffix=".parquet")
    Path(name).chmod(0o600)
    with open(handle, "wb"):
        pass
    merge_parquet(row, Path(name))
    return FileResponse(
        name,
        media_type=PARQUET,
        filename=f"recording-{recording_id}.parquet",
        background=BackgroundTask(Path(name).unlink),
    )


@router.get(
    "/recordings/{recording_id}/data.csv", response_class=Response, responses={200: {"content": {CSV: {}}}}
)
def recording_csv(recording_id: RecordId, store: StoreDep, who: Reader) -> StreamingResponse:
    """The recording as CSV, streamed part after part: ``t [s]`` from its first sample, ``sample`` (the
    rig's index), each channel with its unit."""
    row = _with_parts(store, recording_id)
    disposition = {"Content-Disposition": f'attachment; filename="recording-{recording_id}.csv"'}
    return StreamingResponse(recording_csv_lines(row), media_type=CSV, headers=disposition)


@router.get(
    "/recordings/{recording_id}/data.mat", response_class=Response, responses={200: {"content": {MAT: {}}}}
)
def recording_mat(recording_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """The recording as a MATLAB .mat file (``t``, ``sample``, one variable per channel, ``units``,
    ``metadata`` with the rig's configuration, gaps and events); 413 beyond :data:`MAT_SAMPLES` samples
    (built in memory: take the Parquet, ``parquetread`` in MATLAB, or the CSV)."""
    row = _with_parts(store, recording_id)
    if row.samples > MAT_SAMPLES:
        raise HTTPException(
            status.HTTP_413_CONTENT_TOO_LARGE,
            f"recording {recording_id} holds {row.samples} samples; a .mat export holds at most "
            f"{MAT_SAMPLES}: download data.parquet (MATLAB: parquetread) or data.csv",
        )
    trace = recording_trace(row)
    return download(trace_mat(trace), MAT, f"recording-{recording_id}.mat")
