"""Dependencies shared by the routes."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request, status

from backend.rigs.commands import CommandError
from backend.rigs.live import LiveRig
from backend.rigs.manager import RigManager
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


def unprocessable(field: str, message: str) -> HTTPException:
    """A 422 in FastAPI's own error shape, naming the dotted ``field`` of the body (list indices as ints)."""
    return command_refused(CommandError(field, message))


def command_refused(e: CommandError) -> HTTPException:
    """A refused rig command as HTTP: 422 naming the field, or 409 when the rig's state refuses a valid
    request; the error carries the command's ``details`` (``experiment``; ``command`` and ``status``
    'cancelled' or 'pending' for a command the loop did not carry out)."""
    loc = ["body", *(int(part) if part.isdigit() else part for part in e.field.split("."))]
    code = status.HTTP_409_CONFLICT if e.conflict else status.HTTP_422_UNPROCESSABLE_CONTENT
    return HTTPException(code, [{"loc": loc, "msg": e.detail, "type": "value_error", **e.details}])
