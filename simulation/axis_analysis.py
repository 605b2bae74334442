"""Linear analysis of the hybrid XY stage per axis (``stagelab linearize`` of ``hybrid_xy``).

Each axis's loop is linearized alone from the hybrid plant's own right-hand side, restricted to that
axis's states and inputs: the coarse solenoids about their centre with their controller's balance
currents, the fine piezo axes about rest. What couples the axes is left out of each loop, as a
disturbance from the others: the coarse stage's acceleration felt by the piezo's modes (one way: the
fine stage does not act back) and the cruciform's cross-axis drive ``kappa`` (docs/trajectories.md).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from pydantic import Field

from simulation.analysis import Linearization, Result, linearization, linearize
from simulation.catalog import (
    ControllerChoice,
    PlantSpec,
    ScenarioError,
    resolve_controller,
    resolve_plant,
    validate_request,
)
from simulation.params import Params, quantity
from simulation.plants import hybrid_xy as hx
from simulation.plants import piezo_cruciform as pz
from simulation.plants.base import FloatArray, PlantModel

AXES: tuple[tuple[str, str, str, int], ...] = (
    ("coarse_x", "dual_solenoid", "coarse", 0),
    ("coarse_y", "dual_solenoid", "coarse", 2),
    ("fine_x", "piezo_cruciform", "fine", 4),
    ("fine_y", "piezo_cruciform", "fine", 5),
)
"""Each axis of ``hybrid_xy``: its name (a field of ``HybridXYParams`` and the output its loop closes on),
the single-axis model whose controllers it takes, the request's field naming that controller, and its
first plant input."""
AXIS_PLANTS = ("hybrid_xy",)
"""The plants ``stagelab linearize`` analyses per axis."""


class AxesLinearizeRequest(Params):
    """What ``stagelab linearize`` reads for the hybrid stage: one controller for the coarse axes and one
    for the fine axes, each of the single-axis plant's catalogue."""

    plant: PlantSpec
    coarse: ControllerChoice = quantity(..., "", "Controller of each coarse axis (a dual_solenoid one)")
    fine: ControllerChoice = quantity(..., "", "Controller of each fine axis (a piezo_cruciform one)")
    coarse_rate: float | None = quantity(None, "Hz", "Coarse loops' sample rate (default 10 kHz)", gt=0.0)
    fine_rate: float | None = quantity(None, "Hz", "Fine loops' sample rate (default 10 kHz)", gt=0.0)
    settling_band: float = quantity(0.02, "1", "Band for the shaped settling time", gt=0.0, lt=1.0)


class AxisLinearization(Linearization):
    """One axis's loop (``plant`` names the single-axis model it is an instance of)."""

    output: str = Field(description="The hybrid stage's output the loop closes on")
    inputs: list[str] = Field(description="The hybrid stage's inputs the loop drives")


class AxesLinearization(Result):
    """The ``stagelab linearize`` answer for the hybrid stage: every axis's loop."""

    plant: str
    axes: dict[str, AxisLinearization]


def axis_plant(hybrid: PlantModel, axis: str) -> PlantModel:
    """The hybrid stage seen by one axis's loop (``axis`` of :data:`AXES`): the hybrid's state and
    right-hand side, its inputs and linear states those of the axis, the other inputs held at zero, its
    output the axis's, its parameters (and name) the axis's single-axis model's."""
    params = hybrid.params
    assert isinstance(params, hx.HybridXYParams)
    name, model, _, first = next(row for row in AXES if row[0] == axis)
    sub = getattr(params, axis)
    count = 2 if model == "dual_solenoid" else 1
    held = np.zeros(hybrid.n_inputs)
    start = {"coarse_x": hx.CX, "coarse_y": hx.CY, "fine_x": hx.FX, "fine_y": hx.FY}[axis]
    linear = [k for k in hybrid.linear_states if start <= k < start + (4 if count == 2 else pz.N_STATES)]

    def inputs(u: FloatArray) -> FloatArray:
        full = held.copy()
        full[first : first + count] = u
        return full

    def rest(position: float, u: FloatArray) -> FloatArray:
        coarse = {"coarse_x": (position, 0.0), "coarse_y": (0.0, position)}.get(axis, (0.0, 0.0))
        x = hx.rest_xy(params, coarse, inputs(u))
        if count == 1:  # the fine axis held at ``position`` (m) by the drive that holds it there
            x[start : start + pz.N_STATES] = pz.rest_state(sub, position)
        return x

    def derivatives(p: FloatArray, w: FloatArray, s: int, u: FloatArray, d: int) -> None:
        hybrid.derivatives(p, w, s, inputs(u), d)

    return replace(
        hybrid,
        name=model,
        params=sub,
        inputs=hybrid.inputs[first : first + count],
        input_units=hybrid.input_units[first : first + count],
        input_low=hybrid.input_low[first : first + count],
        input_high=hybrid.input_high[first : first + count],
        c=dict(hybrid.output_rows)[name],
        linear_states=tuple(linear),
        rest_state=rest,
        derivatives=derivatives,
        output_rows=(),
    )


def _renamed(error: ScenarioError, field: str) -> ScenarioError:
    """``error`` about the request's ``controller`` as one about its ``field``."""
    head, _, tail = error.field.partition(".")
    return ScenarioError(f"{field}.{tail}" if head == "controller" and tail else field, error.detail)


def linearize_axes(data: Any) -> dict[str, Any]:
    """The ``stagelab linearize`` answer of a hybrid-stage request (:class:`AxesLinearizeRequest`)."""
    req = validate_request(AxesLinearizeRequest, data, "request")
    hybrid = resolve_plant(req.plant)
    rates = {"coarse": req.coarse_rate, "fine": req.fine_rate}
    axes = {}
    for axis, _, field, _ in AXES:
        view = axis_plant(hybrid, axis)
        try:
            ctrl = resolve_controller(view, getattr(req, field))
            result = linearization(view, ctrl, rates[field] or hybrid.default_sample_rate, req.settling_band)
        except ScenarioError as e:
            raise _renamed(e, field) from None
        except (np.linalg.LinAlgError, OverflowError):
            raise ScenarioError(
                f"{field}.params", "too large to linearize: the closed loop overflows"
            ) from None
        axes[axis] = {**result, "output": axis, "inputs": list(view.inputs)}
    return {"plant": hybrid.name, "axes": axes}


def linearize_request(data: Any) -> dict[str, Any]:
    """``stagelab linearize``: a plant of :data:`AXIS_PLANTS` per axis (:func:`linearize_axes`), any other
    as one loop (:func:`simulation.analysis.linearize`, its answer unchanged)."""
    plant = data.get("plant") if isinstance(data, dict) else None
    if isinstance(plant, dict) and plant.get("model") in AXIS_PLANTS:
        return linearize_axes(data)
    return linearize(data)
