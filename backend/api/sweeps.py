"""Sweep routes: start an offline sweep, follow it, cancel it, read and download its rows (JSON lines,
CSV, Parquet). Readers may run sweeps, as they may simulate: no rig is touched."""

from __future__ import annotations

import tempfile
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, HTTPException, Query, Response, status
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field

from backend.api.deps import JobCreated, RecordId, StoreDep, app_state, not_found, refused, unprocessable
from backend.api.downloads import CSV, PARQUET, download
from backend.auth import Reader
from backend.records.models import SweepRow
from backend.rigs.commands import CommandError
from backend.sweeps import SweepManager
from simulation.catalog import ScenarioError
from simulation.sweep import SweepSpec, write_table

router = APIRouter(prefix="/api", tags=["sweeps"])

JSONL = "application/jsonl"
TABLES = {"csv": CSV, "jsonl": JSONL, "parquet": PARQUET}


SweepsDep = Annotated[SweepManager, Depends(app_state("sweeps", SweepManager))]


class SweepProgress(BaseModel):
    """How far the sweep got."""

    done: int = Field(description="Scenarios computed")
    stored: int = Field(description="Scenarios whose rows are stored")
    total: int = Field(description="Scenarios of the sweep")
    fraction: float = Field(description="done / total, 0..1")


class SweepOut(BaseModel):
    """A sweep: its state and its spec."""

    id: int
    who: str
    status: str = Field(description="running, completed, cancelled, failed or interrupted")
    message: str | None = Field(description="Why it ended other than completed")
    spec: SweepSpec
    columns: list[str] = Field(description="The rows' columns: varied fields, stable, metrics, error")
    units: dict[str, str] = Field(
        description='SI unit of each varied field and metric ("1" dimensionless, "" for names and flags)'
    )
    created: datetime
    finished: datetime | None
    progress: SweepProgress
    links: dict[str, str]


class RowError(BaseModel):
    """Why a scenario did not run: the offending field (dotted path) and what is wrong with it."""

    field: str
    message: str


SweepTableRow = dict[str, float | int | str | bool | list[Any] | RowError | None]
"""One scenario's row: each varied field by its dotted name (a whole list-valued field as its list),
``stable``, each metric by name (SI units, null where undefined) and ``error`` (null, or a
:class:`RowError`)."""


def _links(sweep_id: int) -> dict[str, str]:
    base = f"/api/sweeps/{sweep_id}"
    return {
        "self": base,
        "cancel": f"{base}/cancel",
        "rows": f"{base}/rows",
        **{kind: f"{base}/data.{kind}" for kind in TABLES},
    }


def _out(row: SweepRow, sweeps: SweepManager) -> SweepOut:
    spec = SweepSpec.model_validate(row.spec)
    job = sweeps.job(row.id)
    done = job.computed if job is not None else row.done
    return SweepOut(
        id=row.id,
        who=row.who,
        status=row.status,
        message=row.message,
        spec=spec,
        columns=[*spec.paths, "stable", *spec.metrics, "error"],
        units=spec.units(),
        created=row.created,
        finished=row.finished,
        progress=SweepProgress(
            done=done, stored=row.done, total=row.total, fraction=done / row.total if row.total else 1.0
        ),
        links=_links(row.id),
    )


def _sweep(store: StoreDep, sweep_id: int) -> SweepRow:
    row = store.sweep(sweep_id)
    if row is None:
        raise not_found(f"no sweep {sweep_id}")
    return row


@router.post("/sweeps", status_code=status.HTTP_202_ACCEPTED)
async def start_sweep(
    sweeps: SweepsDep, response: Response, who: Reader, spec: Annotated[dict[str, Any], Body()]
) -> JobCreated:
    """Run a sweep (docs/sweeps.md: a base scenario, grid axes and random designs over any scenario
    field, the metrics to keep, the executor) in the background. 422 names a bad spec field
    (``grid.controller.params.k_mp``, ``base.duration``); 409 ``sweep`` while another sweep runs."""
    try:
        sweep_id = await run_in_threadpool(sweeps.start, spec, who)
    except ScenarioError as e:
        raise unprocessable(e.field, e.detail) from None
    except CommandError as e:
        raise refused(e) from None
    response.headers["Location"] = f"/api/sweeps/{sweep_id}"
    return JobCreated(id=sweep_id, status="running", links=_links(sweep_id))


@router.get("/sweeps")
def list_sweeps(
    store: StoreDep, sweeps: SweepsDep, who: Reader, limit: Annotated[int, Query(ge=1, le=1000)] = 100
) -> list[SweepOut]:
    """The latest sweeps, newest first."""
    return [_out(row, sweeps) for row in store.sweeps(limit)]


@router.get("/sweeps/{sweep_id}")
def get_sweep(sweep_id: RecordId, store: StoreDep, sweeps: SweepsDep, who: Reader) -> SweepOut:
    """State, progress and spec of a sweep."""
    return _out(_sweep(store, sweep_id), sweeps)


@router.post("/sweeps/{sweep_id}/cancel", status_code=status.HTTP_202_ACCEPTED)
def cancel_sweep(sweep_id: RecordId, store: StoreDep, sweeps: SweepsDep, who: Reader) -> SweepOut:
    """Stop the sweep after the chunks that are running; the rows computed so far are kept."""
    row = _sweep(store, sweep_id)
    job = sweeps.job(sweep_id)
    if job is None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"sweep {sweep_id} is {row.status}, not running")
    job.cancel()
    return _out(row, sweeps)


@router.get("/sweeps/{sweep_id}/rows")
def sweep_rows(
    sweep_id: RecordId,
    store: StoreDep,
    who: Reader,
    offset: Annotated[int, Query(ge=0)] = 0,
    limit: Annotated[int, Query(ge=1, le=100_000)] = 10_000,
) -> list[SweepTableRow]:
    """The stored rows in the sweep's order: each varied field by its dotted name, ``stable``, each
    metric by name (SI units, null where undefined) and ``error`` (null, or ``{"field", "message"}``)."""
    _sweep(store, sweep_id)
    return store.sweep_rows(sweep_id, offset, limit)


def _table(store: StoreDep, sweep_id: int, kind: str) -> Response:
    row = _sweep(store, sweep_id)
    spec = SweepSpec.model_validate(row.spec)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"sweep-{sweep_id}.{kind}"
        write_table(store.sweep_rows(sweep_id), spec.paths, spec.metrics, path)
        return download(path.read_bytes(), TABLES[kind], path.name)


@router.get(
    "/sweeps/{sweep_id}/data.{kind}",
    response_class=Response,
    responses={200: {"content": {media: {} for media in TABLES.values()}}},
)
async def sweep_table(sweep_id: RecordId, kind: str, store: StoreDep, who: Reader) -> Response:
    """The stored rows as a table: ``csv`` (the error flattened into ``error.field`` and
    ``error.message``), ``jsonl`` (one row a line) or ``parquet`` (the metrics as float64, the error a
    struct column)."""
    if kind not in TABLES:
        raise not_found(f"no table format {kind!r}; known: {', '.join(TABLES)}")
    return await run_in_threadpool(_table, store, sweep_id, kind)
