"""Shaper design: impulses and predicted residual vibration for a mode taken from the model, from a step's
overshoot and peak time, from a capture of a rig (refused when the capture's step was itself shaped), or
from the closed-loop modes an identification fitted (the measured model)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from fastapi import APIRouter, status

from backend.api.deps import RigsDep, StoreDep, rig_named, unprocessable
from backend.auth import Reader
from backend.records.store import Store
from backend.rigs.live import LiveRig
from simulation.analysis import closed_loop, modes, shaped_modes
from simulation.catalog import ControllerChoice, PlantSpec, ScenarioError, check_rate, resolve
from simulation.controllers import CONTROLLERS
from simulation.params import Params, quantity
from simulation.shapers import design, mode_from_step, residual_vibration, sensitivity

router = APIRouter(prefix="/api/shapers", tags=["offline"])

RATIOS = np.linspace(0.5, 1.5, 201)  # frequency / design frequency of the sensitivity curve
SOURCE_FIELDS = {
    "model": ("plant", "controller", "sample_rate"),
    "step": ("overshoot", "peak_time"),
    "capture": ("rig", "capture"),
    "identification": ("identification",),
}
REQUIRED = {
    "model": ("plant", "controller"),
    "step": ("overshoot", "peak_time"),
    "capture": ("rig", "capture"),
    "identification": ("identification",),
}
Kind = Literal["zv", "zvd", "ei"]


class ShaperRequest(Params):
    """What to design: a shaper kind for the modes of a model, or for the mode of a measured step."""

    kind: Kind = quantity("zv", "", "Zero vibration (3.17)-(3.20), ZV and derivative, or extra-insensitive")
    source: Literal["model", "step", "capture", "identification"] = quantity(
        ...,
        "",
        "model: the lightly damped modes of the linearised closed loop; step: a measured step's overshoot and"
        " peak time; capture: the overshoot and peak time of a rig's capture (of an unshaped step);"
        " identification: the lightly damped modes an identification fitted to the measured closed loop",
    )
    plant: PlantSpec | None = quantity(None, "", "Plant of the loop (source model)")
    controller: ControllerChoice | None = quantity(None, "", "Controller of the loop (source model)")
    sample_rate: float | None = quantity(
        None, "Hz", "Controller sample rate (source model; default per plant)", gt=0.0
    )
    overshoot: float | None = quantity(
        None, "1", "Overshoot M_p of the measured step, a fraction of the step (source step)", gt=0.0, lt=1.0
    )
    peak_time: float | None = quantity(
        None, "s", "Peak time t_p of the measured step after the step (source step)", gt=0.0
    )
    rig: str | None = quantity(None, "", "Rig whose capture to design from (source capture)", max_length=64)
    capture: int | None = quantity(
        None, "", "The rig's capture id (source capture); its step must not be shaped", ge=1, le=2**63 - 1
    )
    identification: int | None = quantity(
        None,
        "",
        "An identification's id (source identification); its fit must be of the closed loop",
        ge=1,
        le=2**63 - 1,
    )


class ModeOut(Params):
    """A vibration mode the shaper cancels."""

    omega_n: float = quantity(..., "rad/s", "Natural frequency")
    zeta: float = quantity(..., "1", "Damping ratio")


class ShaperDesign(Params):
    """The designed shaper, the mode it is designed for and its predicted residual vibration."""

    kind: Kind = quantity(..., "", "Shaper kind")
    omega_n: float = quantity(..., "rad/s", "Natural frequency of the design (dominant) mode")
    capture: int | None = quantity(None, "", "The capture it was designed from (source capture)")
    zeta: float = quantity(..., "1", "Damping ratio of the design mode")
    modes: list[ModeOut] = quantity(..., "", "Every mode the shaper cancels, the design mode first")
    times: list[float] = quantity(..., "s", "Impulse times, ascending, the first 0")
    amplitudes: list[float] = quantity(..., "1", "Impulse amplitudes, summing to 1")
    residual: float = quantity(..., "1", "Residual vibration (3.12) at the design mode: 1 is unshaped")
    ratio: list[float] = quantity(..., "1", "Frequency / design frequency of the sensitivity curve")
    sensitivity: list[float] = quantity(
        ..., "1", "Residual vibration (3.12) of a mode at each ratio, with the design mode's damping"
    )


def model_modes(request: ShaperRequest) -> list[tuple[float, float]]:
    """``(omega_n, zeta)`` of the modes `simulation.analysis.linearize` shapes (its ``zv_shaper``),
    dominant first."""
    assert request.plant is not None and request.controller is not None
    plant, controller = resolve(request.plant, request.controller)
    rate = request.sample_rate or plant.default_sample_rate
    check_rate(controller, rate)
    loop = closed_loop(plant, controller, rate)
    chosen = [(m.omega_n, m.zeta) for m in shaped_modes(modes(loop.continuous))]
    if not chosen:
        raise ScenarioError("controller", "the closed loop has no lightly damped mode to shape")
    return chosen


def capture_mode(rig: LiveRig, capture_id: int) -> tuple[float, float]:
    """``(omega_n, zeta)`` from a capture's overshoot and peak time; 409 naming ``capture`` when its step was
    shaped (its overshoot is the shaped loop's, not the plant's), 422 when it has no overshoot to fit."""
    try:
        c = rig.capture(capture_id)
    except KeyError:
        raise unprocessable("capture", f"no capture {capture_id} on {rig.id}") from None
    name, params = c.controller["name"], c.controller["params"]
    spec = CONTROLLERS[rig.plant.name][name]
    design = spec.build(spec.params.model_validate(params), rig.plant)
    if len(design.shaper.times) > 1:
        error = unprocessable(
            "capture",
            f"capture {capture_id} is a step shaped by {name} ({len(design.shaper.times)} impulses): its"
            " overshoot is the shaped loop's, not the plant's; design from a capture of an unshaped"
            " controller",
        )
        error.status_code = status.HTTP_409_CONFLICT
        raise error
    overshoot, peak = c.metrics.get("overshoot_percent"), c.metrics.get("peak_time")
    if not overshoot or not peak or overshoot >= 100:
        raise unprocessable(
            "capture", f"capture {capture_id} has no overshoot between 0 and 100 % to fit a mode"
        )
    return mode_from_step(overshoot / 100, peak)


def identified_modes(store: Store, identification_id: int) -> list[tuple[float, float]]:
    """``(omega_n, zeta)`` of the lightly damped modes (0 <= zeta < 0.5, a static gain at least 5 % of
    the largest) an identification fitted to the closed loop, the largest first. 422 naming
    ``identification`` when there is none or it holds no estimate; 409 when its fit is of the plant
    (a shaper cancels the closed loop's modes)."""
    row = store.identification(identification_id)
    if row is None:
        raise unprocessable("identification", f"there is no identification {identification_id}")
    if row.result is None:
        raise unprocessable(
            "identification", f"identification {identification_id} holds no estimate (status {row.status})"
        )
    fit = row.result["fit"]
    if fit["of"] != "closed_loop":
        error = unprocessable(
            "identification",
            f"identification {identification_id} fitted the plant: a shaper cancels the closed loop's "
            "modes; identify with set-point injection (or fit of: closed_loop)",
        )
        error.status_code = status.HTTP_409_CONFLICT
        raise error
    found = [m for m in fit["modes"] if m["omega_n"] is not None and m["zeta"] is not None]
    found.sort(key=lambda m: -abs(m["gain"] or 0.0))
    largest = abs(found[0]["gain"] or 0.0) if found else 0.0
    chosen = [
        (float(m["omega_n"]), float(m["zeta"]))
        for m in found
        if 0 <= m["zeta"] < 0.5 and abs(m["gain"] or 0.0) >= 0.05 * largest
    ]
    if not chosen:
        raise unprocessable(
            "identification", f"identification {identification_id} fitted no lightly damped mode to shape"
        )
    return chosen


def _checked(request: ShaperRequest) -> None:
    """422 for a field of the other source, or a missing one of this source."""
    for source, names in SOURCE_FIELDS.items():
        for name in names:
            given = getattr(request, name) is not None
            if source != request.source and given:
                raise unprocessable(name, f"only with source {source!r}")
            if source == request.source and name in REQUIRED[source] and not given:
                raise unprocessable(name, f"required with source {source!r}")


@router.post("/design")
def design_shaper(request: ShaperRequest, rigs: RigsDep, store: StoreDep, who: Reader) -> ShaperDesign:
    """Design a shaper from the model's modes, a measured step's overshoot and peak time, or a capture.

    A pure computation (no rig is touched), so readers may call it; 422 names a bad field, 409 a capture
    whose step was shaped.
    """
    _checked(request)
    try:
        if request.source == "model":
            found = model_modes(request)
        elif request.source == "capture":
            assert request.rig is not None and request.capture is not None
            found = [capture_mode(rig_named(rigs, request.rig), request.capture)]
        elif request.source == "identification":
            assert request.identification is not None
            found = identified_modes(store, request.identification)
        else:
            assert request.overshoot is not None and request.peak_time is not None
            found = [mode_from_step(request.overshoot, request.peak_time)]
    except ScenarioError as e:
        raise unprocessable(e.field, e.detail) from None
    omega_n, zeta = found[0]
    try:
        shaper = design(found, request.kind)
    except ValueError as e:
        raise unprocessable("kind", str(e)) from None
    return ShaperDesign(
        kind=request.kind,
        capture=request.capture,
        omega_n=omega_n,
        zeta=zeta,
        modes=[ModeOut(omega_n=w, zeta=z) for w, z in found],
        times=shaper.times.tolist(),
        amplitudes=shaper.amplitudes.tolist(),
        residual=residual_vibration(shaper, omega_n, zeta),
        ratio=RATIOS.tolist(),
        sensitivity=sensitivity(shaper, RATIOS * omega_n, zeta).tolist(),
    )
