"""Records routes: experiments on live rigs, their runs and summary tables, stored captures, the audit log.

Units are SI throughout: positions and errors in m, times in s, overshoot in % of the step, sample rates
in Hz. CSV exports have a header row with units (``t [s],position [m],...``); .mat exports are MATLAB 5
files (``scipy.io.loadmat``) with ``t``, one variable per channel, ``sample_rate``, ``units``, ``metadata``.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Query, Response, status
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field

from backend.api.deps import JobCreated, RecordId, RigDep, StoreDep, app_state, refused
from backend.auth import Operator, Reader
from backend.experiments import (
    ExperimentConflictError,
    ExperimentManager,
    ExperimentSpec,
    plan,
    summary_table,
)
from backend.records.export import experiment_zip, table_csv, trace_csv, trace_mat, trace_parquet
from backend.records.models import AuditRow, CaptureRow, ExperimentRow, RunRow
from backend.records.store import Store, Trace
from backend.rigs.rig import CommandError
from simulation.metrics import Metrics

router = APIRouter(prefix="/api", tags=["records"])

CSV = "text/csv; charset=utf-8"
MAT = "application/x-matlab-data"
ZIP = "application/zip"
PARQUET = "application/vnd.apache.parquet"


ExperimentsDep = Annotated[ExperimentManager, Depends(app_state("experiments", ExperimentManager))]


# ---- response models -------------------------------------------------------------------------------


class AuditOut(BaseModel):
    """One accepted rig command."""

    id: int
    rig: str
    who: str = Field(
        description="Who sent it (operator@host, with the experiment for an experiment's commands)"
    )
    command: str = Field(
        description="setpoint, controller, parameters, arm, disarm, estop, trigger, fault, ..."
    )
    old: Any = Field(description="Value before the command (m for set points)")
    new: Any = Field(description="Value after the command")
    sample: int = Field(description="Rig sample index at which it took effect")
    rig_time: float = Field(description="Rig time of that sample, s")
    wall_time: datetime = Field(description="UTC time it was published")
    forced: bool = Field(description="Sent with force: a refusal (unstable at the rig's rate) overridden")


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


class SummaryOut(BaseModel):
    """Means and population standard deviations (7.4) of one controller's runs at one set point, as in
    Tables 7.2-7.7."""

    setpoint: float = Field(description="m")
    controller: str = Field(description="The controller's label")
    n: int = Field(description="Completed runs")
    overshoot_mean: float = Field(description="%")
    overshoot_std: float = Field(description="%")
    settling_time_mean: float | None = Field(description="s (None if a run never settled)")
    settling_time_std: float | None = Field(description="s")
    steady_state_error_mean: float = Field(description="m")
    steady_state_error_std: float = Field(description="m")
    rmse_mean: float = Field(description="m")
    rmse_std: float = Field(description="m")


class CurrentRun(BaseModel):
    """The run in progress."""

    run_id: int
    index: int
    controller: str = Field(description="The label of the controller it runs")
    setpoint: float = Field(description="m")
    repeat: int
    phase: str = Field(
        description="moving to the initial position, settling at the initial position, stepping, "
        "settling at the set point, waiting for the capture, writing"
    )


class Progress(BaseModel):
    """How far an experiment got."""

    fraction: float = Field(description="Completed runs / total runs, 0..1")
    completed_runs: int
    total_runs: int
    current: CurrentRun | None = None
    cancelling: bool = False


class ExperimentOut(BaseModel):
    """An experiment's state."""

    id: int
    rig: str
    who: str
    status: str = Field(description="running, completed, cancelled, failed or interrupted")
    message: str | None = Field(description="Why it ended other than completed")
    spec: dict[str, Any] = Field(description="The spec, with the initial position resolved (m)")
    created: datetime
    finished: datetime | None
    progress: Progress
    links: dict[str, str]


class ExperimentDetail(ExperimentOut):
    """An experiment with its runs and summary table."""

    runs: list[RunOut]
    table: list[SummaryOut]


# ---- conversions -----------------------------------------------------------------------------------


def _experiment_links(experiment_id: int) -> dict[str, str]:
    base = f"/api/experiments/{experiment_id}"
    return {
        "self": base,
        "cancel": f"{base}/cancel",
        "table_csv": f"{base}/table.csv",
        "data_zip": f"{base}/data.zip",
    }


def _experiment(row: ExperimentRow, lab: ExperimentManager) -> dict[str, Any]:
    runner = lab.runner(row.id)
    if runner is not None:
        progress = runner.progress()
    else:
        progress = {
            "fraction": row.progress,
            "completed_runs": row.completed_runs,
            "total_runs": row.total_runs,
        }
    return {
        "id": row.id,
        "rig": row.rig,
        "who": row.who,
        "status": row.status,
        "message": row.message,
        "spec": row.spec,
        "created": row.created,
        "finished": row.finished,
        "progress": progress,
        "links": _experiment_links(row.id),
    }


def _run(row: RunRow) -> dict[str, Any]:
    links = {"self": f"/api/runs/{row.id}", "experiment": f"/api/experiments/{row.experiment_id}"}
    if row.status == "completed":
        links |= {"csv": f"/api/runs/{row.id}/data.csv", "mat": f"/api/runs/{row.id}/data.mat"}
    return {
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


def _capture(row: CaptureRow) -> dict[str, Any]:
    return {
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


def _audit(row: AuditRow) -> dict[str, Any]:
    return {
        "id": row.id,
        "rig": row.rig,
        "who": row.who,
        "command": row.command,
        "old": row.old_value,
        "new": row.new_value,
        "sample": row.sample,
        "rig_time": row.rig_time,
        "wall_time": row.wall_time,
        "forced": row.forced,
    }


def not_found(what: str) -> HTTPException:
    return HTTPException(status.HTTP_404_NOT_FOUND, what)


def download(content: str | bytes, media_type: str, filename: str) -> Response:
    return Response(
        content, media_type=media_type, headers={"Content-Disposition": f'attachment; filename="{filename}"'}
    )


def _trace(trace: Trace | None, what: str) -> Trace:
    if trace is None:
        raise not_found(what)
    return trace


def _run_trace(store: Store, run_id: int) -> Trace:
    row = store.run(run_id)
    if row is None:
        raise not_found(f"no run {run_id}")
    return _trace(store.run_trace(run_id), f"run {run_id} holds no samples (status {row.status})")


# ---- experiments -----------------------------------------------------------------------------------


@router.post("/rigs/{rig_id}/experiments", status_code=status.HTTP_202_ACCEPTED, tags=["experiments"])
async def start_experiment(
    rig: RigDep, spec: ExperimentSpec, lab: ExperimentsDep, response: Response, who: Operator
) -> JobCreated:
    """Start a step-response experiment on a live rig (runs in the background, in rig time).

    The rig is switched to ``controller`` and armed; then for each set point (m) and repeat: move to
    ``initial_position`` (m), wait ``settle_time`` (s), step, wait ``settle_time`` and for the step's capture,
    store the run. 422 names the refused field (``setpoints.1`` outside the travel, ``controller.params.k``,
    ...), 409 naming ``experiment`` if the rig already runs one or ``trip`` if it is tripped, 503 naming
    ``rig`` if its loop is not running.
    """
    try:
        experiment_id = await run_in_threadpool(lab.start, rig, spec, who)
    except CommandError as e:
        raise refused(e) from None
    response.headers["Location"] = f"/api/experiments/{experiment_id}"
    return JobCreated(id=experiment_id, status="running", links=_experiment_links(experiment_id))


@router.get("/experiments", tags=["experiments"])
def list_experiments(
    store: StoreDep,
    lab: ExperimentsDep,
    who: Reader,
    rig: str | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> list[ExperimentOut]:
    """The latest experiments, newest first, with their progress (optionally of one rig)."""
    return [ExperimentOut.model_validate(_experiment(row, lab)) for row in store.experiments(rig, limit)]


@router.get("/experiments/{experiment_id}", tags=["experiments"])
def get_experiment(
    experiment_id: RecordId, store: StoreDep, lab: ExperimentsDep, who: Reader
) -> ExperimentDetail:
    """Status, progress (fraction, current run and phase), each run with its metrics and the summary table."""
    row = store.experiment(experiment_id)
    if row is None:
        raise not_found(f"no experiment {experiment_id}")
    return _detail(row, store.runs(experiment_id), lab)


def _detail(row: ExperimentRow, runs: list[RunRow], lab: ExperimentManager) -> ExperimentDetail:
    table = summary_table(runs, ExperimentSpec.model_validate(row.spec))
    return ExperimentDetail.model_validate(
        {**_experiment(row, lab), "runs": [_run(r) for r in runs], "table": table}
    )


@router.post(
    "/experiments/{experiment_id}/cancel", status_code=status.HTTP_202_ACCEPTED, tags=["experiments"]
)
def cancel_experiment(
    experiment_id: RecordId, store: StoreDep, lab: ExperimentsDep, who: Operator
) -> ExperimentOut:
    """Stop at the next motion (a run whose step was commanded completes first); status then 'cancelled'."""
    row = store.experiment(experiment_id)
    if row is None:
        raise not_found(f"no experiment {experiment_id}")
    try:
        lab.cancel(experiment_id, who)
    except ExperimentConflictError:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"experiment {experiment_id} is {row.status}, not running"
        ) from None
    return ExperimentOut.model_validate(_experiment(row, lab))


@router.get(
    "/experiments/{experiment_id}/table.csv",
    tags=["experiments"],
    response_class=Response,
    responses={200: {"content": {CSV: {}}}},
)
def experiment_table_csv(experiment_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """The summary table as CSV: a row per controller and set point, means and population std deviations,
    with units."""
    row = store.experiment(experiment_id)
    if row is None:
        raise not_found(f"no experiment {experiment_id}")
    table = summary_table(store.runs(experiment_id), ExperimentSpec.model_validate(row.spec))
    return download(table_csv(table), CSV, f"experiment-{experiment_id}-table.csv")


@router.get(
    "/experiments/{experiment_id}/data.zip",
    tags=["experiments"],
    response_class=Response,
    responses={200: {"content": {ZIP: {}}}},
)
def experiment_data(experiment_id: RecordId, store: StoreDep, lab: ExperimentsDep, who: Reader) -> Response:
    """The whole experiment in one zip: ``experiment.json`` (what ``GET /api/experiments/{id}`` answers:
    spec, status, every run's metadata and metrics, the table), ``table.csv`` and each completed run's
    samples as ``runs/<index>-<controller>.csv`` and ``.mat``."""
    row = store.experiment(experiment_id)
    if row is None:
        raise not_found(f"no experiment {experiment_id}")
    runs = store.runs(experiment_id)
    spec = ExperimentSpec.model_validate(row.spec)
    labels = {p.index: spec.labels[p.group] for p in plan(spec)}
    traces = [
        (f"{r.index:03d}-{labels[r.index]}", _run_trace(store, r.id)) for r in runs if r.status == "completed"
    ]
    detail = _detail(row, runs, lab)
    content = experiment_zip(
        detail.model_dump(mode="json"), table_csv([t.model_dump() for t in detail.table]), traces
    )
    return download(content, ZIP, f"experiment-{experiment_id}.zip")


# ---- runs ------------------------------------------------------------------------------------------


@router.get("/runs/{run_id}", tags=["experiments"])
def get_run(run_id: RecordId, store: StoreDep, who: Reader) -> RunOut:
    """A run's metadata and metrics (samples: ``data.csv`` or ``data.mat``)."""
    row = store.run(run_id)
    if row is None:
        raise not_found(f"no run {run_id}")
    return RunOut.model_validate(_run(row))


@router.get(
    "/runs/{run_id}/data.csv",
    tags=["experiments"],
    response_class=Response,
    responses={200: {"content": {CSV: {}}}},
)
def run_csv(run_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """A completed run's samples as CSV (``t [s]`` from the step, then every channel with its unit)."""
    return download(trace_csv(_run_trace(store, run_id)), CSV, f"run-{run_id}.csv")


@router.get(
    "/runs/{run_id}/data.mat",
    tags=["experiments"],
    response_class=Response,
    responses={200: {"content": {MAT: {}}}},
)
def run_mat(run_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """A completed run's samples as a MATLAB .mat file."""
    return download(trace_mat(_run_trace(store, run_id)), MAT, f"run-{run_id}.mat")


# ---- captures --------------------------------------------------------------------------------------


@router.get("/captures", tags=["records"])
def list_captures(
    store: StoreDep, who: Reader, rig: str | None = None, limit: Annotated[int, Query(ge=1, le=1000)] = 100
) -> list[CaptureOut]:
    """Stored captures (every step any rig announced), newest first, without samples."""
    return [CaptureOut.model_validate(_capture(row)) for row in store.captures(rig, limit)]


@router.get("/captures/{capture_id}", tags=["records"])
def get_stored_capture(capture_id: RecordId, store: StoreDep, who: Reader) -> CaptureOut:
    """One stored capture's metadata and metrics."""
    row = store.capture(capture_id)
    if row is None:
        raise not_found(f"no stored capture {capture_id}")
    return CaptureOut.model_validate(_capture(row))


@router.get(
    "/captures/{capture_id}/data.csv",
    tags=["records"],
    response_class=Response,
    responses={200: {"content": {CSV: {}}}},
)
def capture_csv(capture_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """A stored capture's samples as CSV."""
    trace = _trace(store.capture_trace(capture_id), f"no stored capture {capture_id}")
    return download(trace_csv(trace), CSV, f"capture-{capture_id}.csv")


@router.get(
    "/captures/{capture_id}/data.mat",
    tags=["records"],
    response_class=Response,
    responses={200: {"content": {MAT: {}}}},
)
def capture_mat(capture_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """A stored capture's samples as a MATLAB .mat file."""
    trace = _trace(store.capture_trace(capture_id), f"no stored capture {capture_id}")
    return download(trace_mat(trace), MAT, f"capture-{capture_id}.mat")


@router.get(
    "/captures/{capture_id}/data.parquet",
    tags=["records"],
    response_class=Response,
    responses={200: {"content": {PARQUET: {}}}},
)
def capture_parquet(capture_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """A stored capture's samples as Parquet (units in the fields' metadata, the capture's metadata in
    ``stagelab.trace``)."""
    trace = _trace(store.capture_trace(capture_id), f"no stored capture {capture_id}")
    return download(trace_parquet(trace), PARQUET, f"capture-{capture_id}.parquet")


# ---- audit -----------------------------------------------------------------------------------------


@router.get("/audit", tags=["records"])
def audit_log(
    store: StoreDep,
    who: Reader,
    rig: str | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    before: Annotated[
        int | None, Query(ge=1, le=2**63 - 1, description="Only entries with a smaller id (paging)")
    ] = None,
) -> list[AuditOut]:
    """The audit log, newest first: each accepted command with who, old/new values, sample and UTC time."""
    return [AuditOut.model_validate(_audit(row)) for row in store.audit(rig, limit, before)]
