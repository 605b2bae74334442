"""Identification routes: start one on a live rig, follow it, cancel it, read its estimates and export
what it recorded (CSV with units in the header, MATLAB .mat). SI units; frequencies in Hz."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Query, Response, status
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field

from backend.api.deps import JobCreated, RecordId, RigDep, RigsDep, StoreDep, app_state, not_found, refused
from backend.api.downloads import CSV, MAT, download
from backend.auth import Operator, Reader
from backend.identifications import IdentificationManager, prediction
from backend.records.export import trace_csv, trace_mat
from backend.records.models import IdentificationRow
from backend.records.store import Trace
from backend.rigs.commands import CommandError
from simulation.catalog import ControllerChoice
from simulation.identify.answer import IdentifyResult, Prediction
from simulation.identify.request import IdentificationSpec

router = APIRouter(prefix="/api", tags=["identification"])


IdentificationsDep = Annotated[
    IdentificationManager, Depends(app_state("identifications", IdentificationManager))
]


class IdentificationProgress(BaseModel):
    """How far the excitation got."""

    fraction: float = Field(description="Samples played / samples of the excitation, 0..1")
    played: int = Field(description="Samples played")
    total: int = Field(description="Samples of the excitation")
    phase: str = Field(description="starting, exciting, estimating or done")
    cancelling: bool = False


class IdentificationOut(BaseModel):
    """An identification: its state, and (once estimated) the identify contract's answer."""

    id: int
    rig: str
    who: str
    status: str = Field(description="running, completed, tripped, cancelled, failed or interrupted")
    message: str | None = Field(description="Why it ended other than completed")
    spec: dict[str, Any] = Field(description="The excitation, fit and points requested")
    controller: dict[str, Any] = Field(description="The controller in the loop (name, params)")
    created: datetime
    finished: datetime | None
    progress: IdentificationProgress
    result: IdentifyResult | None = Field(
        description="Frequencies (Hz), responses, coherence, fit and margins; None until estimated"
    )
    sample_rate: float | None = Field(None, description="Hz of the recording")
    samples: int | None = Field(None, description="Samples recorded")
    links: dict[str, str]


def _links(row_id: int, recorded: bool) -> dict[str, str]:
    base = f"/api/identifications/{row_id}"
    links = {"self": base, "cancel": f"{base}/cancel"}
    if recorded:
        links |= {"csv": f"{base}/data.csv", "mat": f"{base}/data.mat"}
    return links


def _out(row: IdentificationRow, jobs: IdentificationManager) -> IdentificationOut:
    job = jobs.job(row.id)
    if job is not None:
        progress = job.progress()
    else:
        played, total = row.samples or 0, row.total_samples
        progress = {"fraction": played / total, "played": played, "total": total, "phase": "done"}
    return IdentificationOut.model_validate(
        {
            "id": row.id,
            "rig": row.rig,
            "who": row.who,
            "status": row.status,
            "message": row.message,
            "spec": row.spec,
            "controller": row.controller,
            "created": row.created,
            "finished": row.finished,
            "progress": progress,
            "result": row.result,
            "sample_rate": row.sample_rate,
            "samples": row.samples,
            "links": _links(row.id, row.samples is not None),
        }
    )


@router.post("/rigs/{rig_id}/identifications", status_code=status.HTTP_202_ACCEPTED)
async def start_identification(
    rig: RigDep, spec: IdentificationSpec, jobs: IdentificationsDep, response: Response, who: Operator
) -> JobCreated:
    """Excite the armed rig about its set point, record it at the loop rate, then estimate the plant's,
    the closed loop's, the loop gain's and the sensitivity's frequency responses, fit the modal model
    and compute the margins (in the background; ``identification_progress`` events on the rig's
    stream). ``excitation.amplitude`` is in the unit of the injection point: m at the set point, the
    plant input's unit at the plant input. 422 names the field that cannot fit (the band above the
    Nyquist frequency, an amplitude beyond the travel, a clamp or a slew limit); 409 if the rig is
    disarmed, tripped or held by another job; 503 if its I/O cannot play an excitation."""
    try:
        job_id = await run_in_threadpool(jobs.start, rig, spec, who)
    except CommandError as e:
        raise refused(e) from None
    response.headers["Location"] = f"/api/identifications/{job_id}"
    return JobCreated(id=job_id, status="running", links=_links(job_id, False))


@router.get("/identifications")
def list_identifications(
    store: StoreDep,
    jobs: IdentificationsDep,
    who: Reader,
    rig: str | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> list[IdentificationOut]:
    """The latest identifications, newest first (optionally of one rig)."""
    return [_out(row, jobs) for row in store.identifications(rig, limit)]


@router.get("/identifications/{identification_id}")
def get_identification(
    identification_id: RecordId, store: StoreDep, jobs: IdentificationsDep, who: Reader
) -> IdentificationOut:
    """State, progress and (once estimated) the responses, coherence, fit and margins."""
    row = store.identification(identification_id)
    if row is None:
        raise not_found(f"no identification {identification_id}")
    return _out(row, jobs)


@router.post("/identifications/{identification_id}/cancel", status_code=status.HTTP_202_ACCEPTED)
def cancel_identification(
    identification_id: RecordId, store: StoreDep, jobs: IdentificationsDep, who: Operator
) -> IdentificationOut:
    """End the excitation now; what was measured is kept (and estimated if at least half of it ran)."""
    row = store.identification(identification_id)
    if row is None:
        raise not_found(f"no identification {identification_id}")
    job = jobs.job(identification_id)
    if job is None:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"identification {identification_id} is {row.status}, not running"
        )
    job.cancel(who)
    return _out(row, jobs)


class PredictRequest(BaseModel):
    """The candidate controller to predict with."""

    controller: ControllerChoice


@router.post("/identifications/{identification_id}/predict")
async def predict_loop(
    identification_id: RecordId, request: PredictRequest, store: StoreDep, rigs: RigsDep, who: Reader
) -> Prediction:
    """The loop a candidate controller would make with the measured plant (loop gain ``P C``,
    sensitivity, closed loop from the set point, margins) beside the loop the identification measured:
    check a design before applying it. A pure computation (no rig is touched), so readers may call
    it; 422 names a bad field (``controller.params.k_mp``) or ``identification``."""
    try:
        return await run_in_threadpool(prediction, store, rigs, identification_id, request.controller)
    except CommandError as e:
        raise refused(e) from None


def _recording(store: StoreDep, identification_id: int) -> Trace:
    trace = store.identification_trace(identification_id)
    if trace is None:
        raise not_found(f"identification {identification_id} holds no recording")
    return trace


@router.get(
    "/identifications/{identification_id}/data.csv",
    response_class=Response,
    responses={200: {"content": {CSV: {}}}},
)
def identification_csv(identification_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """The recorded excitation as CSV: ``t [s]`` from its first sample, excitation, set point, position
    and each plant input, with units."""
    trace = _recording(store, identification_id)
    return download(trace_csv(trace), CSV, f"identification-{identification_id}.csv")


@router.get(
    "/identifications/{identification_id}/data.mat",
    response_class=Response,
    responses={200: {"content": {MAT: {}}}},
)
def identification_mat(identification_id: RecordId, store: StoreDep, who: Reader) -> Response:
    """The recorded excitation as a MATLAB .mat file."""
    trace = _recording(store, identification_id)
    return download(trace_mat(trace), MAT, f"identification-{identification_id}.mat")
