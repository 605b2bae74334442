"""Controller registry: (plant, name) -> parameter model and builder."""

from __future__ import annotations

from simulation import kernel
from simulation.controllers import generic, piezo, solenoid
from simulation.controllers.base import ControllerDesign, ControllerSpec

__all__ = ["CONTROLLERS", "ControllerDesign", "ControllerSpec", "build_controller"]
from simulation.params import Params
from simulation.plants import PLANTS
from simulation.plants.base import PlantModel

CONTROLLERS: dict[str, dict[str, ControllerSpec]] = {}
for _spec in [*generic.SPECS, *solenoid.SPECS, *piezo.SPECS]:
    CONTROLLERS.setdefault(_spec.plant, {})[_spec.name] = _spec
for _plant in PLANTS:  # every plant has a table; hybrid_xy's dual-stage controllers are yet to come
    CONTROLLERS.setdefault(_plant, {})


def build_controller(plant: PlantModel, name: str, params: Params) -> ControllerDesign:
    """Build controller ``name`` of ``plant`` from its validated parameters (ValueError naming
    ``filters`` for filter stages on a kernel without a continuous output, a relay)."""
    design = CONTROLLERS[plant.name][name].build(params, plant)
    if design.filters and design.kind not in kernel.FILTER_SLOTS:
        raise ValueError(f"filters: {name} is a relay (on-off): it has no continuous output to filter")
    return design
