"""The FastAPI application: ``create_app(settings)`` wires rigs, streams, records and routes."""

from __future__ import annotations

import json
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any, Literal

from fastapi import FastAPI, Request, status
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field

from backend import messages, stream
from backend.api import (
    audit,
    captures,
    design_model,
    estop,
    experiments,
    identifications,
    offline,
    paramsets,
    replays,
    rigs,
    runs,
    scene,
    session,
    shapers,
    spectra,
    sweeps,
)
from backend.api import recordings as recordings_api
from backend.auth import Throttle, load_token
from backend.experiments import ExperimentManager
from backend.guard import Gate
from backend.identifications import IdentificationManager
from backend.outbox import ExposeTransport
from backend.ratelimit import RateLimiter
from backend.records import Recorder, Store
from backend.records.recording import RecordingManager
from backend.rigs.config import load_rigs
from backend.rigs.manager import RigManager
from backend.rigs.schema import TripCause
from backend.scene import StageScene
from backend.settings import Settings
from backend.sweeps import SweepManager

VERSION = "0.1.0"
PANEL = Path(__file__).resolve().parent / "panel"
"""The built front panel (``npm run build`` writes it here; the wheel carries it)."""
ECHO_LIMIT = 200
"""Characters: the longest ``input`` (or ``ctx``) a 422 echoes back as JSON."""


class RigHealth(BaseModel):
    """One rig's liveness."""

    model_config = ConfigDict(extra="forbid")

    running: bool = Field(description="Its loop runs")
    ready: bool = Field(description="Its loop runs paced and answers")
    answering: bool = Field(description="False while the watchdog finds it silent")
    tripped: bool
    trip_cause: TripCause | None = Field(description="The latched trip's cause (null: none)")
    restarts: int = Field(description="Restarts of its loop process")


class Health(BaseModel):
    """The service's liveness."""

    model_config = ConfigDict(extra="forbid")

    status: Literal["ok"]
    ready: bool = Field(description="Every rig is ready")
    version: str
    rigs: dict[str, RigHealth]


def _echo(value: Any) -> Any:
    """``value`` as the JSON a 422 may echo, or None when it has none (not finite, too long, not JSON)."""
    try:
        text = json.dumps(jsonable_encoder(value), allow_nan=False)
    except (TypeError, ValueError):
        return None
    return json.loads(text) if len(text) <= ECHO_LIMIT else None


async def validation_error(request: Request, exc: Exception) -> JSONResponse:
    """FastAPI's 422 (``detail``: type, loc, msg, input, ctx), rendered whatever the input was: an input or
    context that is not finite JSON or longer than ECHO_LIMIT is left out, never echoed or a 500."""
    assert isinstance(exc, RequestValidationError)
    detail = []
    for error in exc.errors():
        plain = {k: error[k] for k in ("type", "loc", "msg") if k in error}
        for key in ("input", "ctx"):
            echo = _echo(error.get(key))
            if echo is not None:
                plain[key] = echo
        detail.append(plain)
    return JSONResponse({"detail": detail}, status_code=status.HTTP_422_UNPROCESSABLE_CONTENT)


def create_app(settings: Settings | None = None) -> FastAPI:
    """A new service instance; its rigs start with the app's lifespan and stop with it."""
    settings = settings or Settings()
    manager = RigManager(
        load_rigs(settings.config),
        settings.loop_priority,
        settings.loop_process,
        settings.loop_watchdog_blocks,
    )
    store = Store(settings.db_url)
    recorder = Recorder(store, manager.rigs.values())
    lab = ExperimentManager(store, manager)
    jobs = IdentificationManager(store)
    recordings = RecordingManager(store, manager.rigs, settings.data_dir / "recordings")
    sweep_jobs = SweepManager(store, settings.dask_scheduler)
    stage_scene = StageScene(manager.rigs.values(), settings.scene_port) if settings.scene else None

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store.recover()  # experiments and runs a killed process left 'running' become 'interrupted'
        recorder.start()  # subscribes before the loops start: no command or capture goes unrecorded
        manager.start()
        if stage_scene is not None:
            stage_scene.start()
        try:
            yield
        finally:
            recordings.stop_all()
            lab.stop()
            jobs.stop()
            sweep_jobs.stop()
            if stage_scene is not None:
                stage_scene.stop()
            manager.stop()
            recorder.stop()
            store.close()

    app = FastAPI(
        title="stagelab",
        version=VERSION,
        lifespan=lifespan,
        description="Live positioning rigs, the thesis's controllers, streams and records. SI units.",
    )
    app.state.settings = settings
    app.state.token = load_token(settings)
    app.state.anonymous_reads = RateLimiter(settings.anonymous_read_rate)
    app.state.rigs = manager
    app.state.store = store
    app.state.recorder = recorder
    app.state.experiments = lab
    app.state.identifications = jobs
    app.state.recordings = recordings
    app.state.sweeps = sweep_jobs
    app.state.scene = stage_scene
    app.state.stream = stream.StreamHub(manager, settings)

    app.state.throttle = Throttle(settings.auth_burst, settings.auth_refill)
    app.add_exception_handler(RequestValidationError, validation_error)
    app.add_middleware(Gate, settings=settings)  # Host, Origin, body size and depth: before any route
    app.add_middleware(ExposeTransport)  # outermost: it must see the server's own send

    @app.get("/api/health", tags=["service"])
    def health() -> Health:
        """Liveness: the service and its rigs' loops. A rig is ``ready`` while its loop runs paced and
        answers; ``answering`` is false while the watchdog finds it silent; ``trip_cause`` names a latched
        trip (``loop_stalled``, ``process_exit``, ``estop``, ...); ``restarts`` counts its loop process's
        restarts. The service is ``ready`` when every rig is."""
        rigs = {
            r.id: RigHealth(
                running=r.running,
                ready=r.running and r.answering and r.ready.is_set(),
                answering=r.answering,
                tripped=r.trip is not None,
                trip_cause=r.trip.get("cause") if r.trip is not None else None,
                restarts=r.restarts,
            )
            for r in manager.rigs.values()
        }
        return Health(status="ok", ready=all(r.ready for r in rigs.values()), version=VERSION, rigs=rigs)

    app.include_router(session.router)
    app.include_router(rigs.router)
    app.include_router(design_model.router)
    app.include_router(estop.router)
    app.include_router(offline.router)
    app.include_router(shapers.router)
    app.include_router(experiments.router)
    app.include_router(runs.router)
    app.include_router(captures.router)
    app.include_router(audit.router)
    app.include_router(identifications.router)
    app.include_router(recordings_api.router)
    app.include_router(sweeps.router)
    app.include_router(replays.router)
    app.include_router(spectra.router)
    app.include_router(paramsets.router)
    app.include_router(stream.router)
    app.include_router(scene.router)
    generate = app.openapi

    def openapi() -> dict[str, Any]:
        """FastAPI's schema, with the stream's messages among its components (no route answers them)."""
        if app.openapi_schema is None:
            schema = generate()
            for name, definition in messages.openapi_components().items():
                schema["components"]["schemas"].setdefault(name, definition)
        return app.openapi_schema or generate()

    app.openapi = openapi  # type: ignore[method-assign]
    if PANEL.is_dir():  # the built front panel (make run builds it), served at /
        app.mount("/", StaticFiles(directory=PANEL, html=True), name="panel")
    return app
