"""The two-axis scenario contract of the hybrid XY stage (``run_scenario`` / ``stagelab simulate`` of
``hybrid_xy``, issue 13 item 5; docs/trajectories.md, "Two-axis scenarios").

A scenario names the plant and a dual-stage controller, and either a step of the target to
``"setpoint": [x, y]`` (m) from ``initial_position`` at t = 0, or a ``"trajectory"``: a move, raster or
spiral spec of :mod:`simulation.trajectories` tagged by ``kind``. It runs on the multi-rate loop at the
controllers' 10 kHz base rate (:func:`simulation.hybrid_moves.run`); its metrics are the two-axis
tracking metrics (:mod:`simulation.tracking`), its traces each axis's coarse, fine and target position,
set point and the plant's inputs. Errors name the field (``ScenarioError``).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from simulation import trajectories as tr
from simulation.catalog import (
    ControllerChoice,
    PlantSpec,
    ScenarioError,
    resolve_dual_stage,
    resolve_plant,
    validate_model,
    validate_request,
)
from simulation.controllers import DualStageDesign
from simulation.controllers.dual_stage import BASE_RATE
from simulation.hybrid_moves import MoveResult, run
from simulation.params import Params, quantity
from simulation.plants import dual_solenoid as ds
from simulation.plants import hybrid_xy as hx
from simulation.plants.base import FloatArray, PlantModel
from simulation.scenario import MAX_SAMPLES, clean, growing
from simulation.tracking import TrackingMetrics

TRAJECTORIES: dict[str, tuple[type[Params], Any]] = {
    "move": (tr.MoveSpec, tr.move),
    "raster": (tr.RasterSpec, tr.raster),
    "spiral": (tr.SpiralSpec, tr.spiral),
}
"""A trajectory's ``kind``: its spec and its generator (``simulation.trajectories``)."""
POSITIONS = ("position_x", "position_y", "coarse_x", "coarse_y", "fine_x", "fine_y")
"""The traces of the plant's outputs (m): the target (coarse + fine), the coarse stage, the fine stage."""


class HybridScenario(Params):
    """One two-axis run of the hybrid stage: a step to ``setpoint`` or a ``trajectory``."""

    plant: PlantSpec
    controller: ControllerChoice
    setpoint: tuple[float, float] | None = quantity(None, "m", "The target's set point (x, y) after the step")
    initial_position: tuple[float, float] = quantity(
        (0.0, 0.0), "m", "Where the coarse stages rest before the step (x, y)"
    )
    trajectory: dict[str, Any] | None = Field(
        None, description="A move, raster or spiral spec (simulation.trajectories), tagged by 'kind'"
    )
    duration: float | None = quantity(
        None, "s", "Simulated time (a step: required; a trajectory: at least its own, the default)", gt=0.0
    )
    band: float = quantity(10e-9, "m", "Half-width of each axis's settling band", gt=0.0)
    max_trace_points: int = quantity(20_000, "", "Traces are decimated to at most this many samples", ge=2)
    include_traces: bool = quantity(True, "", "Return the traces (False: metrics only)")

    @field_validator("setpoint", mode="before")
    @classmethod
    def _two_axes(cls, value: Any) -> Any:
        if isinstance(value, (int, float)):
            raise ValueError("a 2-vector [x, y] (m) for the two-axis hybrid_xy, not a number")
        return value

    @model_validator(mode="after")
    def _one_reference(self) -> HybridScenario:
        if (self.setpoint is None) == (self.trajectory is None):
            raise ValueError("setpoint: give either a setpoint [x, y] or a trajectory")
        if self.trajectory is not None and "initial_position" in self.model_fields_set:
            raise ValueError("initial_position: a trajectory starts at rest at its own first point")
        if self.setpoint is not None and self.duration is None:
            raise ValueError("duration: required for a step")
        return self


class HybridMetrics(TrackingMetrics):
    """The two-axis tracking (errors over the trajectory's active part; a step: every sample), the fine
    stage's displacement at the end as a share of its range, and the coarse loops' retry pulses."""

    fine_at_rest: tuple[float, float] = quantity(
        ..., "1", "Fine stage's displacement at the end over its range (x, y)"
    )
    retries: tuple[int, int] = quantity(..., "1", "Retry pulses the coarse loops fired (x, y)")


class HybridTraces(BaseModel):
    """Decimated traces (all null with ``include_traces`` false): the target's, coarse and fine positions
    and the set points per axis, and ``control``, samples x the plant's inputs. Non-finite samples read 0."""

    model_config = ConfigDict(extra="forbid")

    t: list[float] | None
    position_x: list[float] | None
    position_y: list[float] | None
    coarse_x: list[float] | None
    coarse_y: list[float] | None
    fine_x: list[float] | None
    fine_y: list[float] | None
    setpoint_x: list[float] | None
    setpoint_y: list[float] | None
    control: list[list[float]] | None


class HybridScenarioResult(BaseModel):
    """The two-axis scenario contract's result (:func:`run_hybrid`), SI units."""

    model_config = ConfigDict(extra="forbid")

    stable: bool
    tripped: bool
    plant: str
    controller: str
    reference: Literal["step", "move", "raster", "spiral"] = Field(
        description="A step or the trajectory's kind"
    )
    sample_rate: float = Field(description="Hz: the base rate (fine loops, traces)")
    coarse_rate: float = Field(description="Hz: the coarse loops' rate")
    samples: int
    metrics: HybridMetrics
    inputs: list[str] = Field(description="The plant's inputs, the columns of traces.control")
    units: dict[str, str | list[str]] = Field(description="Each trace's unit (control: one per input)")
    traces: HybridTraces


def _targets(s: HybridScenario) -> tuple[FloatArray, FloatArray | None, str]:
    """The target's set points (samples x 2, m) at the base rate, the active mask (None: all) and the
    reference's kind; ScenarioError naming ``trajectory.<field>`` or ``duration``."""
    if s.trajectory is None:
        assert s.setpoint is not None and s.duration is not None
        samples = _samples(s.duration)
        return np.tile(np.array(s.setpoint), (samples, 1)), None, "step"
    spec_data = dict(s.trajectory)
    kind = spec_data.pop("kind", None)
    if kind not in TRAJECTORIES:
        raise ScenarioError("trajectory.kind", f"unknown kind {kind!r}; known: {', '.join(TRAJECTORIES)}")
    model, generate = TRAJECTORIES[kind]
    spec = validate_model(model, spec_data, "trajectory.")
    try:
        path: tr.Trajectory = generate(spec, BASE_RATE)
    except ValueError as e:
        inner, sep, rest = str(e).partition(": ")
        field = inner if sep and inner in model.model_fields else ""
        raise ScenarioError(f"trajectory.{field}".rstrip("."), rest if field else str(e)) from None
    points, active = path.setpoints, path.active
    if s.duration is not None:
        extra = _samples(s.duration) - len(points)
        if extra < 0:
            own = (len(points) - 1) / BASE_RATE
            raise ScenarioError("duration", f"shorter than the trajectory's {own:.6g} s")
        points = np.vstack([points, np.tile(points[-1], (extra, 1))])
        active = np.concatenate([active, np.zeros(extra, dtype=bool)])
    if len(points) > MAX_SAMPLES:
        raise ScenarioError("duration", f"{len(points)} samples exceed {MAX_SAMPLES}")
    return points, active, kind


def _samples(duration: float) -> int:
    samples = round(duration * BASE_RATE)
    if samples > MAX_SAMPLES:
        raise ScenarioError("duration", f"{samples:.3g} samples at {BASE_RATE:g} Hz exceed {MAX_SAMPLES}")
    return max(2, samples)


def _bounded(error: FloatArray, kind: str, r: MoveResult, band: float) -> bool:
    """A step's error (m) does not grow in its last fifth (as one axis's, ``scenario.growing``); a
    trajectory's error at the end is within the larger of its peak over the active part and the band
    (the path's own error rises and falls with its lines, so its last fifth says nothing)."""
    if kind == "step":
        return not growing(error)
    return float(error[-1]) <= max(r.tracking.peak_error, band)


def _result(
    s: HybridScenario,
    kind: str,
    plant: PlantModel,
    design: DualStageDesign,
    reference: FloatArray,
    r: MoveResult,
) -> dict[str, Any]:
    block = r.block
    target = np.column_stack([block.outputs["position_x"], block.outputs["position_y"]])
    reference = reference[: len(block.t)]
    step = max(1, math.ceil(len(block.t) / s.max_trace_points))
    traces: dict[str, Any] = dict.fromkeys(HybridTraces.model_fields)
    if s.include_traces:
        traces = {"t": clean(block.t, step), **{k: clean(block.outputs[k], step) for k in POSITIONS}}
        traces |= {"setpoint_x": clean(reference[:, 0], step), "setpoint_y": clean(reference[:, 1], step)}
        traces["control"] = clean(block.control, step)
    return {
        "stable": not block.tripped and _bounded(np.hypot(*(reference - target).T), kind, r, s.band),
        "tripped": block.tripped,
        "plant": "hybrid_xy",
        "controller": design.name,
        "reference": kind,
        "sample_rate": BASE_RATE,
        "coarse_rate": design.params.coarse_rate,
        "samples": len(block.t),
        "metrics": {**r.tracking.model_dump(), "fine_at_rest": r.fine_at_rest, "retries": r.retries},
        "inputs": list(plant.inputs),
        "units": {
            "t": "s",
            **dict.fromkeys((*POSITIONS, "setpoint_x", "setpoint_y"), "m"),
            "control": list(plant.input_units),
        },
        "traces": traces,
    }


def _within_reach(plant: PlantModel, points: FloatArray, field: str) -> None:
    """Refuse set points (samples x 2, m) beyond a coarse stage's end stops (``x_max`` per axis), naming
    ``field``."""
    for axis, first in enumerate((hx.PX, hx.PY)):
        reach = float(plant.p[first + ds.X_MAX])
        if not np.all(np.abs(points[:, axis]) <= reach):
            raise ScenarioError(field, f"{'xy'[axis]} beyond the stage's end stops at +-{reach:.6g} m")


def run_hybrid(data: Any) -> dict[str, Any]:
    """Validate, simulate and summarise one two-axis scenario (:class:`HybridScenarioResult`)."""
    s = validate_request(HybridScenario, data, "scenario")
    plant = resolve_plant(s.plant)
    design = resolve_dual_stage(plant, s.controller)
    targets, active, kind = _targets(s)
    _within_reach(plant, targets, "setpoint" if kind == "step" else "trajectory")
    at = s.initial_position if kind == "step" else None
    if at is not None:
        _within_reach(plant, np.array([at]), "initial_position")
    try:
        r = run(plant, design, targets, at, s.band, active)
    except ValueError as e:  # fewer than two samples before a trip: nothing to measure
        raise ScenarioError("controller.params", f"the loop trips at once ({e})") from None
    return _result(s, kind, plant, design, targets, r)
