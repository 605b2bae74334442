"""Run an excitation on a closed loop (``simulation.loop.Loop``) and record r, u and y at the loop rate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simulation.identify.excitation import Injection, Limits, Signal, check
from simulation.loop import Loop
from simulation.plants.base import FloatArray, PlantModel

DIRECTIONS: dict[str, tuple[float, ...]] = {"dual_solenoid": (-1.0, 1.0)}
"""How a plant-input excitation is spread over a plant's inputs, for plants with more than one:
the dual solenoid's is its differential drive (u2 up and u1 down by the excitation, towards +x)."""


def input_direction(plant: PlantModel) -> FloatArray:
    """The direction vector of ``plant``'s scalar plant input (one entry per input)."""
    if plant.n_inputs == 1:
        return np.ones(1)
    if plant.name not in DIRECTIONS:
        raise ValueError(f"{plant.name}: no plant-input direction defined for {plant.n_inputs} inputs")
    return np.array(DIRECTIONS[plant.name])


@dataclass(frozen=True)
class Recording:
    """The samples of one excitation run (samples; ``control`` samples x inputs), SI units.

    ``plant_input`` is the scalar plant input ``direction . u / |direction|^2`` (unit of the
    plant's inputs); ``measured`` the position the controller saw, ``position`` the true one
    (a simulation's only). ``tripped``: the run stopped early; what was measured is kept."""

    sample_rate: float
    injection: Injection
    excitation: FloatArray
    setpoint: FloatArray
    control: FloatArray
    plant_input: FloatArray
    measured: FloatArray
    position: FloatArray
    tripped: bool


def limits_of(loop: Loop) -> Limits:
    """The limits of a simulated ``loop`` at its present operating point: its output clamps, the
    plant's end stops as travel (``x_max``, where it has them), no slew limit."""
    plant = loop.plant
    half = getattr(plant.params, "x_max", np.inf)
    return Limits(
        operating_position=loop.setpoint,
        travel=(-half, half),
        operating_outputs=loop.outputs,
        output_low=loop.output_low,
        output_high=loop.output_high,
        slew=np.full(plant.n_inputs, np.inf),
        direction=input_direction(plant),
        inputs=plant.inputs,
        input_units=plant.input_units,
    )


def run_excitation(loop: Loop, signal: Signal) -> Recording:
    """Check ``signal`` against ``loop``'s limits (ScenarioError naming the field), then run it
    from the loop's present set point."""
    limits = limits_of(loop)
    check(signal, limits)
    n = signal.values.size
    r0 = loop.setpoint
    if signal.params.injection == "setpoint":
        block = loop.run(r0 + signal.values)
    else:
        block = loop.run(np.full(n, r0), injection=np.outer(signal.values, limits.direction))
    v = limits.direction
    done = block.t.size
    return Recording(
        sample_rate=loop.sample_rate,
        injection=signal.params.injection,
        excitation=signal.values[:done],
        setpoint=block.setpoint,
        control=block.control,
        plant_input=block.control @ v / float(v @ v),
        measured=block.measured,
        position=block.position,
        tripped=block.tripped,
    )
