"""One stop for everything: ``POST /api/estop`` e-stops every rig of the service at once."""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field

from backend.api.deps import RigsDep
from backend.auth import Operator
from backend.rigs.commands import CommandError
from backend.rigs.live import LiveRig

router = APIRouter(prefix="/api", tags=["rigs"])


class RigStop(BaseModel):
    """What became of one rig's e-stop."""

    status: str = Field(
        description="done (safe outputs from ``sample`` on, latched), pending (the loop has not answered: "
        "the rig reads tripped and takes the e-stop as soon as its loop runs) or refused (``field`` "
        "says why, e.g. its loop process is down: its outputs are not driven)"
    )
    sample: int | None = Field(None, description="Sample index at which the e-stop took effect")
    tripped: bool = Field(description="Whether the rig reads tripped now")
    command: int | None = Field(None, description="The command's id (its command_outcome event names it)")
    field: str | None = Field(None, description="What refused it")
    message: str | None = None


class EstopResult(BaseModel):
    """Every rig's e-stop."""

    stopped: bool = Field(description="True when every rig's loop carried the e-stop out")
    rigs: dict[str, RigStop]


def _stop(rig: LiveRig, who: str) -> RigStop:
    try:
        result = rig.estop(who)
    except CommandError as e:
        return RigStop(
            status=str(e.details.get("status", "refused")),
            tripped=rig.trip is not None,
            command=e.details.get("command"),
            field=e.field,
            message=e.detail,
        )
    return RigStop(status="done", sample=int(result["sample"]), tripped=rig.trip is not None)


@router.post("/estop")
async def estop_all(rigs: RigsDep, who: Operator) -> EstopResult:
    """E-stop every rig: each gets its e-stop at once (all are sent before any answer is awaited) and
    takes it at its next block, safe outputs latched until an explicit arm. A rig whose loop does not
    answer within 1 s is reported ``pending`` and reads tripped."""
    found: list[Any] = await asyncio.gather(
        *(run_in_threadpool(_stop, rig, who) for rig in rigs.rigs.values())
    )
    results = dict(zip(rigs.rigs, found, strict=True))
    return EstopResult(stopped=all(r.status == "done" for r in results.values()), rigs=results)
