"""Run routes: one run of an experiment (a step from the initial position to a set point), its metadata
and metrics, and its samples as CSV or .mat. SI units: positions in m, times in s, sample rates in Hz."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from fastapi import APIRouter, Response
from pydantic import BaseModel, Field

from backend.api.deps import RecordId, StoreDep, not_found
from backend.api.downloads import CSV, MAT, download, stored
from backend.auth import Reader
from backend.records.export import trace_csv, trace_mat
from backend.records.models import RunRow
from backend.records.store import Store, Trace
from simulation.metrics import Metrics

router = APIRouter(prefix="/api", tags=["records", "experiments"])


class RunOut(BaseModel):
    """One run of an experiment: a step from the initial position to a set point."""

    id: int
    experiment_id: int
    index: int = Field(description="Position in the experiment, from 0")
    setpoint: float = Field(description="m")
    repeat: int = Field(description="Repeat at this set point, from 0")
    initial_position: float = Field(description="Commanded start of the step, m")
    measured_initial: float | None = Field(None, description="Measured position at the step, m")
    status: str = Field(description="running, completed or interrupted")
    started: datetime
    finished: datetime | None
    metrics: Metrics | None = Field(None, description="Measured with the experiment's settling band")
    controller: dict[str, Any] | None
    rig_capture: int | None
    trigger_sample: int | None
    start_sample: int | None
    sample_rate: float | None = Field(None, description="Hz")
    samples: int | None
    channels: list[str] | None
    units: list[str] | None
    links: dict[str, str]


def run_out(row: RunRow) -> RunOut:
    """The stored run ``row`` as the routes answer it, with its links."""
    links = {"self": f"/api/runs/{row.id}", "experiment": f"/api/experiments/{row.experiment_id}"}
    if row.status == "completed":
        links |= {"csv": f"/api/runs/{row.id}/data.csv", "mat": f"/api/runs/{row.id}/data.mat"}
    return RunOut.model_validate(
        {
            "id": row.id,
            "experiment_id": row.experiment_id,
            "index": row.index,
            "setpoint": row.setpoint,
            "repeat": row.repeat,
            "initial_position": row.initial_position,
            "measured_initial": row.measured_initial,
            "status": row.status,
            "started": row.started,
            "finished": row.finished,
            "metrics": row.metrics,
            "controller": row.controller,
            "rig_capture": row.rig_capture,
            "trigger_sample": row.trigger_sample,
            "start_sample": row.start_sample,
            "sample_rate": row.sample_rate,
            "samples": row.samples,
            "channels": row.channels,
            "units": row.units,
            "links": links,
        }
    )


def run_trace(store: Store, run_id: int) -> Trace:
    """The samples of run ``run_id``, or a 404 (no such run, or one that holds none)."""
    row = store.run(run_id)
    if row is None:
        raise not_found(f"no run {run_id}")
    return stored(store.run_trace(run_id), f"run {run_id} holds no samples (status {row.status})")


@router.get("/runs/{run_id}")
def get_run(run_id: RecordId, store: StoreDep, who: Reader) -> RunOut:
    """A run's metadata and metrics (samples: ``data.csv`` or ``data.mat``)."""
    row = store.run(run_id)
    if row is None:
        raise not_found(f"no run {run_id}")
    return run_out(row)


@router.get("/runs/{run_id}/data.csv", response_class=Response, responses={200: {"content": {CSV: {}}}})
def run_csv(run_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """A completed run's samples as CSV (``t [s]`` from the step, then every channel with its unit)."""
    return download(trace_csv(run_trace(store, run_id)), CSV, f"run-{run_id}.csv")


@router.get("/runs/{run_id}/data.mat", response_class=Response, responses={200: {"content": {MAT: {}}}})
def run_mat(run_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """A completed run's samples as a MATLAB .mat file."""
    return download(trace_mat(run_trace(store, run_id)), MAT, f"run-{run_id}.mat")
