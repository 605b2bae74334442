"""Stored capture routes: every step any rig announced (a full-rate window around it), its metadata and
metrics, and its samples as CSV, .mat or Parquet. SI units: positions in m, sample rates in Hz."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, Query, Response
from pydantic import BaseModel, Field

from backend.api.deps import RecordId, StoreDep, not_found
from backend.api.downloads import CSV, MAT, PARQUET, download, stored
from backend.auth import Reader
from backend.records.export import trace_csv, trace_mat, trace_parquet
from backend.records.models import CaptureRow
from simulation.metrics import Metrics

router = APIRouter(prefix="/api", tags=["records"])


class CaptureOut(BaseModel):
    """A stored capture (a full-rate window around a step), without its samples."""

    id: int
    rig: str
    rig_capture: int = Field(description="The rig's own capture id (restarts with the service)")
    trigger_sample: int = Field(description="Sample index of the step (t = 0)")
    start_sample: int = Field(description="Sample index of the first stored sample")
    sample_rate: float = Field(description="Hz")
    samples: int
    channels: list[str]
    units: list[str] = Field(description="Unit of each channel")
    setpoint: float = Field(description="m")
    initial: float = Field(description="Set point before the step, m")
    metrics: Metrics
    controller: dict[str, Any]
    wall_time: datetime
    source: str = Field(description="step (a set point or manual trigger) or trigger (a channel trigger)")
    trigger_config: dict[str, Any] | None = Field(
        description="The channel trigger that fired it (null: a step)"
    )
    links: dict[str, str]


def capture_out(row: CaptureRow) -> CaptureOut:
    """The stored capture ``row`` as the routes answer it, with its links."""
    return CaptureOut.model_validate(
        {
            "id": row.id,
            "rig": row.rig,
            "rig_capture": row.rig_capture,
            "trigger_sample": row.trigger_sample,
            "start_sample": row.start_sample,
            "sample_rate": row.sample_rate,
            "samples": row.samples,
            "channels": row.channels,
            "units": row.units,
            "setpoint": row.setpoint,
            "initial": row.initial,
            "metrics": row.metrics,
            "controller": row.controller,
            "wall_time": row.wall_time,
            "source": row.source,
            "trigger_config": row.trigger_config,
            "links": {
                "self": f"/api/captures/{row.id}",
                "csv": f"/api/captures/{row.id}/data.csv",
                "mat": f"/api/captures/{row.id}/data.mat",
                "parquet": f"/api/captures/{row.id}/data.parquet",
            },
        }
    )


@router.get("/captures")
def list_captures(
    store: StoreDep, who: Reader, rig: str | None = None, limit: Annotated[int, Query(ge=1, le=1000)] = 100
) -> list[CaptureOut]:
    """Stored captures (every step any rig announced), newest first, without samples."""
    return [capture_out(row) for row in store.captures(rig, limit)]


@router.get("/captures/{capture_id}")
def get_stored_capture(capture_id: RecordId, store: StoreDep, who: Reader) -> CaptureOut:
    """One stored capture's metadata and metrics."""
    row = store.capture(capture_id)
    if row is None:
        raise not_found(f"no stored capture {capture_id}")
    return capture_out(row)


@router.get(
    "/captures/{capture_id}/data.csv", response_class=Response, responses={200: {"content": {CSV: {}}}}
)
def capture_csv(capture_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """A stored capture's samples as CSV."""
    trace = stored(store.capture_trace(capture_id), f"no stored capture {capture_id}")
    return download(trace_csv(trace), CSV, f"capture-{capture_id}.csv")


@router.get(
    "/captures/{capture_id}/data.mat", response_class=Response, responses={200: {"content": {MAT: {}}}}
)
def capture_mat(capture_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """A stored capture's samples as a MATLAB .mat file."""
    trace = stored(store.capture_trace(capture_id), f"no stored capture {capture_id}")
    return download(trace_mat(trace), MAT, f"capture-{capture_id}.mat")


@router.get(
    "/captures/{capture_id}/data.parquet",
    response_class=Response,
    responses={200: {"content": {PARQUET: {}}}},
)
def capture_parquet(capture_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """A stored capture's samples as Parquet (units in the fields' metadata, the capture's metadata in
    ``stagelab.trace``)."""
    trace = stored(store.capture_trace(capture_id), f"no stored capture {capture_id}")
    return download(trace_parquet(trace), PARQUET, f"capture-{capture_id}.parquet")
