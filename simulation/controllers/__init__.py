"""Controller registry: (plant, name) -> parameter model and builder."""

from __future__ import annotations

from simulation import kernel
from simulation.controllers import dual_stage, generic, piezo, solenoid
from simulation.controllers.base import ControllerDesign, ControllerSpec
from simulation.controllers.dual_stage import DualStageDesign

__all__ = [
    "CONTROLLERS",
    "ControllerDesign",
    "ControllerSpec",
    "DualStageDesign",
    "LoopMismatchError",
    "build_controller",
    "build_dual_stage",
]
from simulation.params import Params
from simulation.plants import PLANTS
from simulation.plants.base import PlantModel

CONTROLLERS: dict[str, dict[str, ControllerSpec]] = {}
for _spec in [*generic.SPECS, *solenoid.SPECS, *piezo.SPECS, *dual_stage.SPECS]:
    CONTROLLERS.setdefault(_spec.plant, {})[_spec.name] = _spec
for _plant in PLANTS:  # every plant has a table
    CONTROLLERS.setdefault(_plant, {})


class LoopMismatchError(ValueError):
    """A controller built for the other loop: a dual-stage one for the single-rate loop, or the reverse."""


def build_controller(plant: PlantModel, name: str, params: Params) -> ControllerDesign:
    """Build controller ``name`` of ``plant`` from its validated parameters (ValueError naming
    ``filters`` for filter stages on a kernel without a continuous output, a relay;
    :class:`LoopMismatchError` for a dual-stage one)."""
    design = CONTROLLERS[plant.name][name].build(params, plant)
    if not isinstance(design, ControllerDesign):
        raise LoopMismatchError(f"{name} is dual-stage: it runs on the multi-rate loop (build_dual_stage)")
    if design.filters and design.kind not in kernel.FILTER_SLOTS:
        raise ValueError(f"filters: {name} is a relay (on-off): it has no continuous output to filter")
    return design


def build_dual_stage(plant: PlantModel, name: str, params: Params) -> DualStageDesign:
    """Build dual-stage controller ``name`` of ``plant`` (``hybrid_xy``) from its validated parameters."""
    design = CONTROLLERS[plant.name][name].build(params, plant)
    if not isinstance(design, DualStageDesign):
        raise LoopMismatchError(f"{name} is single-stage: it runs on the single-rate loop")
    return design
