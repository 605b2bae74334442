"""Plant models: name -> (parameter model, builder)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from simulation.params import Params
from simulation.plants import dual_solenoid, friction_oscillator, hybrid_xy, piezo_cruciform
from simulation.plants.base import PlantModel

PLANTS: dict[str, tuple[type[Params], Callable[[Any], PlantModel]]] = {
    "friction_oscillator": (friction_oscillator.FrictionOscillatorParams, friction_oscillator.build),
    "dual_solenoid": (dual_solenoid.DualSolenoidParams, dual_solenoid.build),
    "piezo_cruciform": (piezo_cruciform.PiezoCruciformParams, piezo_cruciform.build),
    "hybrid_xy": (hybrid_xy.HybridXYParams, hybrid_xy.build),
}


def build_plant(name: str, params: Params) -> PlantModel:
    """Build the kernel-ready model of plant ``name`` from its validated parameters."""
    return PLANTS[name][1](params)
