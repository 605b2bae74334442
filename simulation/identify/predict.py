"""The loop a candidate controller would make with the measured plant, before it is applied.

From a measured plant response ``P`` (position per scalar plant input) and a controller's sampled law
``U = F r - C y`` (:func:`simulation.identify.sampled.controller_response`): the loop gain ``L = P C``,
the sensitivity ``S = 1 / (1 + L)``, the closed loop from the set point ``T = P F S`` and the margins
of ``L``. It answers from the measurement, not the model, wherever the measurement is good: read it
with the coherence of the identification it comes from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simulation.controllers import ControllerDesign
from simulation.identify.experiment import input_direction
from simulation.identify.margins import Margins, margins
from simulation.identify.sampled import ComplexArray, controller_response
from simulation.plants.base import FloatArray, PlantModel


@dataclass(frozen=True)
class LoopPrediction:
    """Loop gain, sensitivity and closed loop at the measured frequencies, and the margins."""

    loop_gain: ComplexArray
    sensitivity: ComplexArray
    closed_loop: ComplexArray
    margins: Margins


def predict(
    frequencies: FloatArray,
    measured_plant: ComplexArray,
    plant: PlantModel,
    design: ControllerDesign,
    sample_rate: float,
) -> LoopPrediction:
    """The loop of ``design`` (designed for ``plant``, run at ``sample_rate`` Hz) on the measured plant
    (ScenarioError for a design without a linear law, a relay)."""
    law = controller_response(plant, design, sample_rate, input_direction(plant), frequencies)
    loop = np.asarray(measured_plant) * law.feedback
    sensitivity = 1.0 / (1.0 + loop)
    closed = np.asarray(measured_plant) * law.feedforward * sensitivity
    return LoopPrediction(loop, sensitivity, closed, margins(frequencies, loop))
