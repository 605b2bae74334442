"""What every plant model hands to the loop kernel and to the linear analysis."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from simulation.params import Params

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PlantModel:
    """A validated plant, ready for the fixed-step kernel and for linear analysis.

    ``kind`` selects the kernel's derivative function and ``p`` is its parameter vector.
    ``c`` maps the state to the measured position (m); ``linear_states`` are the states that
    take part in a linearization (the others are rate-independent, such as hysteresis).
    ``rest_state(position, u)`` is the state at rest at ``position`` (m) with inputs ``u`` held;
    ``derivatives`` is the plant's friction-free right-hand side (row-based, see the kernel).
    ``max_step`` (s) bounds the integration sub-step between two controller samples.
    ``output_rows`` name the outputs of a multi-axis plant (each ``row @ x``, m); ``c`` is then the one
    the single-output loop closes on and records. Empty: the one output ``c``, named ``position``.
    """

    name: str
    kind: int
    params: Params
    p: FloatArray
    n_states: int
    inputs: tuple[str, ...]
    input_units: tuple[str, ...]
    input_low: FloatArray
    input_high: FloatArray
    max_step: float
    default_sample_rate: float
    c: FloatArray
    linear_states: tuple[int, ...]
    rest_state: Callable[[float, FloatArray], FloatArray]
    derivatives: Callable[[FloatArray, FloatArray, int, FloatArray, int], None]
    output_rows: tuple[tuple[str, FloatArray], ...] = ()

    @property
    def n_inputs(self) -> int:
        """Number of plant inputs (columns of ``b``)."""
        return len(self.inputs)

    def outputs(self, x: FloatArray) -> dict[str, float]:
        """Every named output (m) of state ``x``."""
        rows = self.output_rows or (("position", self.c),)
        return {name: float(row @ x) for name, row in rows}

    def substeps(self, sample_rate: float) -> int:
        """Integration sub-steps per controller sample so that each is at most ``max_step``."""
        return max(1, int(np.ceil(1.0 / (sample_rate * self.max_step) - 1e-9)))
