"""Experiment routes: start a step-response experiment on a live rig, follow and cancel it, and download
its summary table (CSV) and all its data (zip). Its runs are served by :mod:`backend.api.runs`.

Units are SI throughout: positions and errors in m, times in s, overshoot in % of the step.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Query, Response, status
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field

from backend.api.deps import JobCreated, RecordId, RigDep, StoreDep, app_state, not_found, refused
from backend.api.downloads import CSV, ZIP, download
from backend.api.runs import RunOut, run_out, run_trace
from backend.auth import Operator, Reader
from backend.experiments import (
    ExperimentConflictError,
    ExperimentManager,
    ExperimentSpec,
    plan,
    summary_table,
)
from backend.records.export import experiment_zip, table_csv
from backend.records.models import ExperimentRow, RunRow
from backend.rigs.rig import CommandError

router = APIRouter(prefix="/api", tags=["records", "experiments"])


ExperimentsDep = Annotated[ExperimentManager, Depends(app_state("experiments", ExperimentManager))]


# ---- response models -------------------------------------------------------------------------------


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


@router.post("/rigs/{rig_id}/experiments", status_code=status.HTTP_202_ACCEPTED)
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


@router.get("/experiments")
def list_experiments(
    store: StoreDep,
    lab: ExperimentsDep,
    who: Reader,
    rig: str | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> list[ExperimentOut]:
    """The latest experiments, newest first, with their progress (optionally of one rig)."""
    return [ExperimentOut.model_validate(_experiment(row, lab)) for row in store.experiments(rig, limit)]


@router.get("/experiments/{experiment_id}")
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
        {**_experiment(row, lab), "runs": [run_out(r) for r in runs], "table": table}
    )


@router.post("/experiments/{experiment_id}/cancel", status_code=status.HTTP_202_ACCEPTED)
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
        (f"{r.index:03d}-{labels[r.index]}", run_trace(store, r.id)) for r in runs if r.status == "completed"
    ]
    detail = _detail(row, runs, lab)
    content = experiment_zip(
        detail.model_dump(mode="json"), table_csv([t.model_dump() for t in detail.table]), traces
    )
    return download(content, ZIP, f"experiment-{experiment_id}.zip")
