"""Dependencies shared by the routes."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request, status

from backend.rigs.live import LiveRig
from backend.rigs.manager import RigManager
from backend.rigs.rig import CommandError
from backend.settings import Settings


def get_settings(request: Request) -> Settings:
    """The service's settings."""
    settings: Settings = request.app.state.settings
    return settings


def get_rigs(request: Request) -> RigManager:
    """The rig manager."""
    manager: RigManager = request.app.state.rigs
    return manager


def get_rig(rig_id: str, rigs: Annotated[RigManager, Depends(get_rigs)]) -> LiveRig:
    """The rig named in the path, or 404."""
    return rigs.get(rig_id)


SettingsDep = Annotated[Settings, Depends(get_settings)]
RigsDep = Annotated[RigManager, Depends(get_rigs)]
RigDep = Annotated[LiveRig, Depends(get_rig)]


RecordId = Annotated[int, Path(ge=1, le=2**63 - 1, description="Record id")]


def unprocessable(
    field: str, message: str, code: int = status.HTTP_422_UNPROCESSABLE_CONTENT, cause: str | None = None
) -> HTTPException:
    """A 422 (or ``code``) in FastAPI's own error shape, naming the dotted ``field`` of the body (list
    indices as ints); ``cause`` (a trip's) goes to the error's ``ctx``."""
    loc = ["body", *(int(part) if part.isdigit() else part for part in field.split("."))]
    error: dict[str, object] = {"loc": loc, "msg": message, "type": "value_error"}
    if cause is not None:
        error["ctx"] = {"cause": cause}
    return HTTPException(code, [error])


COMMAND_STATUS = {
    "invalid": status.HTTP_422_UNPROCESSABLE_CONTENT,
    "conflict": status.HTTP_409_CONFLICT,
    "unavailable": status.HTTP_503_SERVICE_UNAVAILABLE,
}
"""The HTTP status of each kind of :class:`CommandError`."""


def refused(e: CommandError) -> HTTPException:
    """A refused command as an HTTP error: 422, 409 or 503 by its kind, naming its field (and cause)."""
    return unprocessable(e.field, e.detail, COMMAND_STATUS[e.kind], e.cause)
