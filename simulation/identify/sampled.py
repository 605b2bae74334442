"""Exact frequency responses of the sampled loop's parts, from the code that runs them.

The controller's response is read off the kernel's own control law (``analysis.controller_form``,
its filter stages included);
the plant and the closed loop are the zero-order-hold discretizations of ``simulation.analysis``
(linearized about position 0, Coulomb friction ignored). Frequencies in Hz, responses complex; the
sampled response at ``f`` is the z-transform at ``z = exp(2j pi f / sample_rate)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from simulation.analysis import closed_loop, controller_form, plant_jacobian, sampled_controller
from simulation.compiled import discretize
from simulation.controllers.base import ControllerDesign, LinearModel
from simulation.plants.base import FloatArray, PlantModel
from simulation.shapers import digitize

ComplexArray = NDArray[np.complex128]


def _z(frequencies: FloatArray, sample_rate: float) -> ComplexArray:
    return np.asarray(np.exp(2j * np.pi * np.asarray(frequencies, dtype=float) / sample_rate), dtype=complex)


def _state_space(a: FloatArray, b: FloatArray, c: FloatArray, z: ComplexArray) -> ComplexArray:
    """``c (z I - a)^-1 b`` at each ``z``."""
    eye = np.eye(a.shape[0])
    return np.array([c @ np.linalg.solve(zk * eye - a, b) for zk in z])


def shaper_response(design: ControllerDesign, frequencies: FloatArray, sample_rate: float) -> ComplexArray:
    """The set-point shaper as the loop runs it (digitized at ``sample_rate``)."""
    delays, amplitudes = digitize(design.shaper, sample_rate)
    z = _z(frequencies, sample_rate)
    return np.asarray((amplitudes[None, :] * z[:, None] ** (-delays[None, :].astype(float))).sum(axis=1))


@dataclass(frozen=True)
class ControllerResponse:
    """The controller's law on the scalar plant input ``U = direction . u / |direction|^2``:
    ``U = F r - C y`` with ``F`` from the raw set point (shaper and reference model included) and
    ``C`` the feedback (negative-feedback sign), at ``frequencies`` (Hz)."""

    frequencies: FloatArray
    feedforward: ComplexArray
    feedback: ComplexArray


def controller_response(
    plant: PlantModel,
    design: ControllerDesign,
    sample_rate: float,
    direction: FloatArray,
    frequencies: FloatArray,
) -> ControllerResponse:
    """The sampled controller of ``design`` on ``plant`` (ScenarioError for a relay)."""
    dt = 1.0 / sample_rate
    ctrl = sampled_controller(controller_form(plant, design, dt))
    z = _z(frequencies, sample_rate)
    v = np.asarray(direction, dtype=float) / float(direction @ direction)
    d, c = v @ ctrl.d, v @ ctrl.c  # on [r, y, ym]
    eye = np.eye(ctrl.a.shape[0])
    law = np.array([d + c @ np.linalg.solve(zk * eye - ctrl.a, ctrl.b) for zk in z]).reshape(z.size, 3)
    if design.reference is None:
        model = np.zeros(z.size, dtype=complex)
    else:
        am, bm = discretize(design.reference, dt)
        model = _state_space(am, bm, design.reference.c, z)
    shaped = law[:, 0] + law[:, 2] * model
    return ControllerResponse(
        np.asarray(frequencies, dtype=float),
        shaped * shaper_response(design, frequencies, sample_rate),
        -law[:, 1],
    )


def plant_linear_model(plant: PlantModel, design: ControllerDesign, direction: FloatArray) -> LinearModel:
    """The plant from its scalar input to the position, linearized at rest at position 0 with the
    controller's output there (``analysis.closed_loop``'s operating point)."""
    u0 = controller_form(plant, design, 1e-9).u0
    a, b = plant_jacobian(plant, plant.rest_state(0.0, u0), u0)
    return LinearModel(a, b @ np.asarray(direction, dtype=float), plant.c[list(plant.linear_states)])


def plant_response(
    plant: PlantModel,
    design: ControllerDesign,
    sample_rate: float,
    direction: FloatArray,
    frequencies: FloatArray,
) -> ComplexArray:
    """The zero-order-hold sampled plant from the scalar plant input to the position."""
    model = plant_linear_model(plant, design, direction)
    phi, gamma = discretize(model, 1.0 / sample_rate)
    return _state_space(phi, gamma, model.c, _z(frequencies, sample_rate))


def closed_loop_response(
    plant: PlantModel, design: ControllerDesign, sample_rate: float, frequencies: FloatArray
) -> ComplexArray:
    """The sampled closed loop from the raw set point (through the shaper) to the position."""
    loop = closed_loop(plant, design, sample_rate)
    inner = _state_space(loop.a_d, loop.b_d, loop.c_d, _z(frequencies, sample_rate))
    return np.asarray(inner * shaper_response(design, frequencies, sample_rate))


def sampled_poles(a_d: FloatArray, sample_rate: float) -> ComplexArray:
    """The continuous-time equivalents ``ln(z) / T`` (rad/s) of the sampled poles ``eig(a_d)``."""
    return np.asarray(np.log(np.linalg.eigvals(a_d).astype(complex)) * sample_rate)
