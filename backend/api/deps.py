"""Dependencies shared by the routes."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, TypeVar

from fastapi import Depends, HTTPException, Path, status
from pydantic import BaseModel
from starlette.requests import HTTPConnection

from backend.records.store import Store
from backend.rigs.commands import CommandError
from backend.rigs.live import LiveRig
from backend.rigs.manager import RigManager, UnknownRigError
from backend.settings import Settings

T = TypeVar("T")


def app_state(name: str, kind: type[T]) -> Callable[[HTTPConnection], T]:
    """A dependency giving the service part the app built at its start as ``app.state.<name>`` (a
    ``kind``), to HTTP and WebSocket routes alike: the one place the routes read ``app.state``."""

    def part(connection: HTTPConnection) -> T:
        value: T = getattr(connection.app.state, name)
        return value

    part.__name__ = f"get_{name}"
    return part


SettingsDep = Annotated[Settings, Depends(app_state("settings", Settings))]
RigsDep = Annotated[RigManager, Depends(app_state("rigs", RigManager))]
StoreDep = Annotated[Store, Depends(app_state("store", Store))]


def not_found(what: str) -> HTTPException:
    """A 404 whose detail says ``what`` is missing (``no run 12``)."""
    return HTTPException(status.HTTP_404_NOT_FOUND, what)


def rig_named(rigs: RigManager, rig_id: str) -> LiveRig:
    """The rig ``rig_id``, or a 404 naming it."""
    try:
        return rigs.get(rig_id)
    except UnknownRigError as e:
        raise not_found(str(e)) from None


def get_rig(rig_id: str, rigs: RigsDep) -> LiveRig:
    """The rig named in the path, or 404."""
    return rig_named(rigs, rig_id)


RigDep = Annotated[LiveRig, Depends(get_rig)]


RecordId = Annotated[int, Path(ge=1, le=2**63 - 1, description="Record id")]


class JobCreated(BaseModel):
    """A started job (an experiment, identification or sweep): its id, its status and where to follow it."""

    id: int
    status: str
    links: dict[str, str]


def unprocessable(
    field: str,
    message: str,
    code: int = status.HTTP_422_UNPROCESSABLE_CONTENT,
    cause: str | None = None,
    details: dict[str, Any] | None = None,
) -> HTTPException:
    """A 422 (or ``code``) in FastAPI's own error shape, naming the dotted ``field`` of the body (list
    indices as ints); ``cause`` (a trip's) goes to the error's ``ctx``, ``details`` (an experiment's
    id, a command's id and status) into the error as they are."""
    loc = ["body", *(int(part) if part.isdigit() else part for part in field.split("."))]
    error: dict[str, object] = {"loc": loc, "msg": message, "type": "value_error", **(details or {})}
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
    return unprocessable(e.field, e.detail, COMMAND_STATUS[e.kind], e.cause, e.details)
