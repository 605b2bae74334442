"""The scenario contract: ``run_scenario(dict) -> dict`` (and ``stagelab simulate``).

A scenario names a plant and a controller with their parameters, a step from
``initial_position`` to ``setpoint`` at t = 0, a ``duration`` and a ``sample_rate``. Every input
is validated by pydantic; errors name the field (``ScenarioError``). A diverging run reports
``stable: false`` with its trace up to the trip; the output never holds NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from simulation.catalog import (
    ControllerChoice,
    PlantSpec,
    ScenarioError,
    check_rate,
    resolve,
    validate_request,
)
from simulation.controllers import ControllerDesign
from simulation.loop import Block, Loop, Measurement
from simulation.metrics import Metrics, StepMetrics, step_metrics
from simulation.params import Params, quantity
from simulation.plants.base import FloatArray, PlantModel

MAX_SAMPLES = 50_000_000
MULTI_AXIS = ("hybrid_xy",)
"""Plants whose scenarios are two-axis (:mod:`simulation.hybrid_scenario`)."""


class SensorSpec(Params):
    """Position-referred sensor in the loop (ideal by default)."""

    bandwidth: float | None = quantity(None, "Hz", "First-order sensor bandwidth (None: ideal)", gt=0.0)
    noise_std: float = quantity(0.0, "m", "White measurement noise, rms", ge=0.0)
    resolution: float = quantity(0.0, "m", "Quantisation step (0: none)", ge=0.0)
    seed: int = quantity(0, "", "Noise seed")


class Scenario(Params):
    """One closed-loop step experiment."""

    plant: PlantSpec
    controller: ControllerChoice
    setpoint: float = quantity(..., "m", "Set point after the step at t = 0")
    initial_position: float = quantity(0.0, "m", "Position at rest before the step")
    duration: float = quantity(..., "s", "Simulated time", gt=0.0)
    sample_rate: float | None = quantity(None, "Hz", "Controller sample rate (default per plant)", gt=0.0)
    settling_band: float = quantity(0.02, "1", "Settling band as a fraction of the step", gt=0.0, lt=1.0)
    sensor: SensorSpec = Field(default_factory=SensorSpec, description="Sensor in the loop")
    max_trace_points: int = quantity(20_000, "", "Traces are decimated to at most this many samples", ge=2)
    include_traces: bool = quantity(True, "", "Return the traces (False: metrics only, for sweeps)")

    @field_validator("setpoint", mode="before")
    @classmethod
    def _one_axis(cls, value: Any) -> Any:
        if isinstance(value, (list, tuple)):
            raise ValueError(f"a number (m) for a single-axis plant; [x, y] is for {', '.join(MULTI_AXIS)}")
        return value


@dataclass(frozen=True)
class Prepared:
    """A validated scenario with its plant and controller built."""

    scenario: Scenario
    plant: PlantModel
    design: ControllerDesign
    sample_rate: float


def prepare(data: Any) -> Prepared:
    """Validate a scenario dict and build its plant and controller."""
    scenario = validate_request(Scenario, data, "scenario")
    return assemble(scenario, *resolve(scenario.plant, scenario.controller))


def assemble(scenario: Scenario, plant: PlantModel, design: ControllerDesign) -> Prepared:
    """A validated scenario with its resolved plant and controller; ScenarioError if it is too long."""
    rate = scenario.sample_rate or plant.default_sample_rate
    check_rate(design, rate)
    samples = scenario.duration * rate
    if samples > MAX_SAMPLES:
        raise ScenarioError(
            "duration", f"duration x sample_rate = {samples:.3g} samples exceeds {MAX_SAMPLES}"
        )
    return Prepared(scenario, plant, design, rate)


def run_block(prepared: Prepared) -> Block:
    """Run a prepared scenario; the full-rate block (possibly cut short by a trip)."""
    s = prepared.scenario
    scale = max(abs(s.setpoint), abs(s.initial_position), 1e-9)
    sensor = Measurement(s.sensor.bandwidth, s.sensor.noise_std, s.sensor.resolution, s.sensor.seed)
    loop = Loop(
        prepared.plant, prepared.design, prepared.sample_rate, s.initial_position, sensor, limit=1e4 * scale
    )
    n = max(2, round(s.duration * prepared.sample_rate))
    return loop.run(np.full(n, s.setpoint))


def growing(error: FloatArray) -> bool:
    """True when ``|error|`` in its last fifth exceeds everything before it (a diverging run)."""
    e = np.abs(error)
    tail = max(1, len(e) // 5)
    return len(e) > 10 and float(e[-tail:].max()) > 1.0001 * float(e[:-tail].max())


def is_stable(block: Block, setpoint: float) -> bool:
    """False when the run tripped, or when the error in its last fifth exceeds everything before it."""
    return not block.tripped and not growing(block.position - setpoint)


def clean(a: FloatArray | None, step: int) -> list[Any] | None:
    if a is None:
        return None
    values: list[Any] = np.where(np.isfinite(a[::step]), a[::step], 0.0).tolist()
    return values


def _number(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


class ScenarioMetrics(Metrics):
    """A scenario's step metrics (all null without a step, and then without ``peak_time``,
    ``final_value`` and ``rise_time``), and the largest ``|model_position - position|`` (m; null without a
    reference model)."""

    max_model_error: float | None = Field(description="m", json_schema_extra={"unit": "m"})


class TraceUnits(BaseModel):
    """Units of the traces (``control``: one per plant input)."""

    model_config = ConfigDict(extra="forbid")

    t: str
    position: str
    command: str
    model_position: str
    control: list[str]


class ShaperImpulses(BaseModel):
    """An input shaper's impulses: times (s) and amplitudes (summing to 1)."""

    model_config = ConfigDict(extra="forbid")

    times: list[float]
    amplitudes: list[float]


class Traces(BaseModel):
    """Decimated traces (null: ``include_traces`` false, or no reference model for ``model_position``);
    ``control`` is samples x plant inputs. Non-finite samples read 0."""

    model_config = ConfigDict(extra="forbid")

    t: list[float] | None
    position: list[float] | None
    command: list[float] | None
    model_position: list[float] | None
    control: list[list[float]] | None


class ScenarioResult(BaseModel):
    """The scenario contract's result (:func:`result`), SI units."""

    model_config = ConfigDict(extra="forbid")

    stable: bool
    tripped: bool
    plant: str
    controller: str
    sample_rate: float = Field(description="Hz")
    samples: int
    metrics: ScenarioMetrics
    units: TraceUnits
    shaper: ShaperImpulses
    traces: Traces


METRIC_UNITS: dict[str, str] = {
    name: str((field.json_schema_extra or {})["unit"])  # type: ignore[index]
    for name, field in ScenarioMetrics.model_fields.items()
}
"""The SI unit of each metric a scenario can report (:class:`ScenarioMetrics`' field units)."""
METRICS = (*(f.name for f in fields(StepMetrics)), "max_model_error")
"""Names of the metrics a scenario can report (the keys of :data:`METRIC_UNITS`)."""


def metric_values(prepared: Prepared, block: Block) -> dict[str, float | None]:
    """The metrics of a simulated block (None where undefined); without a step, the step metrics are
    only the contract's four, all None."""
    s = prepared.scenario
    metrics: dict[str, float | None] = dict.fromkeys(
        ("overshoot_percent", "settling_time", "steady_state_error", "rmse")
    )
    if len(block.t) >= 2 and s.setpoint != s.initial_position:
        m = step_metrics(block.t, block.position, s.setpoint, s.initial_position, band=s.settling_band)
        metrics = {k: _number(v) for k, v in m.as_dict().items()}
    model_error = None
    if block.model_position is not None and len(block.t):
        model_error = _number(float(np.max(np.abs(block.model_position - block.position))))
    metrics["max_model_error"] = model_error
    return metrics


def result(prepared: Prepared, block: Block) -> dict[str, Any]:
    """The contract's result dict of a simulated block (:class:`ScenarioResult`)."""
    s = prepared.scenario
    stable = is_stable(block, s.setpoint)
    metrics = metric_values(prepared, block)
    step = max(1, math.ceil(len(block.t) / s.max_trace_points))
    return {
        "stable": stable,
        "tripped": block.tripped,
        "plant": prepared.plant.name,
        "controller": prepared.design.name,
        "sample_rate": prepared.sample_rate,
        "samples": len(block.t),
        "metrics": metrics,
        "units": {
            "t": "s",
            "position": "m",
            "command": "m",
            "model_position": "m",
            "control": list(prepared.plant.input_units),
        },
        "shaper": {
            "times": prepared.design.shaper.times.tolist(),
            "amplitudes": prepared.design.shaper.amplitudes.tolist(),
        },
        "traces": {
            "t": clean(block.t, step),
            "position": clean(block.position, step),
            "command": clean(block.command, step),
            "model_position": clean(block.model_position, step),
            "control": clean(block.control, step),
        }
        if s.include_traces
        else dict.fromkeys(("t", "position", "command", "model_position", "control")),
    }


def run_scenario(data: dict[str, Any]) -> dict[str, Any]:
    """Validate, simulate and summarise one scenario (the public JSON contract): a plant of
    :data:`MULTI_AXIS` by :func:`simulation.hybrid_scenario.run_hybrid` (its result a
    ``HybridScenarioResult``), any other as one axis (:class:`ScenarioResult`)."""
    plant = data.get("plant") if isinstance(data, dict) else None
    if isinstance(plant, dict) and plant.get("model") in MULTI_AXIS:
        from simulation.hybrid_scenario import run_hybrid  # it builds on this module

        return run_hybrid(data)
    prepared = prepare(data)
    return result(prepared, run_block(prepared))
