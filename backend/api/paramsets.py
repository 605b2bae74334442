"""Named parameter sets: controller parameters an operator saves per rig and loads later (through the
normal retune or switch), stored with the records; the list is the JSON export."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path, Query, status
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field, ValidationError

from backend.api.deps import RigDep, StoreDep, unprocessable
from backend.auth import Operator, Reader
from backend.records.models import ParamSetRow
from simulation.catalog import field_error
from simulation.controllers import CONTROLLERS
from simulation.params import Params, quantity

router = APIRouter(prefix="/api/rigs", tags=["paramsets"])

SetName = Annotated[
    str,
    Path(
        min_length=1,
        max_length=64,
        pattern=r"^[\w][\w .+-]*$",
        description="Name of the set: letters, digits, space, '_', '.', '+', '-'",
    ),
]


class ParamSetBody(Params):
    """A set to save: the controller it belongs to and its parameters (missing ones take their defaults)."""

    controller: str = quantity(..., "", "Controller name from the catalog of the rig's plant")
    params: dict[str, Any] = Field(default_factory=dict, description="Controller parameters, SI units")


class ParamSetOut(BaseModel):
    """A saved set, its parameters complete (validated, defaults filled in)."""

    rig: str
    name: str
    controller: str = Field(description="Controller name")
    params: dict[str, Any] = Field(description="Every parameter of the controller, SI units")
    who: str = Field(description="Who saved it")
    created: datetime = Field(description="When it was saved, UTC")


class ParamSetDeleted(BaseModel):
    """A forgotten set."""

    rig: str
    name: str
    deleted: bool


def _out(row: ParamSetRow) -> ParamSetOut:
    return ParamSetOut.model_validate(row, from_attributes=True)


def validated(rig: RigDep, body: ParamSetBody) -> dict[str, Any]:
    """``body.params`` checked against the controller's parameter model; 422 names the field."""
    catalog = CONTROLLERS[rig.plant.name]
    spec = catalog.get(body.controller)
    if spec is None:
        raise unprocessable(
            "controller", f"not a controller of {rig.plant.name}: {', '.join(sorted(catalog))}"
        )
    try:
        model = spec.params.model_validate(body.params)
    except ValidationError as e:
        error = field_error(e, "params.")
        raise unprocessable(error.field, error.detail) from None
    params: dict[str, Any] = model.model_dump(mode="json")
    return params


@router.get("/{rig_id}/paramsets")
async def list_paramsets(
    rig: RigDep,
    store: StoreDep,
    who: Reader,
    controller: Annotated[
        str | None, Query(max_length=64, description="Only the sets of this controller")
    ] = None,
) -> list[ParamSetOut]:
    """The rig's saved parameter sets by name (the JSON export of them)."""
    rows = await run_in_threadpool(store.paramsets, rig.id, controller)
    return [_out(r) for r in rows]


@router.get("/{rig_id}/paramsets/{name}")
async def get_paramset(rig: RigDep, name: SetName, store: StoreDep, who: Reader) -> ParamSetOut:
    """One saved set; 404 when there is none of that name."""
    row = await run_in_threadpool(store.paramset, rig.id, name)
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no parameter set {name!r} on {rig.id}")
    return _out(row)


@router.put("/{rig_id}/paramsets/{name}")
async def put_paramset(
    rig: RigDep, name: SetName, body: ParamSetBody, store: StoreDep, who: Operator
) -> ParamSetOut:
    """Save (or replace) a set after validating it against the controller's parameter model (422 names
    the field); nothing on the rig changes."""
    params = validated(rig, body)
    row = await run_in_threadpool(store.save_paramset, rig.id, name, body.controller, params, who)
    return _out(row)


@router.delete("/{rig_id}/paramsets/{name}")
async def delete_paramset(rig: RigDep, name: SetName, store: StoreDep, who: Operator) -> ParamSetDeleted:
    """Forget a set; 404 when there is none of that name."""
    if not await run_in_threadpool(store.delete_paramset, rig.id, name):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no parameter set {name!r} on {rig.id}")
    return ParamSetDeleted(rig=rig.id, name=name, deleted=True)
