"""Every route that changes something needs the operator token: checked on the route table itself, so a
new unprotected route fails this test."""

from __future__ import annotations

from pathlib import Path

from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute

from backend.app import create_app
from backend.auth import operator
from backend.settings import Settings

PUBLIC_MUTATIONS = {"/api/login", "/api/logout"}
# POST only to carry a body: pure computations that change nothing, so readers may call them
PURE_COMPUTATIONS = {
    "/api/shapers/design",
    "/api/identifications/{identification_id}/predict",
    "/api/rigs/{rig_id}/model/preview",  # the redesign a measured model would give; nothing is applied
}
# offline jobs that touch no rig: readers may run sweeps, as they may simulate (one at a time, below the
# service's priority: backend/sweeps.py)
OFFLINE_JOBS = {"/api/sweeps", "/api/sweeps/{sweep_id}/cancel"}


def api_routes(routes: list[object]) -> list[APIRoute]:
    """Every APIRoute, also those of included routers."""
    found: list[APIRoute] = []
    for route in routes:
        if isinstance(route, APIRoute):
            found.append(route)
        elif hasattr(route, "original_router"):
            found += api_routes(route.original_router.routes)
    return found


def _calls(dependant: Dependant) -> set[object]:
    found = {dependant.call}
    for sub in dependant.dependencies:
        found |= _calls(sub)
    return found


def test_every_mutating_route_requires_the_operator(tmp_path: Path) -> None:
    app = create_app(Settings(data_dir=tmp_path, token="t0k3n"))
    mutating = [r for r in api_routes(app.routes) if r.methods & {"POST", "PUT", "PATCH", "DELETE"}]
    assert len(mutating) >= 12
    unprotected = [
        r.path
        for r in mutating
        if r.path not in PUBLIC_MUTATIONS | PURE_COMPUTATIONS | OFFLINE_JOBS
        and operator not in _calls(r.dependant)
    ]
    assert unprotected == []


def test_generated_token_is_stored_private_and_reused(tmp_path: Path) -> None:
    first = create_app(Settings(data_dir=tmp_path))
    token_file = tmp_path / "operator-token"
    assert token_file.stat().st_mode & 0o777 == 0o600
    assert create_app(Settings(data_dir=tmp_path)).state.token == first.state.token == token_file.read_text()
