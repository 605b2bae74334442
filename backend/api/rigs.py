"""Rig routes: status, controller switch, retune, undo and redo, set point, arm/disarm/e-stop, faults,
captures. A refused command is a 422 (bad input), 409 (a valid input the rig's state refuses: naming
``trip``, ``controller`` or ``history``) or 503 (the rig cannot take commands now), in FastAPI's error
shape naming the field (:func:`backend.api.deps.refused`)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, status
from fastapi.concurrency import run_in_threadpool
from pydantic import Field

from backend.api.deps import RecordId, RigDep, RigsDep, refused
from backend.auth import Operator, Reader
from backend.rigs.rig import CommandError
from backend.rigs.schema import (
    ArmRecord,
    CaptureFull,
    CaptureSummary,
    ControllerRecord,
    DisturbanceRecord,
    FaultRecord,
    RigStatus,
    SafeRecord,
    SetpointRecord,
    StatsRecord,
    TimeScaleRecord,
    TriggerConfigRecord,
    TriggerRecord,
    TriggerState,
)
from backend.rigs.triggers import TriggerConfig
from simulation.params import Params, quantity

router = APIRouter(prefix="/api/rigs", tags=["rigs"])


def answers(model: Any) -> dict[str, Any]:
    """A route's declared answer: ``model``, with the keys the rig did not send left out (a rig's own
    fields: :mod:`backend.rigs.schema`)."""
    return {"response_model": model, "response_model_exclude_unset": True}


FORCE_DESCRIPTION = "Run a design unstable at the rig's sample rate anyway (audited as forced)"


class ControllerBody(Params):
    """Which controller, with which parameters (missing ones take their defaults)."""

    name: str = quantity(..., "", "Controller name from the catalog of the rig's plant")
    params: dict[str, Any] = Field(default_factory=dict, description="Controller parameters")
    force: bool = Field(False, description=FORCE_DESCRIPTION)


class ParamsBody(Params):
    """Parameters to change on the active controller; the others keep their values."""

    params: dict[str, Any] = Field(..., description="Controller parameters to change")
    force: bool = Field(False, description=FORCE_DESCRIPTION)


class ArmBody(Params):
    """Options of an arm (the body is optional)."""

    force: bool = Field(False, description=FORCE_DESCRIPTION)


class SetpointBody(Params):
    """A new set point."""

    position: float = quantity(..., "m", "Set point within the rig's travel")


class FaultBody(Params):
    """A fault to inject into a simulated rig."""

    kind: str = quantity(..., "", "sensor_nan, sensor_stuck or converter_timeout")
    duration: float = quantity(..., "s", "How long the fault lasts", gt=0.0, le=3600.0)


class DisturbanceBody(Params):
    """Disturbances of a simulated rig: plant parameter changes (friction, drift) and sensor noise."""

    plant: dict[str, Any] = Field(
        default_factory=dict, description="Plant parameters to change, e.g. coulomb"
    )
    noise_std: float | None = quantity(
        None, "m", "Sensor noise, rms (at most the rig's travel span)", ge=0.0, le=1.0
    )


class TimeScaleBody(Params):
    """Slow motion factor."""

    time_scale: float = quantity(..., "1", "Wall seconds per simulated second", ge=1.0, le=1000.0)


async def _command(call: Any, *args: Any, **kwargs: Any) -> dict[str, Any]:
    try:
        result: dict[str, Any] = await run_in_threadpool(call, *args, **kwargs)
    except CommandError as e:
        raise refused(e) from None
    return result


@router.get("", **answers(list[RigStatus]))
def list_rigs(rigs: RigsDep, who: Reader) -> list[dict[str, Any]]:
    """Every rig's status."""
    return [rig.status() for rig in rigs.rigs.values()]


@router.get("/{rig_id}", **answers(RigStatus))
def rig_status(rig: RigDep, who: Reader) -> dict[str, Any]:
    """One rig's status: armed, tripped, controller, set point, loop timing, ..."""
    return rig.status()


@router.put("/{rig_id}/controller", **answers(ControllerRecord))
async def set_controller(rig: RigDep, body: ControllerBody, who: Operator) -> dict[str, Any]:
    """Switch the controller at the next sample (bumpless); 422 names an invalid parameter, 409 names
    ``trip`` while tripped and ``controller`` when the armed loop would be unstable at the rig's rate
    (unless ``force``)."""
    return await _command(rig.set_controller, body.name, body.params, who, force=body.force)


@router.patch("/{rig_id}/controller/params", **answers(ControllerRecord))
async def patch_params(rig: RigDep, body: ParamsBody, who: Operator) -> dict[str, Any]:
    """Retune the active controller at the next sample; invalid values are refused (422 naming the field
    changed) and the old ones stay; 409 names ``controller`` when the armed loop would be unstable at the
    rig's rate (unless ``force``)."""
    return await _command(rig.patch_params, body.params, who, force=body.force)


@router.post("/{rig_id}/controller/undo", **answers(ControllerRecord))
async def undo_params(rig: RigDep, who: Operator) -> dict[str, Any]:
    """Return to the controller before the last change (multi-level); 409 names ``history`` when there is
    nothing to undo (the status's ``param_history`` counts what can be undone and redone)."""
    return await _command(rig.undo_params, who)


@router.post("/{rig_id}/controller/redo", **answers(ControllerRecord))
async def redo_params(rig: RigDep, who: Operator) -> dict[str, Any]:
    """Re-apply the change the last undo took back; 409 names ``history`` when there is nothing to redo."""
    return await _command(rig.redo_params, who)


@router.post("/{rig_id}/setpoint", **answers(SetpointRecord))
async def set_setpoint(rig: RigDep, body: SetpointBody, who: Operator) -> dict[str, Any]:
    """Move the set point at the next sample (shaped by the controller's shaper); starts a capture. 409
    names ``trip`` while tripped or e-stopped."""
    return await _command(rig.set_setpoint, body.position, who)


@router.post("/{rig_id}/trigger", **answers(TriggerRecord))
async def trigger(rig: RigDep, who: Operator) -> dict[str, Any]:
    """Trigger a capture now, like an oscilloscope's single shot; 409 names ``trip`` while tripped."""
    return await _command(rig.trigger, who)


@router.put("/{rig_id}/trigger/config", **answers(TriggerConfigRecord))
async def set_trigger(rig: RigDep, body: TriggerConfig, who: Operator) -> dict[str, Any]:
    """Set the channel trigger from the next sample on (docs/recorder.md): a crossing of ``level`` (in
    the channel's unit) on ``channel`` in the direction ``edge`` fires a capture of every channel, ``pre``
    s before and ``post`` s from the trigger sample (``source: trigger`` in the captures); ``single``
    fires once, ``normal`` on every crossing a window (plus ``holdoff``) after the last, ``auto`` also
    after ``auto_timeout`` s without one. 422 names ``channel`` for a channel the rig does not have and
    ``post`` for a window longer than the trigger ring (2 s). Step captures go on as before."""
    return await _command(rig.set_trigger, body, who)


@router.delete("/{rig_id}/trigger/config", **answers(TriggerConfigRecord))
async def clear_trigger(rig: RigDep, who: Operator) -> dict[str, Any]:
    """Turn the channel trigger off."""
    return await _command(rig.set_trigger, None, who)


@router.get("/{rig_id}/trigger/config", **answers(TriggerState | None))
def get_trigger(rig: RigDep, who: Reader) -> dict[str, Any] | None:
    """The channel trigger and where it is (firings, last trigger sample); null when off."""
    state: dict[str, Any] | None = rig.status().get("trigger")
    return state


@router.post("/{rig_id}/arm", **answers(ArmRecord))
async def arm(rig: RigDep, who: Operator, body: ArmBody | None = None) -> dict[str, Any]:
    """Arm the rig without moving it: the set point is reset to the measured position and the controller
    takes over from there; clears a latched trip. 409 names ``trip`` (with the cause) while the trip's
    cause persists, and ``controller`` when the design is unstable at the rig's rate (unless ``force``)."""
    return await _command(rig.arm, who, force=body is not None and body.force)


@router.post("/{rig_id}/disarm", **answers(SafeRecord))
async def disarm(rig: RigDep, who: Operator) -> dict[str, Any]:
    """Disarm: safe outputs from the next sample on."""
    return await _command(rig.disarm, who)


@router.post("/{rig_id}/estop", **answers(SafeRecord))
async def estop(rig: RigDep, who: Operator) -> dict[str, Any]:
    """Emergency stop: safe outputs from the next sample on, latched until an explicit arm."""
    return await _command(rig.estop, who)


@router.post("/{rig_id}/faults", **answers(FaultRecord))
async def inject_fault(rig: RigDep, body: FaultBody, who: Operator) -> dict[str, Any]:
    """Inject a fault into a simulated rig (sensor_nan, sensor_stuck, converter_timeout)."""
    return await _command(rig.inject_fault, body.kind, body.duration, who)


@router.post("/{rig_id}/disturbances", **answers(DisturbanceRecord))
async def set_disturbance(rig: RigDep, body: DisturbanceBody, who: Operator) -> dict[str, Any]:
    """Change a simulated rig's plant parameters (Coulomb friction, drift) or its sensor noise."""
    changes = dict(body.plant)
    if body.noise_std is not None:
        changes["noise_std"] = body.noise_std
    try:
        result: dict[str, Any] = await run_in_threadpool(rig.set_disturbance, changes, who)
    except CommandError as e:  # a plant parameter is a field of the body's ``plant``
        field = f"plant.{e.field}" if e.field.split(".")[0] in body.plant else e.field
        raise refused(e.at(field)) from None
    return result


@router.put("/{rig_id}/time_scale", **answers(TimeScaleRecord))
async def set_time_scale(rig: RigDep, body: TimeScaleBody, who: Operator) -> dict[str, Any]:
    """Run in slow motion: ``time_scale`` wall seconds per simulated second."""
    return await _command(rig.set_time_scale, body.time_scale, who)


@router.post("/{rig_id}/loop/reset", **answers(StatsRecord))
async def reset_loop_stats(rig: RigDep, who: Operator) -> dict[str, Any]:
    """Start the loop timing statistics in the status (blocks, overruns, lateness, CPU share) afresh."""
    return await _command(rig.reset_stats, who)


@router.get("/{rig_id}/captures", **answers(list[CaptureSummary]))
def list_captures(rig: RigDep, who: Reader) -> list[dict[str, Any]]:
    """The latest captures (without samples), oldest first. ``envelope`` says whether ``model_position -
    position`` left the predicted envelope (null without one): ``exceeded``, ``excess`` (m, the largest
    ``|e| - e_max``), ``first_exceeded`` (s after the trigger, null if never), ``bound_max`` and
    ``error_max`` (m), ``tolerance`` (m) and the sensor ``noise`` it allows for (m rms)."""
    return [c.summary() for c in rig.captures]


@router.get("/{rig_id}/captures/{capture_id}", **answers(CaptureFull))
def get_capture(rig: RigDep, capture_id: RecordId, who: Reader) -> dict[str, Any]:
    """One capture with its full-rate samples (channels x samples lists, SI units), its ``envelope`` check
    (as in the list) and ``error_bound``: the predicted envelope of ``model_position - position`` per sample
    (m), null without a reference model."""
    try:
        c = rig.capture(capture_id)
    except KeyError:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no capture {capture_id} on {rig.id}") from None
    return {
        **c.summary(),
        "channels": list(c.channels),
        "data": {name: c.data[:, i].tolist() for i, name in enumerate(c.channels)},
        "error_bound": None if c.error_bound is None else c.error_bound.tolist(),
        "error_bound_unit": "m",
    }
