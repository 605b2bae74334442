"""A measured model as a rig's design model: what it changes, and its preview before it is applied.

The parameters come from an identification (:func:`backend.identifications.identified_params`) or are
given; they are laid over the rig's design model, and the active controller is redesigned from the
result. The preview judges that design on the measured model itself: the sampled-data check at the
rig's rate, and a step (10 % of the travel from the present set point, towards the middle, for the
rig's capture length) of the redesigned controller and of today's, both on the measured model, noise
free, behind the rig's sensor bandwidth. Applying is :meth:`backend.rigs.rig.Rig.set_design_model`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import BaseModel, Field

from backend.identifications import identified_params
from backend.records.store import Store
from backend.replay import MAX_POINTS, StepSummary, step_summary
from backend.rigs.commands import CommandError
from backend.rigs.live import LiveRig
from backend.rigs.manager import RigManager
from backend.rigs.rig import design_for, plant_params_of
from backend.rigs.schema import Stability
from simulation.analysis import closed_loop, stability
from simulation.catalog import ControllerChoice, PlantSpec, ScenarioError
from simulation.controllers import ControllerDesign
from simulation.loop import Loop, Measurement
from simulation.params import Params, quantity
from simulation.plants import build_plant
from simulation.plants.base import PlantModel

STEP_SHARE = 0.1
"""The preview's step, as a share of the travel span."""


class DesignModelBody(Params):
    """The plant parameters the rig's controllers are to be designed from: an identification's, or
    given (laid over the identification's), SI units."""

    identification: int | None = quantity(
        None, "", "Use the plant parameters this identification measured", ge=1, le=2**63 - 1
    )
    params: dict[str, Any] = Field(
        default_factory=dict,
        description="Plant parameters laid over the design model (and the identification's), SI",
    )
    force: bool = Field(
        False, description="Run a design unstable at the rig's sample rate anyway (audited as forced)"
    )


class PredictedStep(BaseModel):
    """A simulated step from the rig's set point, t = 0 at the step."""

    t: list[float] = Field(description="s")
    position: list[float] = Field(description="m")
    metrics: StepSummary
    tripped: bool = Field(description="The simulation diverged")


class DesignModelPreview(BaseModel):
    """What the new design model would change, judged on the measured model before it is applied."""

    changes: dict[str, Any] = Field(description="The parameters laid over the design model, SI")
    model: dict[str, Any] = Field(description="Every design-model parameter after the change, SI")
    controller: ControllerChoice = Field(description="The active controller, redesigned from the new model")
    stability: Stability | None = Field(
        description="The redesigned controller on the measured model at the rig's rate (null: a relay)"
    )
    setpoint: float = Field(description="m, the step's target")
    initial: float = Field(description="m, the rig's set point")
    redesigned: PredictedStep = Field(description="The redesigned controller on the measured model")
    today: PredictedStep = Field(description="Today's controller on the measured model")


def design_changes(store: Store, rigs: RigManager, rig: LiveRig, body: DesignModelBody) -> dict[str, Any]:
    """The parameters ``body`` lays over the rig's design model (CommandError naming the field)."""
    measured: dict[str, Any] = {}
    if body.identification is not None:
        measured = identified_params(store, rigs, body.identification, rig)
    changes = {**measured, **body.params}
    if not changes:
        raise CommandError("params", "give an identification or plant parameters")
    _analysable(rig, changes, f"params.{next(iter(body.params))}" if len(body.params) == 1 else "params")
    return changes


def _analysable(rig: LiveRig, changes: dict[str, Any], field: str) -> None:
    """Refuse (naming ``field``) a design model whose loop with the active controller cannot be analysed:
    values so extreme (e.g. a mode at 1e300 rad/s) that its matrices overflow or are singular."""
    now = rig.design_model
    spec = PlantSpec(model=now.model, params={**now.params, **changes})
    active = rig.status()["controller"]
    try:
        design = design_for(spec, active["name"], active["params"], rig.rate)
    except CommandError:
        return  # a parameter the model refuses: the redesign names it, as before
    try:
        plant = build_plant(spec.model, plant_params_of(spec))
        magnitude = stability(closed_loop(plant, design, rig.rate))["max_pole_magnitude"]
    except ScenarioError:
        return  # a relay: no linear loop to analyse
    except (ArithmeticError, ValueError) as e:  # numpy's LinAlgError is a ValueError
        raise CommandError(field, f"the model cannot be analysed with the active controller: {e}") from None
    if not math.isfinite(magnitude):
        raise CommandError(
            field, "the model cannot be analysed with the active controller: its loop overflows"
        )


def _step(
    rig: LiveRig, plant: PlantModel, design: ControllerDesign, initial: float, setpoint: float
) -> PredictedStep:
    sensor = getattr(rig.config, "sensor", None)
    lo, hi = rig.config.travel
    loop = Loop(
        plant,
        design,
        rig.rate,
        initial,
        Measurement(getattr(sensor, "bandwidth", None)),
        limit=10 * max(abs(lo), abs(hi)),
    )
    n = max(2, round(rig.config.capture_post * rig.rate))
    block = loop.run(np.full(n, setpoint))
    t, y = block.t - block.t[0], block.position
    step = max(1, math.ceil(t.size / MAX_POINTS))
    return PredictedStep(
        t=t[::step].tolist(),
        position=np.nan_to_num(y[::step]).tolist(),
        metrics=step_summary(t, y, setpoint, initial),
        tripped=block.tripped,
    )


def preview(store: Store, rigs: RigManager, rig: LiveRig, body: DesignModelBody) -> DesignModelPreview:
    """The preview of ``body`` on ``rig`` (see the module docstring; CommandError naming the field)."""
    changes = design_changes(store, rigs, rig, body)
    now = rig.design_model
    spec = PlantSpec(model=now.model, params={**now.params, **changes})
    plant = build_plant(spec.model, plant_params_of(spec))
    active = rig.status()["controller"]
    name, params = active["name"], active["params"]
    redesigned = design_for(spec, name, params, rig.rate)
    current = design_for(now, name, params, rig.rate)
    try:
        check: dict[str, Any] | None = {
            **stability(closed_loop(plant, redesigned, rig.rate)),
            "sample_rate": rig.rate,
        }
    except ScenarioError:
        check = None  # a relay has no linear loop to check
    lo, hi = rig.config.travel
    initial = float(rig.setpoint)
    target = initial + STEP_SHARE * (hi - lo) * (1.0 if initial <= 0.5 * (lo + hi) else -1.0)
    return DesignModelPreview(
        changes=changes,
        model=plant.params.model_dump(mode="json"),
        controller=ControllerChoice(name=name, params=redesigned.params.model_dump(mode="json")),
        stability=None if check is None else Stability.model_validate(check),
        setpoint=target,
        initial=initial,
        redesigned=_step(rig, plant, redesigned, initial, target),
        today=_step(rig, plant, current, initial, target),
    )
