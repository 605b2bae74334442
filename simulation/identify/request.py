"""The ``stagelab identify`` contract: ``identify(dict) -> dict``.

A simulated plant and controller, a sensor, an excitation and a fit request in; the measured
frequency responses (plant, closed loop, coherence) on log-spaced frequencies, the fitted modal
model and the margins of the measured loop gain out. Errors name the field (``ScenarioError``);
the output holds no NaN or infinity (null instead).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field

from simulation.catalog import (
    ControllerChoice,
    PlantSpec,
    ScenarioError,
    check_rate,
    resolve,
    validate_request,
)
from simulation.controllers import ControllerDesign
from simulation.identify.answer import (
    Bode,
    Fit,
    IdentifyResult,
    Margins,
    Mode,
    Nominal,
    PlantParameters,
    PredictedLoop,
)
from simulation.identify.estimate import Estimate, estimate
from simulation.identify.excitation import ExcitationParams, Signal, generate
from simulation.identify.experiment import Recording, input_direction, run_excitation
from simulation.identify.margins import Margins as MarginValues
from simulation.identify.margins import margins
from simulation.identify.modal_fit import ModalModel, fit_modes
from simulation.identify.parameter_fit import ClosedLoop, ParameterFit, fit_parameters
from simulation.identify.predict import LoopPrediction
from simulation.identify.sampled import (
    ComplexArray,
    closed_loop_response,
    controller_response,
    plant_linear_model,
    plant_response,
)
from simulation.loop import Loop, Measurement
from simulation.params import Params, quantity
from simulation.plants.base import PlantModel
from simulation.scenario import MAX_SAMPLES, SensorSpec


class FitRequest(Params):
    """Which measured response to fit, with how many modes; which of the plant's own parameters to fit
    to the recorded time traces, from where."""

    modes: Annotated[int, Field(ge=1, le=8)] | Literal["auto"] = quantity(
        "auto", "1", "Number of second-order modes (1-8), or auto"
    )
    of: Literal["plant", "closed_loop"] | None = quantity(
        None, "", "Response to fit (default: closed_loop at the set point, plant at the plant input)"
    )
    parameters: list[str] = Field(
        default_factory=list,
        max_length=8,
        description="Numeric plant parameters to fit by time-domain least squares (e.g. coulomb, omega_n)",
    )
    start: dict[str, float] = Field(
        default_factory=dict,
        description="Starting values of fitted parameters (SI; default: the loop's plant model's)",
    )


class IdentificationSpec(Params):
    """An identification on any loop: the excitation, the fit, and the reported frequencies."""

    excitation: ExcitationParams
    fit: FitRequest = Field(default_factory=FitRequest, description="Model fit")
    points: int = quantity(
        200, "1", "Log-spaced frequencies of the reported responses (chirp, prbs)", ge=2, le=5000
    )


class IdentifyRequest(IdentificationSpec):
    """What ``stagelab identify`` reads: the spec, on a simulated plant and controller."""

    plant: PlantSpec
    controller: ControllerChoice
    sample_rate: float | None = quantity(None, "Hz", "Loop sample rate (default per plant)", gt=0.0)
    sensor: SensorSpec = Field(default_factory=SensorSpec, description="Sensor in the loop")
    initial_position: float = quantity(0.0, "m", "Operating point: the set point the excitation is about")


def _number(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def _numbers(a: np.ndarray) -> list[float | None]:
    return [_number(float(v)) for v in a]


def _bode(response: ComplexArray) -> Bode:
    magnitude_db = 20 * np.log10(np.abs(response))
    return Bode(
        magnitude_db=_numbers(magnitude_db), phase_deg=_numbers(np.degrees(np.unwrap(np.angle(response))))
    )


def _fit(model: ModalModel, of: str) -> Fit:
    return Fit(
        of=of,
        dc_gain=_number(model.dc_gain),
        delay=_number(model.delay),
        error=_number(model.error),
        modes=[
            Mode(omega_n=_number(m.omega_n), zeta=_number(m.zeta), gain=_number(m.gain), rate=_number(m.rate))
            for m in model.modes
        ],
    )


def _margins(m: MarginValues) -> Margins:
    return Margins(
        gain_margin_db=_number(m.gain_margin_db),
        phase_margin_deg=_number(m.phase_margin_deg),
        crossover_hz=_number(m.crossover_hz),
        modulus_margin=_number(m.modulus_margin),
    )


def predicted_answer(loop: LoopPrediction) -> PredictedLoop:
    """A predicted loop as the answer's typed model."""
    return PredictedLoop(
        loop_gain=_bode(loop.loop_gain),
        sensitivity=_bode(loop.sensitivity),
        closed_loop=_bode(loop.closed_loop),
        margins=_margins(loop.margins),
    )


def _parameters(fit: ParameterFit | None) -> PlantParameters | None:
    if fit is None:
        return None
    names = list(fit.uncertainty)
    return PlantParameters(
        values={n: float(getattr(fit.params, n)) for n in names},
        uncertainty={n: _number(v) for n, v in fit.uncertainty.items()},
        params=fit.params.model_dump(mode="json"),
        residual_rms=_number(fit.residual_rms),
        signal_rms=_number(fit.signal_rms),
    )


@dataclass(frozen=True)
class Identification:
    """One identification: the estimates, the fitted model of response ``of``, the model's exact
    sampled plant and closed-loop responses on the estimates' frequencies, whether the loop tripped
    during the excitation, and the unit of the plant's input."""

    estimate: Estimate
    model: ModalModel
    of: str
    parameters: ParameterFit | None
    nominal_plant: ComplexArray
    nominal_closed_loop: ComplexArray
    tripped: bool
    input_unit: str


def check_parameters(fit: FitRequest, plant: PlantModel) -> None:
    """Refuse (ScenarioError naming the field) parameters to fit that ``plant`` does not have as
    numbers, a name given twice, or a starting value of a parameter not fitted: before any run."""
    if len(set(fit.parameters)) < len(fit.parameters):
        raise ScenarioError("fit.parameters", "name each parameter once")
    for i, name in enumerate(fit.parameters):
        if not isinstance(getattr(plant.params, name, None), float):
            raise ScenarioError(f"fit.parameters.{i}", f"{name}: not a numeric parameter of {plant.name}")
    unknown = sorted(set(fit.start) - set(fit.parameters))
    if unknown:
        raise ScenarioError(f"fit.start.{unknown[0]}", "not among fit.parameters")


def _fit_parameters(
    recording: Recording, plant: PlantModel, design: ControllerDesign, fit: FitRequest
) -> ParameterFit | None:
    """The time-domain fit of ``fit.parameters`` to the recording (None when none are asked for),
    replayed in its closed loop when the plant is unstable on its own at the operating point."""
    if not fit.parameters:
        return None
    start = plant.params.model_copy(update=fit.start)
    control, measured = recording.control, recording.measured
    direction = input_direction(plant)
    closed = None
    if np.max(np.linalg.eigvals(plant_linear_model(plant, design, direction).a).real) > 0:
        injection = np.zeros_like(control)
        if recording.injection == "plant_input":
            injection = np.outer(recording.excitation, direction)
        closed = ClosedLoop(design, recording.setpoint, injection)
    rate = recording.sample_rate
    return fit_parameters(plant.name, start, fit.parameters, control, measured, rate, closed)


def analyse(
    recording: Recording,
    signal: Signal,
    plant: PlantModel,
    design: ControllerDesign,
    spec: IdentificationSpec,
) -> Identification:
    """Estimate the responses from a recorded excitation of ``design`` on ``plant`` and fit the model."""
    rate = recording.sample_rate
    ex = spec.excitation
    grid = np.geomspace(ex.f_min, ex.f_max, spec.points)
    lines = grid if signal.lines is None else signal.lines
    direction = input_direction(plant)
    controller = controller_response(plant, design, rate, direction, np.union1d(grid, lines))
    est = estimate(recording, signal, controller, grid)
    of = spec.fit.of or ("closed_loop" if ex.injection == "setpoint" else "plant")
    try:
        model = fit_modes(est.fine_plant if of == "plant" else est.fine_closed_loop, spec.fit.modes, rate)
    except ValueError as e:
        raise ScenarioError("fit", str(e).removeprefix("fit: ")) from None
    f = est.plant.frequencies
    return Identification(
        est,
        model,
        of,
        _fit_parameters(recording, plant, design, spec.fit),
        plant_response(plant, design, rate, direction, f),
        closed_loop_response(plant, design, rate, f),
        recording.tripped,
        plant.input_units[0],
    )


def run(request: IdentifyRequest) -> Identification:
    """Simulate the excitation on the loop, estimate, and fit."""
    plant, design = resolve(request.plant, request.controller)
    check_parameters(request.fit, plant)
    rate = request.sample_rate or plant.default_sample_rate
    check_rate(design, rate)
    if request.excitation.duration * rate > MAX_SAMPLES:
        raise ScenarioError("excitation.duration", f"duration x sample_rate exceeds {MAX_SAMPLES} samples")
    signal = generate(request.excitation, rate)
    s = request.sensor
    loop = Loop(
        plant,
        design,
        rate,
        request.initial_position,
        Measurement(s.bandwidth, s.noise_std, s.resolution, s.seed),
    )
    recording = run_excitation(loop, signal)
    if recording.excitation.size < signal.values.size // 2:
        raise ScenarioError("excitation.amplitude", "the loop tripped before half of the excitation had run")
    return analyse(recording, signal, plant, design, request)


def summary(done: Identification) -> IdentifyResult:
    """The contract's answer: responses, coherence, fitted model, margins, units."""
    est = done.estimate
    m = margins(est.loop_gain.frequencies, est.loop_gain.response)
    return IdentifyResult(
        frequencies=_numbers(est.plant.frequencies),
        plant=_bode(est.plant.response),
        closed_loop=_bode(est.closed_loop.response),
        loop_gain=_bode(est.loop_gain.response),
        sensitivity=_bode(est.sensitivity.response),
        coherence=_numbers(est.closed_loop.coherence),
        fit=_fit(done.model, done.of),
        fitted=_bode(done.model.response(est.plant.frequencies)),
        parameters=_parameters(done.parameters),
        nominal=Nominal(plant=_bode(done.nominal_plant), closed_loop=_bode(done.nominal_closed_loop)),
        margins=_margins(m),
        tripped=done.tripped,
        units={
            "frequencies": "Hz",
            "magnitude_db": "dB",
            "phase_deg": "deg",
            "coherence": "1",
            "plant": f"m/{done.input_unit}",
            "closed_loop": "m/m",
            "omega_n": "rad/s",
            "zeta": "1",
            "gain": "unit of the fitted response",
            "rate": "s",
            "delay": "s",
            "crossover_hz": "Hz",
            "gain_margin_db": "dB",
            "phase_margin_deg": "deg",
            "modulus_margin": "1",
        },
    )


def identify(data: Any) -> dict[str, Any]:
    """Validate, run and summarise one identification (the public JSON contract)."""
    return summary(run(validate_request(IdentifyRequest, data, "request"))).model_dump(mode="json")
