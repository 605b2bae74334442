"""The rig's design model: the plant model its controllers are designed from, set from a measured model
(an identification's) or from given parameters, with its preview. SI units."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool

from backend.api.deps import RigDep, RigsDep, StoreDep, refused
from backend.api.rigs import answers
from backend.auth import Operator, Reader
from backend.measured_model import DesignModelBody, DesignModelPreview, design_changes, preview
from backend.rigs.commands import CommandError
from backend.rigs.schema import DesignModelRecord

router = APIRouter(prefix="/api/rigs", tags=["rigs"])


@router.post("/{rig_id}/model/preview")
async def preview_design_model(
    rig: RigDep, body: DesignModelBody, store: StoreDep, rigs: RigsDep, who: Reader
) -> DesignModelPreview:
    """What the design model of ``body`` would change, judged on the measured model: the active
    controller redesigned from it, its sampled-data check at the rig's rate, and a step of it and of
    today's controller on the measured model. A pure computation (no rig is touched). 422 names the
    field (``identification``, ``params.zeta_1``)."""
    try:
        return await run_in_threadpool(preview, store, rigs, rig, body)
    except CommandError as e:
        raise refused(e) from None


@router.put("/{rig_id}/model", **answers(DesignModelRecord))
async def set_design_model(
    rig: RigDep, body: DesignModelBody, store: StoreDep, rigs: RigsDep, who: Operator
) -> dict[str, Any]:
    """Design the rig's controllers from the plant parameters of ``body`` (an identification's measured
    model, with ``params`` laid over it): the active controller is redesigned and swapped in at the next
    sample, bumpless; a simulated rig's simulated plant is not changed. Refused while tripped or held by
    a job (409), and (unless ``force``) when the redesigned controller makes the armed loop unstable at
    the rig's rate (409 naming ``controller`` with its largest |z|). Audited as ``design_model``;
    undone and redone with the controller (``/controller/undo``)."""

    def apply() -> dict[str, Any]:
        return rig.set_design_model(design_changes(store, rigs, rig, body), who, force=body.force)

    try:
        return await run_in_threadpool(apply)
    except CommandError as e:
        raise refused(e) from None
