"""The FastAPI application: ``create_app(settings)`` wires rigs, streams, records and routes."""

from __future__ import annotations

from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request, Response, status
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from backend import stream
from backend.api import estop, experiments, offline, paramsets, rigs, scene, session, shapers
from backend.auth import load_token
from backend.experiments import ExperimentManager
from backend.outbox import ExposeTransport
from backend.ratelimit import RateLimiter
from backend.records import Recorder, Store
from backend.rigs.config import load_rigs
from backend.rigs.manager import RigManager
from backend.scene import StageScene
from backend.settings import Settings

VERSION = "0.1.0"
PANEL = Path(__file__).resolve().parent.parent / "frontend" / "dist"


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
            lab.stop()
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
    app.state.scene = stage_scene
    app.state.stream = stream.StreamHub(manager, settings)

    @app.middleware("http")
    async def cap_request_size(
        request: Request, call_next: Callable[[Request], Awaitable[Response]]
    ) -> Response:
        length = request.headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > settings.max_request_bytes):
            return JSONResponse(
                {"detail": f"request body larger than {settings.max_request_bytes} bytes"},
                status_code=status.HTTP_413_CONTENT_TOO_LARGE,
            )
        return await call_next(request)

    app.add_middleware(ExposeTransport)  # outermost: it must see the server's own send

    @app.get("/api/health", tags=["service"])
    def health() -> dict[str, Any]:
        """Liveness: the service and its rigs' loops. A rig is ``ready`` while its loop runs paced and
        answers; ``answering`` is false while the watchdog finds it silent; ``trip_cause`` names a latched
        trip (``loop_stalled``, ``process_exit``, ``estop``, ...); ``restarts`` counts its loop process's
        restarts. The service is ``ready`` when every rig is."""
        rigs = {
            r.id: {
                "running": r.running,
                "ready": r.running and r.answering and r.ready.is_set(),
                "answering": r.answering,
                "tripped": r.trip is not None,
                "trip_cause": r.trip.get("cause") if r.trip is not None else None,
                "restarts": r.restarts,
            }
            for r in manager.rigs.values()
        }
        ready = all(r["ready"] for r in rigs.values())
        return {"status": "ok", "ready": ready, "version": VERSION, "rigs": rigs}

    app.include_router(session.router)
    app.include_router(rigs.router)
    app.include_router(estop.router)
    app.include_router(offline.router)
    app.include_router(shapers.router)
    app.include_router(experiments.router)
    app.include_router(paramsets.router)
    app.include_router(stream.router)
    app.include_router(scene.router)
    if PANEL.is_dir():  # the built front panel (make run builds it), served at /
        app.mount("/", StaticFiles(directory=PANEL, html=True), name="panel")
    return app
