"""The audit route: every accepted rig command, newest first, with who sent it, its old and new values,
the rig sample it took effect at and the UTC time (rig times in s, set points in m)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, Query
from pydantic import BaseModel, Field

from backend.api.deps import StoreDep
from backend.auth import Reader
from backend.records.models import AuditRow

router = APIRouter(prefix="/api", tags=["records"])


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


def audit_out(row: AuditRow) -> AuditOut:
    """The stored audit entry ``row`` as the route answers it."""
    return AuditOut(
        id=row.id,
        rig=row.rig,
        who=row.who,
        command=row.command,
        old=row.old_value,
        new=row.new_value,
        sample=row.sample,
        rig_time=row.rig_time,
        wall_time=row.wall_time,
        forced=row.forced,
    )


@router.get("/audit")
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
    return [audit_out(row) for row in store.audit(rig, limit, before)]
