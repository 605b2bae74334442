"""Replay: a stored capture or experiment run re-executed in simulation, beside the measurement.

The replay runs the step the record measured (from its initial position to its set point at its
trigger sample, the same number of samples at the same rate) with the controller that ran it, on the
rig's model as it is now (``plant``: a simulated rig's disturbances included) with the parameters an
identification fitted (``identification``) and those of ``plant_params`` laid over it, behind the
rig's sensor model without noise. The answer holds both traces from the trigger on, the model error
(measured minus simulated), and the step metrics of both: how well does the model describe the stage?
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import BaseModel, Field

from backend.identifications import identified_params
from backend.records.store import Store, Trace
from backend.rigs.commands import CommandError
from backend.rigs.manager import RigManager
from simulation.catalog import ControllerChoice, PlantSpec, ScenarioError, resolve
from simulation.loop import Loop, Measurement
from simulation.metrics import step_metrics
from simulation.params import Params, quantity

MAX_POINTS = 20_000
"""Traces are decimated to at most this many points."""


class ReplayRequest(Params):
    """Which record to replay, and on which model."""

    capture: int | None = quantity(None, "", "A stored capture's id (/api/captures)", ge=1, le=2**63 - 1)
    run: int | None = quantity(None, "", "An experiment run's id (/api/runs)", ge=1, le=2**63 - 1)
    identification: int | None = quantity(
        None,
        "",
        "Replay on the plant parameters this identification measured (fit.parameters, or the plant's "
        "parameters fitted to its measured plant)",
        ge=1,
        le=2**63 - 1,
    )
    plant_params: dict[str, Any] = Field(
        default_factory=dict,
        description="Plant parameters laid over the rig's model (and the identification's), SI units",
    )


class StepSummary(BaseModel):
    """Step metrics of one trace (None where not defined)."""

    overshoot_percent: float | None = Field(description="%")
    settling_time: float | None = Field(description="s")
    steady_state_error: float | None = Field(description="m")
    rmse: float | None = Field(description="m")


class ReplayOut(BaseModel):
    """A record and its replay in simulation, from the step (t = 0) on."""

    source: str = Field(description="capture or run")
    id: int
    rig: str
    plant: PlantSpec = Field(description="The model the replay ran (parameters SI)")
    controller: ControllerChoice
    sample_rate: float = Field(description="Hz")
    setpoint: float = Field(description="m")
    initial: float = Field(description="m")
    t: list[float] = Field(description="s from the step")
    measured: list[float] = Field(description="Measured position, m")
    simulated: list[float] = Field(description="Simulated position, m")
    model_error: list[float] = Field(description="Measured minus simulated, m")
    rms_error: float = Field(description="RMS of the model error after the step, m")
    max_error: float = Field(description="Largest |model error| after the step, m")
    metrics: dict[str, StepSummary] = Field(description="measured and simulated")
    tripped: bool = Field(description="The simulation tripped (diverged) before the record's end")


def _number(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def step_summary(t: np.ndarray, y: np.ndarray, setpoint: float, initial: float) -> StepSummary:
    """The step metrics of ``y``; None where undefined: no step, or a simulation that diverged."""
    if setpoint == initial or t.size < 2 or not np.all(np.isfinite(y)):
        return StepSummary(overshoot_percent=None, settling_time=None, steady_state_error=None, rmse=None)
    m = step_metrics(t, y, setpoint, initial)
    return StepSummary(
        overshoot_percent=_number(m.overshoot_percent),
        settling_time=_number(m.settling_time),
        steady_state_error=_number(m.steady_state_error),
        rmse=_number(m.rmse),
    )


def _record(store: Store, request: ReplayRequest) -> tuple[str, int, Trace]:
    if (request.capture is None) == (request.run is None):
        raise CommandError("capture", "give exactly one of capture and run")
    if request.capture is not None:
        trace = store.capture_trace(request.capture)
        if trace is None:
            raise CommandError("capture", f"there is no stored capture {request.capture}")
        return "capture", request.capture, trace
    assert request.run is not None
    trace = store.run_trace(request.run)
    if trace is None:
        raise CommandError("run", f"run {request.run} holds no samples (or there is none)")
    return "run", request.run, trace


def replay(store: Store, rigs: RigManager, request: ReplayRequest) -> ReplayOut:
    """Replay the record of ``request``; CommandError names the field that cannot be replayed."""
    source, record_id, trace = _record(store, request)
    meta = trace.metadata
    initial = float(meta["initial"] if "initial" in meta else meta["initial_position"])
    setpoint, controller = float(meta["setpoint"]), dict(meta["controller"])
    rig = rigs.rigs.get(trace.rig)
    if rig is None:
        raise CommandError(source, f"its rig {trace.rig!r} is not on this service")
    identified: dict[str, float] = {}
    if request.identification is not None:
        identified = identified_params(store, rigs, request.identification, rig)
    params = {**rig.plant.params.model_dump(mode="json"), **identified, **request.plant_params}
    plant_spec = PlantSpec(model=rig.plant.name, params=params)
    choice = ControllerChoice(name=controller["name"], params=controller["params"])
    try:
        plant, design = resolve(plant_spec, choice)
    except ScenarioError as e:
        field = e.field.replace("plant.params", "plant_params", 1)
        raise CommandError(field, e.detail) from None
    sensor = getattr(rig.config, "sensor", None)
    bandwidth = getattr(sensor, "bandwidth", None)
    lo, hi = rig.config.travel
    loop = Loop(
        plant, design, trace.sample_rate, initial, Measurement(bandwidth), limit=10 * max(abs(lo), abs(hi))
    )
    n, pre = trace.data.shape[0], trace.trigger - trace.start
    block = loop.run(np.concatenate([np.full(max(pre, 0), initial), np.full(n - max(pre, 0), setpoint)]))
    measured = trace.data[:, trace.channels.index("position")]
    simulated = np.full(n, np.nan)
    simulated[: block.position.size] = block.position
    after = slice(max(pre, 0), n)
    t = trace.t[after]
    error = measured[after] - simulated[after]
    finite = error[np.isfinite(error)]
    step = max(1, math.ceil(t.size / MAX_POINTS))
    return ReplayOut(
        source=source,
        id=record_id,
        rig=trace.rig,
        plant=plant_spec,
        controller=choice,
        sample_rate=trace.sample_rate,
        setpoint=setpoint,
        initial=initial,
        t=t[::step].tolist(),
        measured=measured[after][::step].tolist(),
        simulated=np.nan_to_num(simulated[after][::step]).tolist(),
        model_error=np.nan_to_num(error[::step]).tolist(),
        rms_error=float(np.sqrt(np.mean(finite**2))) if finite.size else 0.0,
        max_error=float(np.max(np.abs(finite))) if finite.size else 0.0,
        metrics={
            "measured": step_summary(t, measured[after], setpoint, initial),
            "simulated": step_summary(t, simulated[after], setpoint, initial),
        },
        tripped=block.tripped,
    )
